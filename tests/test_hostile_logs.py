"""Damaged and hostile MCAP logs (issue 22): a damaged chunk ends the read there (its CRC is checked)
and nothing decoded from it is reported; a log that claims or builds too much is refused, quickly."""

import struct

import numpy as np
import pytest
from google.protobuf import descriptor_pb2
from mcap.writer import CompressionType, Writer

from tests.conftest import recorded_episode
from wipmj.logs import mcaplog


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    path = tmp_path_factory.mktemp("logs") / "run.mcap"
    recorded_episode(path, duration=1.0, log_rate=100.0)
    return path, mcaplog.read_log(path, topics={"/truth"})


def test_every_flipped_byte_ends_the_read_or_changes_nothing_decoded(log, tmp_path):
    path, original = log
    data = path.read_bytes()
    truth = original.messages["/truth"]
    rng = np.random.default_rng(0)
    damaged = tmp_path / "damaged.mcap"
    for offset in rng.integers(len(data) // 10, len(data) - 64, 60):
        flipped = bytearray(data)
        flipped[offset] ^= 1 << int(rng.integers(8))
        damaged.write_bytes(bytes(flipped))
        try:
            got = mcaplog.read_log(damaged, topics={"/truth"})
        except mcaplog.LogError:
            continue  # e.g. the metadata record was hit: refused as no wipmj log
        messages = got.messages.get("/truth", [])
        assert messages == truth[: len(messages)], offset  # a prefix of the truth, never a garbled value
        assert len(messages) == len(truth) or not got.complete, offset


def _first_chunk_offset(data: bytes) -> int:
    """Byte offset of the first Chunk record (opcode 0x06) after the header."""
    pos = 8
    while True:
        opcode, length = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        if opcode == 0x06:
            return pos
        pos += 9 + length


def test_a_chunk_claiming_a_gigabyte_ends_the_read_at_once(log, tmp_path):
    path, _ = log
    data = bytearray(path.read_bytes())
    chunk = _first_chunk_offset(data)
    # Chunk body: message_start_time u64, message_end_time u64, uncompressed_size u64, ...
    struct.pack_into("<Q", data, chunk + 9 + 16, 2**30)
    hostile = tmp_path / "claims.mcap"
    hostile.write_bytes(bytes(data))
    got = mcaplog.read_log(hostile, topics={"/truth"})
    assert not got.complete and not got.messages.get("/truth")


def _deep_schema(width: int, depth: int) -> bytes:
    """A FileDescriptorSet of messages M0 ... M{depth}: each has `width` fields of the next one."""
    f = descriptor_pb2.FileDescriptorProto(name="deep.proto", package="deep", syntax="proto3")
    for level in range(depth + 1):
        m = f.message_type.add(name=f"M{level}")
        for i in range(width if level < depth else 1):
            field = m.field.add(name=f"f{i}", number=i + 1, label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL)
            if level < depth:
                field.type, field.type_name = descriptor_pb2.FieldDescriptorProto.TYPE_MESSAGE, f".deep.M{level + 1}"
            else:
                field.type = descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE
    return descriptor_pb2.FileDescriptorSet(file=[f]).SerializeToString()


@pytest.mark.parametrize("compression", [CompressionType.ZSTD, CompressionType.LZ4])
def test_a_schema_that_would_expand_to_millions_of_fields_is_refused(tmp_path, compression):
    path = tmp_path / "deep.mcap"
    with open(path, "wb") as f:
        w = Writer(f, compression=compression)
        w.start()
        w.add_metadata("wipmj", {"format": "2"})
        schema = w.register_schema("deep.M0", "protobuf", _deep_schema(8, 9))
        channel = w.register_channel("/truth", "protobuf", schema)
        w.add_message(channel, log_time=0, data=b"", publish_time=0)
        w.finish()
    with pytest.raises(mcaplog.LogError, match="expands to .* fields"):
        mcaplog.read_log(path)
    assert mcaplog._expanded_size(mcaplog.message_class(_deep_schema(2, 3), "deep.M0").DESCRIPTOR) == (2 + 4 + 8 + 8, 4)


def test_metadata_of_the_wrong_shape_is_damage_not_a_traceback(tmp_path, capsys):
    from wipmj.cli import main

    for name, meta, summary in (("dt", {"format": "2", "dt_s": "abc"}, None), ("list", {"format": "2"}, "[1, 2]")):
        path = tmp_path / f"{name}.mcap"
        with open(path, "wb") as f:
            w = Writer(f)
            w.start()
            w.add_metadata("wipmj", meta)
            if summary:
                w.add_metadata("summary", {"json": summary})
            w.finish()
        assert main(["inspect", str(path), "--quiet"]) in (0, 2)
        assert "Traceback" not in capsys.readouterr().err


def test_a_zstd_frame_inflating_past_its_chunks_claim_is_refused_without_the_memory(log, tmp_path):
    # The chunk declares 1 000 bytes; its zstd frame's own header says 1 GiB. zstandard's decompress()
    # would allocate what the frame says; the reader inflates at most the chunk's claim.
    import subprocess
    import sys

    import zstandard

    path, _ = log
    data = path.read_bytes()
    chunk = _first_chunk_offset(data)
    length = struct.unpack_from("<Q", data, chunk + 1)[0]
    start, end = struct.unpack_from("<QQ", data, chunk + 9)
    packer, zeros = zstandard.ZstdCompressor().compressobj(size=2**30), bytes(2**20)  # the size goes in the header
    bomb = b"".join(packer.compress(zeros) for _ in range(2**10)) + packer.flush()
    body = struct.pack("<QQQI", start, end, 1000, 0) + struct.pack("<I", 4) + b"zstd" + struct.pack("<Q", len(bomb))
    record = bytes([0x06]) + struct.pack("<Q", len(body) + len(bomb)) + body + bomb
    hostile = tmp_path / "bomb.mcap"
    hostile.write_bytes(data[:chunk] + record + data[chunk + 9 + length :])
    probe = (  # VmHWM: this process's own peak (getrusage's maxrss keeps the forking parent's across exec)
        "import re, sys; from wipmj.logs import mcaplog; log = mcaplog.read_log(sys.argv[1], topics={'/truth'}); "
        "peak = re.search(r'VmHWM:\\s+(\\d+)', open('/proc/self/status').read()).group(1); "
        "print(log.complete, len(log.messages.get('/truth', [])), peak)"
    )
    out = subprocess.run([sys.executable, "-c", probe, str(hostile)], capture_output=True, text=True, check=True)
    complete, messages, peak_kb = out.stdout.split()
    assert (complete, messages) == ("False", "0")
    assert int(peak_kb) < 600_000  # well under the gigabyte the frame asks for (the interpreter and numba: ~250 MB)


def test_a_schema_one_field_past_the_limit_is_refused_and_one_at_it_is_not():
    # M0 = {M1 f0 (1999 doubles), then `extra` more doubles}: 2000 fields with extra = 0, 2001 with 1.
    def size(extra: int):
        f = descriptor_pb2.FileDescriptorProto(name="edge.proto", package="edge", syntax="proto3")
        inner, outer = f.message_type.add(name="M1"), f.message_type.add(name="M0")
        optional = descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL
        for i in range(1999):
            inner.field.add(
                name=f"d{i}", number=i + 1, label=optional, type=descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE
            )
        outer.field.add(name="f0", number=1, label=optional, type=descriptor_pb2.FieldDescriptorProto.TYPE_MESSAGE,
                        type_name=".edge.M1")  # fmt: skip
        for i in range(extra):
            outer.field.add(
                name=f"e{i}", number=i + 2, label=optional, type=descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE
            )
        schema = descriptor_pb2.FileDescriptorSet(file=[f]).SerializeToString()
        return mcaplog._expanded_size(mcaplog.message_class(schema, "edge.M0").DESCRIPTOR)[0]

    assert size(0) == mcaplog.MAX_SCHEMA_FIELDS
    assert size(1) == mcaplog.MAX_SCHEMA_FIELDS + 1
