"""MCAP backend: any ROS profile (ROS 2 CDR, ROS 1), indexed or truncated.

An indexed file (it has a summary) is read through its chunk indexes in
log-time order. A file without a usable summary (a recording that crashed)
is read linearly up to the cut, with a warning; its channels and counts come
from one scan at open.
"""

from __future__ import annotations

import heapq
import struct
from collections.abc import Collection, Iterator
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import McapError

try:
    import zstandard
except ImportError:  # mcap's zstd support is optional
    zstandard = None  # type: ignore[assignment]
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.summary import Summary

from replay.sources.base import (
    AttachmentRecord,
    ChannelInfo,
    ClosingSource,
    CorruptLogError,
    MetadataRecord,
    RawMessage,
    UnknownFormatError,
    normalise_msgtype,
    plain_error,
)
from replay.sources.mcap_chunks import ChunkCopy, Entry, chunk_copy_problem, iter_chunks

MCAP_MAGIC = b"\x89MCAP0\r\n"
# What reading a damaged file can raise: the mcap library's errors, struct/EOF errors of
# a torn record, and the decompressors' own (zstandard.ZstdError, lz4's RuntimeError).
_READ_ERRORS: tuple[type[Exception], ...] = (
    McapError,
    struct.error,
    ValueError,
    EOFError,
    KeyError,
    IndexError,
    OSError,
    RuntimeError,
    OverflowError,
    MemoryError,
    *([zstandard.ZstdError] if zstandard is not None else []),
)
# Linear reads of unindexed files sort messages within this log-time window (ns).
_LINEAR_REORDER_NS = 2_000_000_000


def is_mcap(path: Path) -> bool:
    """True when ``path`` is a file starting with the MCAP magic."""
    if not path.is_file():
        return False
    with path.open("rb") as f:
        return f.read(len(MCAP_MAGIC)) == MCAP_MAGIC


def _encoding_of(channel: Channel) -> str:
    enc = channel.message_encoding
    return "ros1" if enc == "ros1" else enc


def _channel_info(channel: Channel, schema: Schema | None, count: int) -> ChannelInfo:
    name = schema.name if schema is not None else ""
    text = schema.data.decode("utf-8", errors="replace") if schema is not None else ""
    return ChannelInfo(
        id=channel.id,
        topic=channel.topic,
        msgtype=normalise_msgtype(name) if name else "",
        message_encoding=_encoding_of(channel),
        schema_name=name,
        schema_encoding=schema.encoding if schema is not None else "",
        schema_text=text,
        metadata=dict(channel.metadata),
        message_count=count,
    )


