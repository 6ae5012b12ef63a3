"""Our MCAP writer (wipmj/logs/mcapfile.py) against mcap's own readers and the spec's record layout."""

import io

import numpy as np
import zstandard
from mcap.reader import make_reader
from mcap.records import Chunk, MessageIndex
from mcap.stream_reader import StreamReader

from wipmj.logs.mcapfile import McapFile, message_records, record_starts


def _write(blocks, extras=(), chunk_every=2):
    """A file of blocks of (payloads, channel, time) messages and single extras; bytes and what went in."""
    f = io.BytesIO()
    w = McapFile(f, library="test")
    for topic in ("/a", "/b", "/quiet"):
        w.channel(topic, "protobuf", w.schema(f"s{topic}", "protobuf", b"\x01\x02"))
    sent = []
    for i, block in enumerate(blocks):
        payloads = [p for p, _, _ in block]
        ends = np.cumsum([len(p) for p in payloads])
        channels, times = np.array([c for _, c, _ in block]), np.array([t for _, _, t in block])
        records = message_records(np.frombuffer(b"".join(payloads), np.uint8), ends, channels, times)
        w.add(records, record_starts(ends), channels, times)
        sent += block
        for payload, channel, t in extras if i == 0 else ():
            w.message(channel, t, payload)
            sent.append((payload, channel, t))
        if i % chunk_every == chunk_every - 1:
            w.flush()
    w.metadata("run", {"k": "v"})
    w.attach("a.txt", "text/plain", b"hello", log_time=5, create_time=6)
    w.close()
    return f.getvalue(), sent


BLOCKS = [
    [(bytes([k, j]) * (1 + (3 * k + j) % 5), 1 + j % 2, 1000 * k + j) for j in range(6)] for k in range(5)
]  # fmt: skip


def test_every_message_reads_back_with_its_channel_and_time_and_the_summary_counts_them():
    data, sent = _write(BLOCKS, extras=[(b"extra", 2, 1500)])
    reader = make_reader(io.BytesIO(data))
    got = [(m.data, c.topic, m.log_time, m.publish_time) for _, c, m in reader.iter_messages(log_time_order=False)]
    assert got == [(p, {1: "/a", 2: "/b"}[c], t, t) for p, c, t in sent]
    summary = reader.get_summary()
    counts = {c: sum(1 for _, ch, _ in sent if ch == c) for c in (1, 2)}
    assert summary.statistics.message_count == len(sent) and summary.statistics.channel_message_counts == counts
    assert summary.statistics.chunk_count == len(summary.chunk_indexes) == 3  # every 2nd block, and the last
    # a channel without a message is not in the file; its schema neither
    assert sorted(c.topic for c in summary.channels.values()) == ["/a", "/b"] and len(summary.schemas) == 2
    assert (summary.statistics.message_start_time, summary.statistics.message_end_time) == (0, 4005)
    assert (summary.statistics.schema_count, summary.statistics.channel_count) == (2, 2)
    assert (summary.statistics.attachment_count, summary.statistics.metadata_count) == (1, 1)
    assert [m.name for m in reader.iter_metadata()] == ["run"] and next(reader.iter_attachments()).data == b"hello"


def test_each_message_index_entry_points_at_its_record_in_the_chunk():
    data, sent = _write(BLOCKS, chunk_every=1)
    records = list(StreamReader(io.BytesIO(data), emit_chunks=True, validate_crcs=True).records)
    checked = 0
    for i, r in enumerate(records):
        if not isinstance(r, Chunk):
            continue
        body = zstandard.ZstdDecompressor().decompress(r.data, max_output_size=r.uncompressed_size)
        assert len(body) == r.uncompressed_size
        j = i + 1
        while j < len(records) and isinstance(records[j], MessageIndex):  # the chunk's indexes follow it
            index = records[j]
            for t, offset in index.records:  # a Message record: opcode 5, length, channel, sequence, log time
                assert body[offset] == 0x05
                assert int.from_bytes(body[offset + 9 : offset + 11], "little") == index.channel_id
                assert int.from_bytes(body[offset + 15 : offset + 23], "little") == t
                checked += 1
            j += 1
    assert checked == len(sent)


def test_a_file_cut_mid_way_reads_up_to_its_last_whole_chunk():
    data, _ = _write(BLOCKS, chunk_every=1)
    third = make_reader(io.BytesIO(data)).get_summary().chunk_indexes[2]
    chunks = []
    try:  # cut inside the third chunk
        for r in StreamReader(io.BytesIO(data[: third.chunk_start_offset + 20]), emit_chunks=True).records:
            chunks += [r] if isinstance(r, Chunk) else []
    except Exception:  # noqa: BLE001 - the cut: whatever the reader raises there
        pass
    assert [c.message_start_time for c in chunks] == [0, 1000]  # the two before it, whole


def test_an_empty_block_adds_nothing_and_a_file_without_messages_is_whole():
    f = io.BytesIO()
    w = McapFile(f, library="test")
    w.channel("/a", "protobuf", w.schema("s", "protobuf", b""))
    w.add(np.zeros(0, np.uint8), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64))
    w.flush()
    w.close()
    summary = make_reader(io.BytesIO(f.getvalue())).get_summary()
    assert summary.statistics.message_count == 0 and summary.statistics.chunk_count == 0 and not summary.channels
