"""How an MCAP log's bytes split between data and indexes, and how much a SIGKILL loses.

    python scripts/mcap_layout.py FILE.mcap [FILE.mcap ...]

Index share: MessageIndex, ChunkIndex, AttachmentIndex, MetadataIndex, Statistics and
SummaryOffset records over the file size (records are walked raw: opcode, length, content).
Worst loss on a kill: the simulated time the longest chunk spans (the writer's unfinished
chunk is what a kill leaves unreadable).
"""

from __future__ import annotations

import sys

from mcap.reader import make_reader

INDEX_OPCODES = {0x07: "MessageIndex", 0x08: "ChunkIndex", 0x0A: "AttachmentIndex", 0x0B: "Statistics",
                 0x0D: "MetadataIndex", 0x0E: "SummaryOffset"}  # fmt: skip


def layout(path: str) -> dict:
    data = open(path, "rb").read()
    i, index_bytes, chunk_bytes = 8, 0, 0
    while i + 9 <= len(data) - 8:
        op, length = data[i], int.from_bytes(data[i + 1 : i + 9], "little")
        if op in INDEX_OPCODES:
            index_bytes += 9 + length
        elif op == 0x06:
            chunk_bytes += 9 + length
        i += 9 + length
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    spans = [(c.message_end_time - c.message_start_time) / 1e9 for c in chunks]
    return {
        "bytes": len(data),
        "index_share": index_bytes / len(data),
        "chunk_share": chunk_bytes / len(data),
        "chunks": len(chunks),
        "max_chunk_span_s": max(spans, default=0.0),
    }


if __name__ == "__main__":
    for p in sys.argv[1:]:
        r = layout(p)
        print(
            f"{p}: {r['bytes'] / 1e6:.2f} MB, index share {100 * r['index_share']:.1f} %, {r['chunks']} chunks, "
            f"longest chunk {r['max_chunk_span_s']:.3f} s of simulated time"
        )
