"""Protobuf messages for a whole block of rows at once, from numpy arrays.

A log block is a few hundred rows of the same message. Encoding them one by one in Python is what
made logging slow (docs/logging.md); here each field becomes a byte matrix with one row per message
and a mask of the bytes in use (varints vary in length), the fields are joined side by side, and
the masked bytes read row by row are the messages back to back. Wire format:
https://protobuf.dev/programming-guides/encoding/ (tags, varints, fixed64, packed repeated, nested
messages as length-delimited fields). The message schemas themselves are built with the official
`protobuf` package (descriptors), and the tests decode every row with it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

_FIXED64, _VARINT, _LEN = 1, 0, 2


@dataclass(frozen=True)
class Field:
    """One field of a message: kind is "double", "doubles" (packed repeated), "bool", "uint" (a
    varint), "string" (the constant `value`) or "message" (the nested `fields`; given a list of
    column dicts, one copy per dict: a repeated message)."""

    name: str
    number: int
    kind: str
    fields: tuple["Field", ...] = ()
    type_name: str = ""  # the nested message's full name (descriptors)
    value: str = ""  # a constant string


# Opcodes of an encoding plan: what to write for each message, in order. A row of `ops` is
# (opcode, offset of the tag bytes in `consts`, their length, offset in `gather`, width): the
# values of a field are columns gather[offset : offset + width] of the block's value matrix.
CONST, DOUBLE, PACKED, BOOL, UINT, BEGIN, END, MARK = range(8)


def varint_bytes(v: int) -> bytes:
    out = bytearray()
    while True:
        b = v & 0x7F
        v >>= 7
        out.append(b | (0x80 if v else 0))
        if not v:
            return bytes(out)


def _tag(number: int, wire: int) -> bytes:
    return varint_bytes(number << 3 | wire)


class Encoder:
    """Encodes blocks of several message types at once. Each message type is (fields, columns):
    columns maps a field's name to the column indices of its values in the block's value matrix
    (a nested message to a dict of its own, a repeated one to a list of dicts). The plan is made
    once; encoding a block is one compiled call."""

    def __init__(self, messages: dict[str, tuple[tuple[Field, ...], dict]]):
        self.keys = list(messages)
        self._ops: list[tuple[int, int, int, int, int]] = []
        self._consts = bytearray()
        self._gather: list[int] = []
        self._max_bytes = 0
        for fields, columns in messages.values():
            self._plan(fields, columns)
            self._op(MARK)
        self.ops = np.array(self._ops, dtype=np.int64).reshape(-1, 5)
        self.consts = np.frombuffer(bytes(self._consts) or b"\0", np.uint8)
        self.gather = np.array(self._gather or [0], dtype=np.int64)

    def _op(self, code: int, const: bytes = b"", columns=(), value_bytes: int = 0) -> None:
        self._ops.append((code, len(self._consts), len(const), len(self._gather), len(columns)))
        self._gather += [int(c) for c in columns]
        self._consts += const
        self._max_bytes += len(const) + value_bytes

    def _plan(self, fields: tuple[Field, ...], columns: dict) -> None:
        for f in fields:
            if f.kind == "string":
                b = f.value.encode()
                self._op(CONST, _tag(f.number, _LEN) + varint_bytes(len(b)) + b)
                continue
            col = columns[f.name]
            if f.kind == "message":
                for c in col if isinstance(col, list) else [col]:  # a repeated message: one dict per copy
                    self._op(BEGIN, _tag(f.number, _LEN), value_bytes=5)
                    self._plan(f.fields, c)
                    self._op(END)
                continue
            col = np.atleast_1d(col)
            if f.kind == "doubles":
                self._op(PACKED, _tag(f.number, _LEN) + varint_bytes(8 * len(col)), col, 8 * len(col))
            elif len(col) != 1:
                raise ValueError(f"field {f.name}: one column expected, got {len(col)}")
            elif f.kind == "double":
                self._op(DOUBLE, _tag(f.number, _FIXED64), col, 8)
            elif f.kind == "bool":
                self._op(BOOL, _tag(f.number, _VARINT), col, 1)
            elif f.kind == "uint":
                self._op(UINT, _tag(f.number, _VARINT), col, 10)
            else:
                raise ValueError(f"unknown field kind {f.kind!r}")

    def encode_raw(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(bytes, ends) of the n rows of `values` (n, m): every message back to back, row by row and in
        each row in the order of the keys (uint8), and where each ends, ends[row, key]."""
        values = np.ascontiguousarray(values, dtype=np.float64)
        n = values.shape[0]
        out = np.empty(n * self._max_bytes, dtype=np.uint8)
        ends = np.empty((n, len(self.keys)), dtype=np.int64)
        size = _encode_rows(self.ops, self.consts, self.gather, values, values.view(np.uint8), out, ends) if n else 0
        return out[:size], ends

    def encode(self, values: np.ndarray) -> dict[str, list[bytes]]:
        """The messages of each type for the n rows of `values` (n, m), as {key: n messages}."""
        if len(values) == 0:
            return {k: [] for k in self.keys}
        return self.split(*self.encode_raw(values))

    def split(self, raw: np.ndarray, ends: np.ndarray) -> dict[str, list[bytes]]:
        """encode_raw's bytes and ends as {key: the rows' messages of that type}."""
        blob = raw.tobytes()
        flat = ends.ravel().tolist()
        starts = [0, *flat[:-1]]
        k = len(self.keys)
        return {key: [blob[a:b] for a, b in zip(starts[j::k], flat[j::k])] for j, key in enumerate(self.keys)}


