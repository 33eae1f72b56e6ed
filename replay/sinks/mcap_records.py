"""The records the chunk-copying writer builds itself: ``/silm/`` chunks and the summary section.

:class:`SilmChunk` gathers the ``/silm/`` messages of one output chunk and builds its Chunk
and MessageIndex records with their ChunkIndex; :func:`summary_section` builds the summary
section (its SummaryOffset records included) and the Footer. The writer, its thread and its
file are :class:`replay.sinks.mcap_copy.ChunkCopyWriter`'s.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterable

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    Footer,
    MessageIndex,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

_MESSAGE = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log time, publish time


class SilmChunk:
    """The ``/silm/`` messages waiting for their chunk."""

    def __init__(self) -> None:
        self.parts: list[bytes] = []
        self.size = 0
        self.start = self.end = 0
        self.index: dict[int, list[tuple[int, int]]] = {}

    def add(self, channel_id: int, log_ns: int, publish_ns: int, data: bytes, seq: int) -> None:
        if not self.parts:
            self.start = log_ns
        self.start, self.end = min(self.start, log_ns), max(self.end, log_ns)
        self.index.setdefault(channel_id, []).append((log_ns, self.size))
        head = _MESSAGE.pack(Opcode.MESSAGE, 22 + len(data), channel_id, seq, log_ns, publish_ns)
        self.parts += (head, data)
        self.size += len(head) + len(data)

    def records(
        self, data: bytes, packed: bytes, compression: str, pos: int
    ) -> tuple[bytes, ChunkIndex]:
        """The Chunk of ``data`` (the joined :attr:`parts`; ``packed``: them compressed with
        ``compression``) and its MessageIndex records, written at file offset ``pos``, and
        their ChunkIndex."""
        b = RecordBuilder()
        Chunk(
            compression=compression,
            data=packed,
            message_end_time=self.end,
            message_start_time=self.start,
            uncompressed_crc=zlib.crc32(data),
            uncompressed_size=len(data),
        ).write(b)
        chunk_len = b.count
        offsets = {}
        for cid, entries in self.index.items():
            offsets[cid] = pos + b.count
            MessageIndex(cid, entries).write(b)
        index = ChunkIndex(
            chunk_length=chunk_len,
            chunk_start_offset=pos,
            compression=compression,
            compressed_size=len(packed),
            message_end_time=self.end,
            message_index_length=b.count - chunk_len,
            message_index_offsets=offsets,
            message_start_time=self.start,
            uncompressed_size=len(data),
        )
        return b.end(), index


def summary_section(
    start: int,
    schemas: Iterable[Schema],
    channels: Iterable[Channel],
    stats: Statistics,
    chunk_indexes: Iterable[ChunkIndex],
    attachment_indexes: Iterable[AttachmentIndex],
    metadata_indexes: Iterable[MetadataIndex],
) -> bytes:
    """The summary section at file offset ``start`` (each group of records, then a
    SummaryOffset for each group that has any) and the Footer after it."""
    b = RecordBuilder()
    offsets = []
    groups: list[
        tuple[
            int,
            Iterable[Schema | Channel | Statistics | ChunkIndex | AttachmentIndex | MetadataIndex],
        ]
    ] = [
        (Opcode.SCHEMA, schemas),
        (Opcode.CHANNEL, channels),
        (Opcode.STATISTICS, [stats]),
        (Opcode.CHUNK_INDEX, chunk_indexes),
        (Opcode.ATTACHMENT_INDEX, attachment_indexes),
        (Opcode.METADATA_INDEX, metadata_indexes),
    ]
    for opcode, records in groups:
        group_start = b.count
        for r in records:
            r.write(b)
        if b.count > group_start:
            offsets.append(SummaryOffset(opcode, start + group_start, b.count - group_start))
    offset_start = start + b.count
    for o in offsets:
        o.write(b)
    summary = b.end()
    crc = zlib.crc32(summary)
    crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, start, offset_start), crc)
    fb = RecordBuilder()
    Footer(summary_start=start, summary_offset_start=offset_start, summary_crc=crc).write(fb)
    return summary + fb.end()