class McapSource(ClosingSource):
    """A single MCAP file as a :class:`~replay.sources.base.LogSource`.

    Args:
        path: The ``.mcap`` file.

    Raises:
        UnknownFormatError: the file does not start with the MCAP magic.
        CorruptLogError: nothing could be read from it.
    """

    def __init__(self, path: Path) -> None:
        self.paths: tuple[Path, ...] = (path,)
        self.path = path
        self.warnings: list[str] = []
        if not is_mcap(path):
            raise UnknownFormatError(f"{path}: not an MCAP file (no MCAP magic at its start)")
        self._file: IO[bytes] = path.open("rb")
        self._summary = self._read_summary()
        self._channels: dict[int, ChannelInfo] = {}
        self._counts: dict[int, int] = {}
        self._range = (0, 0)
        self._metadata: list[MetadataRecord] = []
        self._attachments: list[AttachmentRecord] = []
        self._indexed = self._summary is not None and bool(self._summary.chunk_indexes)
        if self._summary is not None and self._indexed:
            self._from_summary(self._summary)
        else:
            self._scan()
        encodings = {c.message_encoding for c in self._channels.values()}
        self.profile = "ros1" if encodings == {"ros1"} else "ros2"

    # ------------------------------------------------------------------ open
    def _read_summary(self) -> Summary | None:
        try:
            self._file.seek(0)
            return SeekingReader(self._file).get_summary()
        except _READ_ERRORS:
            return None

    def _from_summary(self, summary: Summary) -> None:
        stats = summary.statistics
        counts = dict(stats.channel_message_counts) if stats is not None else {}
        for cid, ch in sorted(summary.channels.items()):
            schema = summary.schemas.get(ch.schema_id)
            if ch.schema_id and schema is None:  # the mcap reader fails on its messages
                raise CorruptLogError(
                    f"{self.path}: damaged summary: channel {ch.topic} names "
                    f"schema {ch.schema_id}, which the file lacks"
                )
            self._channels[cid] = _channel_info(ch, schema, counts.get(cid, 0))
        self._counts = {cid: counts.get(cid, 0) for cid in self._channels}
        if stats is not None and stats.message_count:
            self._range = (stats.message_start_time, stats.message_end_time)
        else:
            starts = [c.message_start_time for c in summary.chunk_indexes]
            ends = [c.message_end_time for c in summary.chunk_indexes]
            self._range = (min(starts), max(ends)) if starts else (0, 0)
        self._file.seek(0)
        reader = SeekingReader(self._file)
        try:
            self._metadata = [
                MetadataRecord(m.name, dict(m.metadata)) for m in reader.iter_metadata()
            ]
            self._attachments = [_attachment(a) for a in reader.iter_attachments()]
        except _READ_ERRORS as err:
            raise CorruptLogError(
                f"{self.path}: could not read metadata/attachments: {plain_error(err)}"
            ) from None

    def _records(self) -> Iterator[Any]:
        """Records in file order up to the end or the first unreadable byte."""
        self._file.seek(0)
        reader = StreamReader(self._file, record_size_limit=2**31, validate_crcs=True)
        it = reader.records
        while True:
            try:
                record = next(it)
            except StopIteration:
                return
            except _READ_ERRORS as err:
                self._note_cut(err)
                return
            yield record

    def _note_cut(self, err: Exception) -> None:
        pos = self._file.tell()
        what = plain_error(err)
        msg = (
            f"{self.path}: file ends early (truncated recording?): read up to the cut "
            f"near byte {pos}"
            if "ends inside" in what
            else f"{self.path}: unreadable from near byte {pos} ({what}): read up to there"
        )
        if msg not in self.warnings:
            self.warnings.append(msg)

    def _scan(self) -> None:
        schemas: dict[int, Schema] = {}
        raw_channels: dict[int, Channel] = {}
        counts: dict[int, int] = {}
        first, last = None, None
        for rec in self._records():
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                raw_channels[rec.id] = rec
            elif isinstance(rec, Message):
                counts[rec.channel_id] = counts.get(rec.channel_id, 0) + 1
                first = rec.log_time if first is None else min(first, rec.log_time)
                last = rec.log_time if last is None else max(last, rec.log_time)
            elif isinstance(rec, Metadata):
                self._metadata.append(MetadataRecord(rec.name, dict(rec.metadata)))
            elif isinstance(rec, Attachment):
                self._attachments.append(_attachment(rec))
        if not raw_channels and not self.warnings and first is None:
            pass  # a valid, empty MCAP
        elif not raw_channels:
            raise CorruptLogError(f"{self.path}: no readable MCAP records (corrupt file)")
        for cid, ch in sorted(raw_channels.items()):
            self._channels[cid] = _channel_info(ch, schemas.get(ch.schema_id), counts.get(cid, 0))
        self._counts = {cid: counts.get(cid, 0) for cid in self._channels}
        self._range = (first or 0, last or 0)

    # --------------------------------------------------------------- LogSource
    def channels(self) -> list[ChannelInfo]:
        """All channels, in id order."""
        return list(self._channels.values())

    def time_range_ns(self) -> tuple[int, int]:
        """First and last message log time (ns)."""
        return self._range

    def message_counts(self) -> dict[int, int]:
        """Messages per channel id."""
        return dict(self._counts)

    def definitions(self) -> dict[str, str]:
        """``pkg/msg/Type`` → schema text, for channels whose schema has text."""
        return {c.msgtype: c.schema_text for c in self._channels.values() if c.schema_text}

    def metadata(self) -> list[MetadataRecord]:
        """Metadata records of the file."""
        return list(self._metadata)

    def attachments(self) -> list[AttachmentRecord]:
        """Attachments of the file."""
        return list(self._attachments)

    def raw_messages(
        self,
        start_ns: int | None = None,
        end_ns: int | None = None,
        topics: Collection[str] | None = None,
    ) -> Iterator[RawMessage]:
        """Messages with ``start_ns <= log_time < end_ns`` (on ``topics``) in log-time order."""
        if self._indexed:
            yield from self._indexed_messages(start_ns, end_ns, topics)
        else:
            yield from self._linear_messages(start_ns, end_ns, topics)

    def _indexed_messages(
        self, start_ns: int | None, end_ns: int | None, topics: Collection[str] | None
    ) -> Iterator[RawMessage]:
        self._file.seek(0)
        reader = SeekingReader(self._file, record_size_limit=2**31, validate_crcs=True)
        try:
            for _, ch, msg in reader.iter_messages(
                topics=list(topics) if topics is not None else None,
                starting_at=start_ns,
                ending_before=end_ns,
                log_time_order=True,
            ):
                yield RawMessage(
                    self._channels[ch.id], msg.log_time, msg.publish_time, msg.data, msg.sequence
                )
        except _READ_ERRORS as err:
            raise CorruptLogError(
                f"{self.path}: could not read messages: {plain_error(err)}"
            ) from None

    def _linear_messages(
        self, start_ns: int | None, end_ns: int | None, topics: Collection[str] | None
    ) -> Iterator[RawMessage]:
        heap: list[tuple[int, int, RawMessage]] = []
        n = 0
        for rec in self._records():
            if not isinstance(rec, Message) or rec.channel_id not in self._channels:
                continue
            if topics is not None and self._channels[rec.channel_id].topic not in topics:
                continue
            if start_ns is not None and rec.log_time < start_ns:
                continue
            if end_ns is not None and rec.log_time >= end_ns:
                continue
            raw = RawMessage(
                self._channels[rec.channel_id],
                rec.log_time,
                rec.publish_time,
                rec.data,
                rec.sequence,
            )
            heapq.heappush(heap, (rec.log_time, n, raw))
            n += 1
            while heap and heap[0][0] < rec.log_time - _LINEAR_REORDER_NS:
                yield heapq.heappop(heap)[2]
        while heap:
            yield heapq.heappop(heap)[2]

    # ------------------------------------------------------------ chunk copy
    def chunk_copy_problem(self) -> str | None:
        """Why this file's chunks cannot be copied unchanged; ``None`` when they can."""
        s = self._summary
        if s is None or not self._indexed:
            return "no summary with chunk indexes"
        if self.warnings:
            return "the file has read warnings"
        return chunk_copy_problem(s.chunk_indexes, max([0, *s.channels, *s.schemas]))

    def summary_records(self) -> tuple[dict[int, Schema], dict[int, Channel]]:
        """The summary's Schema and Channel records by id (indexed files only)."""
        if self._summary is None:
            return {}, {}
        return dict(self._summary.schemas), dict(self._summary.channels)

    def chunks(self, wanted: Collection[int]) -> Iterator[tuple[ChunkCopy, list[Entry]]]:
        """Every chunk as bytes with its messages (see :mod:`replay.sources.mcap_chunks`).

        Only when :meth:`chunk_copy_problem` is ``None``; ``wanted``: channel ids whose
        payloads are needed.
        """
        assert self._summary is not None
        return iter_chunks(self.path, self._summary.chunk_indexes, self._channels, wanted)

    def close(self) -> None:
        """Close the file."""
        self._file.close()


def _attachment(a: Attachment) -> AttachmentRecord:
    return AttachmentRecord(a.log_time, a.create_time, a.name, a.media_type, a.data)
