"""An MCAP file written a block of messages at a time (https://mcap.dev/spec).

A log block is hundreds of messages; handing them to a writer one call each was most of logging's
cost (docs/logging.md). Here a block arrives as the encoder's bytes (protowire: the messages back to
back) with each message's channel and log time, and becomes its Message records in a few numpy
operations: a 31-byte record header before each payload. Chunks (zstd), their message indexes, the
summary (schemas, channels, statistics, chunk, attachment and metadata indexes) and the footer are
written with mcap's own record classes. Schemas and channels go in the data section before any
message, so a file cut anywhere is readable up to its last whole chunk.
"""

from __future__ import annotations

import zlib

import numba
import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"
# A Message record: opcode (1 byte), record length (8), channel id (2), sequence (4), log time (8),
# publish time (8), then the payload.
HEADER_BYTES = 31
# A MessageIndex record: opcode, record length, channel id, byte length of its entries, then the entries.
INDEX_HEADER = np.dtype([("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("bytes", "<u4")])
INDEX_ENTRY = np.dtype([("log_time", "<u8"), ("offset", "<u8")])


def message_records(payloads: np.ndarray, ends: np.ndarray, channels: np.ndarray, times: np.ndarray) -> np.ndarray:
    """The Message records (uint8) of messages whose payloads lie back to back in `payloads` (uint8),
    message m ending at ends[m], on channels[m] at log time times[m] [ns] (publish time the same)."""
    out = np.empty(len(payloads) + HEADER_BYTES * len(ends), np.uint8)
    _records(payloads, np.asarray(ends, np.int64), np.asarray(channels, np.int64), np.asarray(times, np.int64), out)
    return out


@numba.njit(cache=True, nogil=True)
def _put(out, pos, value, size):
    """value (>= 0) as a little-endian integer of `size` bytes at out[pos:]."""
    for i in range(size):
        out[pos + i] = (value >> (8 * i)) & 0xFF


@numba.njit(cache=True, nogil=True)
def _records(payloads, ends, channels, times, out):
    pos = start = 0
    for m in range(len(ends)):
        n = ends[m] - start
        out[pos] = 0x05  # Opcode.MESSAGE
        _put(out, pos + 1, n + 22, 8)
        _put(out, pos + 9, channels[m], 2)
        _put(out, pos + 11, 0, 4)  # sequence
        _put(out, pos + 15, times[m], 8)
        _put(out, pos + 23, times[m], 8)  # publish time
        out[pos + 31 : pos + 31 + n] = payloads[start : ends[m]]
        pos += 31 + n
        start = ends[m]


def record_starts(ends: np.ndarray) -> np.ndarray:
    """Where each message's record starts in message_records' output."""
    return ends - np.diff(ends, prepend=0) + HEADER_BYTES * np.arange(len(ends))


class McapFile:
    """Write an MCAP file to `f` (anything with write): schema() and channel() first, then blocks of
    messages (add), metadata and attachments at any time, flush() to end a chunk, close() to finish."""

    def __init__(self, f, library: str, profile: str = ""):
        self.f, self.pos = f, 0
        self._schemas, self._channels = [], []
        self._declared: set[int] = set()  # channels (and schemas) whose records are written
        self._declared_schemas: set[int] = set()
        self._chunk_indexes, self._attachment_indexes, self._metadata_indexes = [], [], []
        self._counts: dict[int, int] = {}
        self._first = self._last = None  # log times of the file's messages
        self._chunks = self._attachments = self._metadata = 0
        self._parts: list = []  # the chunk being filled: its records (arrays or bytes), and their index entries
        self._index: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._size = 0
        self._zstd = zstandard.ZstdCompressor(level=1)  # 2x as fast as the default level, 5 % larger
        self._write(MAGIC)
        self._record(Header(profile=profile, library=library))

    def _write(self, data) -> None:
        self.f.write(data)
        self.pos += len(data)

    def _record(self, record) -> None:
        b = RecordBuilder()
        record.write(b)
        self._write(b.end())

    def schema(self, name: str, encoding: str, data: bytes) -> int:
        self._schemas.append(Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=bytes(data)))
        return self._schemas[-1].id

    def channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        """A channel's id; its record (and its schema's) is written before its first message: a channel
        that gets none is not in the file."""
        self._channels.append(Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                                      schema_id=schema_id, metadata={}))  # fmt: skip
        return self._channels[-1].id

    def _declare(self, channels: np.ndarray) -> None:
        """Schema and Channel records of channels not written yet (before the chunk holding their messages)."""
        for cid in set(channels.tolist()) - self._declared:
            c = self._channels[cid - 1]
            if c.schema_id not in self._declared_schemas:
                self._record(self._schemas[c.schema_id - 1])
                self._declared_schemas.add(c.schema_id)
            self._record(c)
            self._declared.add(cid)

    def add(self, records: np.ndarray | bytes, starts: np.ndarray, channels: np.ndarray, times: np.ndarray) -> None:
        """Append Message records (message_records) to the chunk being filled: records[starts[i]:] is
        the i-th, on channels[i] at times[i]."""
        if len(starts) == 0:
            return
        if not len(starts) == len(channels) == len(times):
            raise ValueError(f"{len(starts)} records, {len(channels)} channels and {len(times)} times")
        self._declare(np.asarray(channels))
        self._parts.append(records)  # joined at flush (bytes.join takes an array as it is: no copy here)
        self._index.append((np.asarray(channels), np.asarray(times, np.uint64), np.asarray(starts) + self._size))
        self._size += len(self._parts[-1])

    def message(self, channel: int, log_time: int, data: bytes) -> None:
        """One message (a block's extras: the scene, an event, a path segment)."""
        payload = np.frombuffer(data, np.uint8)
        channels, times = np.array([channel]), np.array([log_time])
        self.add(message_records(payload, np.array([len(payload)]), channels, times), np.zeros(1, np.int64), channels,
                 times)  # fmt: skip

    def flush(self) -> None:
        """End the chunk being filled (if it holds anything) and write it with its message indexes."""
        if not self._parts:
            return
        data = b"".join(self._parts)
        channels, times, offsets = (np.concatenate(a) for a in zip(*self._index))
        self._parts, self._index, self._size = [], [], 0
        t0, t1 = int(times.min()), int(times.max())
        self._first = t0 if self._first is None else min(self._first, t0)
        self._last = t1 if self._last is None else max(self._last, t1)
        compressed = self._zstd.compress(data)
        chunk = Chunk(compression="zstd", data=compressed, message_start_time=t0, message_end_time=t1,
                      uncompressed_crc=zlib.crc32(data), uncompressed_size=len(data))  # fmt: skip
        start = self.pos
        self._record(chunk)
        chunk_length, index_start = self.pos - start, self.pos
        index_offsets = {}
        order = np.argsort(channels, kind="stable")  # each channel's entries in the order they were added
        ids, first = np.unique(channels[order], return_index=True)
        for cid, rows in zip(ids.tolist(), np.split(order, first[1:])):
            entries = np.zeros(len(rows), INDEX_ENTRY)
            entries["log_time"], entries["offset"] = times[rows], offsets[rows]
            body = entries.tobytes()
            head = np.zeros(1, INDEX_HEADER)
            head["op"], head["length"], head["channel"] = Opcode.MESSAGE_INDEX, 6 + len(body), cid
            head["bytes"] = len(body)
            index_offsets[cid] = self.pos
            self._write(head.tobytes() + body)
            self._counts[cid] = self._counts.get(cid, 0) + len(rows)
        self._chunks += 1
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=t0, message_end_time=t1, chunk_start_offset=start, chunk_length=chunk_length,
            message_index_offsets=index_offsets, message_index_length=self.pos - index_start, compression="zstd",
            compressed_size=len(compressed), uncompressed_size=len(data),
        ))  # fmt: skip

    def metadata(self, name: str, data: dict[str, str]) -> None:
        start = self.pos
        self._record(Metadata(name=name, metadata=dict(data)))
        self._metadata += 1
        self._metadata_indexes.append(MetadataIndex(offset=start, length=self.pos - start, name=name))

    def attach(self, name: str, media_type: str, data: bytes, log_time: int, create_time: int) -> None:
        start = self.pos
        self._record(Attachment(log_time=log_time, create_time=create_time, name=name, media_type=media_type,
                                data=bytes(data)))  # fmt: skip
        self._attachments += 1
        self._attachment_indexes.append(AttachmentIndex(
            offset=start, length=self.pos - start, log_time=log_time, create_time=create_time, data_size=len(data),
            name=name, media_type=media_type,
        ))  # fmt: skip

    def close(self) -> None:
        """The last chunk, the data section's end, the summary with its offsets, the footer and the magic."""
        self.flush()
        self._record(DataEnd(data_section_crc=0))
        summary_start = self.pos
        b, offsets = RecordBuilder(), []
        schemas = [x for x in self._schemas if x.id in self._declared_schemas]
        channels = [x for x in self._channels if x.id in self._declared]
        statistics = Statistics(
            message_count=sum(self._counts.values()), schema_count=len(schemas),
            channel_count=len(channels), attachment_count=self._attachments, metadata_count=self._metadata,
            chunk_count=self._chunks, message_start_time=self._first or 0, message_end_time=self._last or 0,
            channel_message_counts=dict(self._counts),
        )  # fmt: skip
        groups = ((Opcode.SCHEMA, schemas), (Opcode.CHANNEL, channels), (Opcode.STATISTICS, [statistics]),
                  (Opcode.CHUNK_INDEX, self._chunk_indexes), (Opcode.ATTACHMENT_INDEX, self._attachment_indexes),
                  (Opcode.METADATA_INDEX, self._metadata_indexes))  # fmt: skip
        for opcode, records in groups:
            if records:
                at = b.count
                for r in records:
                    r.write(b)
                offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + at,
                                             group_length=b.count - at))  # fmt: skip
        offset_start = summary_start + b.count
        for o in offsets:
            o.write(b)
        self._write(b.end())
        self._record(Footer(summary_start=summary_start, summary_offset_start=offset_start, summary_crc=0))
        self._write(MAGIC)