@numba.njit(cache=True, nogil=True)
def _put_varint(out, pos, v):
    """A base-128 varint of v >= 0 (int64) at out[pos:]; the position after it."""
    while v >= 0x80:
        out[pos] = (v & 0x7F) | 0x80
        v >>= 7
        pos += 1
    out[pos] = v
    return pos + 1


@numba.njit(cache=True, nogil=True)
def _encode_rows(ops, consts, gather, values, raw, out, ends):
    """Write the messages of each row of `values` (`raw`: the same as bytes) back to back into `out`;
    ends[i, j] is where message j of row i ends. A scalar that equals its default (0, and -0.0 too,
    as foxglove-sdk's encoder does) is left out; a nested message is written, then moved right to
    make room for its length."""
    pos = 0
    starts = np.empty(32, np.int64)
    for i in range(values.shape[0]):
        depth = 0
        mark = 0
        for k in range(ops.shape[0]):
            code, c0, clen, g0, width = ops[k, 0], ops[k, 1], ops[k, 2], ops[k, 3], ops[k, 4]
            if code == MARK:
                ends[i, mark] = pos
                mark += 1
                continue
            if code == END:
                depth -= 1
                start = starts[depth]
                length = pos - start
                size = 1
                while length >> (7 * size):
                    size += 1
                for j in range(pos - 1, start - 1, -1):  # move the body right by the length's size
                    out[j + size] = out[j]
                _put_varint(out, start, length)
                pos += size
                continue
            v = values[i, gather[g0]] if width else 1.0
            if v == 0.0 and (code == DOUBLE or code == BOOL or code == UINT):  # the default: left out
                continue
            for j in range(clen):
                out[pos + j] = consts[c0 + j]
            pos += clen
            if code == DOUBLE or code == PACKED:
                for w in range(width):
                    c = 8 * gather[g0 + w]
                    for j in range(8):
                        out[pos + j] = raw[i, c + j]
                    pos += 8
            elif code == BOOL:
                out[pos] = 1
                pos += 1
            elif code == UINT:
                pos = _put_varint(out, pos, np.int64(v))
            elif code == BEGIN:
                starts[depth] = pos
                depth += 1
    return pos


# --- descriptors (the schema a viewer decodes with) ---------------------------------------------


def file_descriptor_set(package: str, name: str, fields: tuple[Field, ...]) -> bytes:
    """A serialized FileDescriptorSet holding message `package.name` (proto3), as MCAP's protobuf
    profile expects for a channel's schema data."""
    from google.protobuf import descriptor_pb2

    fdp = descriptor_pb2.FileDescriptorProto(name=f"{package}/{name}.proto", package=package, syntax="proto3")
    _describe(fdp.message_type.add(), name, fields, package)
    return descriptor_pb2.FileDescriptorSet(file=[fdp]).SerializeToString()


def _describe(msg, name: str, fields: tuple[Field, ...], scope: str) -> None:
    from google.protobuf import descriptor_pb2 as d

    msg.name = name
    types = {"double": d.FieldDescriptorProto.TYPE_DOUBLE, "doubles": d.FieldDescriptorProto.TYPE_DOUBLE}
    types |= {"bool": d.FieldDescriptorProto.TYPE_BOOL, "uint": d.FieldDescriptorProto.TYPE_UINT64}
    for f in fields:
        fd = msg.field.add(name=f.name, number=f.number, json_name=f.name)
        fd.label = (
            d.FieldDescriptorProto.LABEL_REPEATED if f.kind == "doubles" else d.FieldDescriptorProto.LABEL_OPTIONAL
        )
        if f.kind == "message":
            nested_name = f.type_name or f.name.title().replace("_", "")
            _describe(msg.nested_type.add(), nested_name, f.fields, f"{scope}.{name}")
            fd.type = d.FieldDescriptorProto.TYPE_MESSAGE
            fd.type_name = f".{scope}.{name}.{nested_name}"
        else:
            fd.type = types[f.kind]


def message_class(schema_data: bytes, full_name: str):
    """The message class a viewer builds from a channel's schema (FileDescriptorSet bytes)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
    for fdp in _dependency_order(fds.file):
        pool.Add(fdp)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(full_name))


def _dependency_order(files):
    by_name, done, out = {f.name: f for f in files}, set(), []

    def visit(f):
        if f.name in done:
            return
        done.add(f.name)
        for dep in f.dependency:
            if dep in by_name:
                visit(by_name[dep])
        out.append(f)

    for f in files:
        visit(f)
    return out
