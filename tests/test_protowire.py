"""The block encoder writes what the official protobuf encoders write: byte for byte against
foxglove-sdk's own encoder for foxglove.FrameTransforms, and value for value through the official
protobuf library for our own messages (field numbers past 15, nested messages past 127 bytes)."""

import numpy as np
from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Timestamp, Vector3
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from wipmj.logs.mcaplog import _tf_fields
from wipmj.logs.protowire import Encoder, Field, file_descriptor_set


def test_frame_transforms_are_byte_identical_to_foxglove_sdk():
    rng = np.random.default_rng(3)
    n = 64
    ns = np.concatenate([[0, 1, 127, 128, 999_999_999, 10**9, 86_400 * 10**9 + 5], rng.integers(0, 10**13, n - 7)])
    v = rng.standard_normal((n, 14))
    v[::3, 2] = 0.0  # proto3 leaves zeros out ...
    v[1::5, 5] = -0.0  # ... and -0.0 as well, as foxglove-sdk's encoder does
    values = np.column_stack([ns // 10**9, ns % 10**9, v])
    stamp = {"sec": 0, "nsec": 1}
    frames = {
        "a": {
            "timestamp": stamp,
            "translation": dict(zip("xyz", [2, 3, 4])),
            "rotation": dict(zip("xyzw", [5, 6, 7, 8])),
        },
        "b": {
            "timestamp": stamp,
            "translation": dict(zip("xyz", [9, 10, 11])),
            "rotation": dict(zip("xyzw", [12, 13, 14, 15])),
        },
    }
    fields = (_tf_fields("a", "world"), _tf_fields("b", "a"))
    ours = Encoder({"tf": (fields, frames)}).encode(values)["tf"]

    def tf(i, parent, child, c):
        return FrameTransform(
            timestamp=Timestamp(sec=int(ns[i] // 10**9), nsec=int(ns[i] % 10**9)),
            parent_frame_id=parent,
            child_frame_id=child,
            translation=Vector3(x=v[i, c], y=v[i, c + 1], z=v[i, c + 2]),
            rotation=Quaternion(x=v[i, c + 3], y=v[i, c + 4], z=v[i, c + 5], w=v[i, c + 6]),
        )

    for i in range(n):
        assert ours[i] == FrameTransforms(transforms=[tf(i, "world", "a", 0), tf(i, "a", "b", 7)]).encode(), i


def decoder(data: bytes, name: str):
    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(data).file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def test_our_messages_decode_with_the_official_library():
    names = [f"k{i}" for i in range(20)]  # field numbers up to 20: two-byte tags; 20 x 9 bytes > 127
    fields = (
        Field("t", 1, "double"),
        Field("v", 2, "doubles"),
        Field("ok", 3, "bool"),
        Field("inner", 4, "message", fields=tuple(Field(k, i, "double") for i, k in enumerate(names, 1))),
        Field("count", 17, "uint"),
    )
    rng = np.random.default_rng(7)
    n = 40
    values = rng.standard_normal((n, 26))
    values[:, 4] = rng.integers(0, 2, n)  # ok
    values[:, 25] = rng.integers(0, 2**40, n)  # count
    values[0] = 0.0  # every field at its default
    columns = {"t": 0, "v": [1, 2, 3], "ok": 4, "inner": {k: 5 + i for i, k in enumerate(names)}, "count": 25}
    encoded = Encoder({"m": (fields, columns)}).encode(values)["m"]
    cls = decoder(file_descriptor_set("pkg", "M", fields), "pkg.M")
    for row, data in zip(values, encoded):
        m = cls.FromString(data)
        assert m.SerializeToString(deterministic=True) == data  # canonical: what protobuf itself writes
        assert m.t == row[0] and list(m.v) == list(row[1:4]) and m.ok == bool(row[4])
        assert [getattr(m.inner, k) for k in names] == list(row[5:25]) and m.count == int(row[25])
    assert len(encoded[0]) == 2 + 24 + 2  # t, ok, count left out; v and the (empty) inner message stay


def test_an_empty_block_encodes_to_nothing():
    assert Encoder({"m": ((Field("t", 1, "double"),), {"t": 0})}).encode(np.zeros((0, 1))) == {"m": []}


def test_a_block_of_one_row():
    enc = Encoder({"m": ((Field("t", 1, "double"), Field("ok", 2, "bool")), {"t": 0, "ok": 1})})
    assert enc.encode(np.array([[0.5, 1.0]])) == {"m": [b"\x09" + np.float64(0.5).tobytes() + b"\x10\x01"]}


def test_a_scalar_field_given_two_columns_is_an_error():
    import pytest

    with pytest.raises(ValueError, match="field t: one column expected, got 2"):
        Encoder({"m": ((Field("t", 1, "double"),), {"t": [0, 1]})})


def test_rows_at_the_size_bound_fit_the_buffer():
    # Every value at its longest encoding, with no slack from nested length reservations: a uint of
    # 1.5 * 2^62 is a 9-byte varint (the longest a non-negative int64 takes; 10 are reserved),
    # 20 packed doubles are 160 bytes plus tag and length, a nested
    # message of one double takes a 1-byte length where 5 are reserved. Rows are written back to
    # back into one buffer sized by the bound, so a bound one byte short per row corrupts them.
    from wipmj.logs.protowire import varint_bytes

    big, n = 1.5 * 2.0**62, 300
    cases = {
        "uint": ((Field("u", 1, "uint"),), {"u": 0}, np.full((n, 1), big)),
        "doubles": ((Field("d", 2, "doubles"),), {"d": list(range(20))}, np.full((n, 20), 1.5)),
        "nested": (
            (Field("m", 3, "message", fields=(Field("x", 1, "double"),)),),
            {"m": {"x": 0}},
            np.full((n, 1), -2.5),
        ),
    }
    expected = {
        "uint": bytes([0x08]) + varint_bytes(3 * 2**61),
        "doubles": bytes([0x12]) + varint_bytes(160) + np.full(20, 1.5).tobytes(),
        "nested": bytes([0x1A, 9, 0x09]) + np.float64(-2.5).tobytes(),
    }
    for name, (fields, columns, values) in cases.items():
        messages = Encoder({name: (fields, columns)}).encode(values)[name]
        assert messages == [expected[name]] * n, name
