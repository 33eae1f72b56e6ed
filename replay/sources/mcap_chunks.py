"""Chunk-level reading of an indexed MCAP, for copying its chunks into the output unchanged.

Each chunk is read as bytes (the Chunk record and the MessageIndex records after
it, exactly as in the file) and decompressed once to list its messages: log
time and channel of every message, and the payload only of the channels the
caller asks for. A worker thread reads and decompresses the next chunks while
the caller works on the current one (file reads and zstd/lz4 release the GIL).

:func:`chunk_copy_problem` says whether a file's layout allows this: every
chunk indexed, chunks not overlapping in log time (so chunk order is log-time
order), message indexes for every chunk, right after it, a known compression.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Collection, Iterator, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.records import ChunkIndex

from replay.sources.base import ChannelInfo, CorruptLogError, RawMessage, plain_error

try:
    import zstandard
except ImportError:  # mcap's zstd support is optional
    zstandard = None  # type: ignore[assignment]
try:
    import lz4.frame as lz4_frame
except ImportError:
    lz4_frame = None

_CHUNK_OP = 0x06
_MESSAGE_OP = 0x05
_MESSAGE_INDEX_OP = 0x07
_RECORD_HEAD = struct.Struct("<BQ")
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression len
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel, sequence, log time, publish time
_U64 = struct.Struct("<Q")
_ERRORS: tuple[type[Exception], ...] = (
    struct.error,
    ValueError,
    KeyError,
    OSError,
    RuntimeError,
    OverflowError,
    MemoryError,
    UnicodeDecodeError,
    *([zstandard.ZstdError] if zstandard is not None else []),
)
_MAX_CHUNK = 1 << 32
"""Largest uncompressed chunk read (bytes); a size field above it is damage, not data."""
_MAX_ID = 0xFFFF - 16
"""Channel and schema ids must leave room for the ``/silm/`` ones (MCAP ids are u16)."""

Entry = tuple[int, int, RawMessage | None]
"""(log time, channel id, the message when its channel was asked for)."""


@dataclass(frozen=True, slots=True)
class ChunkCopy:
    """One input chunk as bytes, ready to be written again unchanged.

    Attributes:
        index: the input's ChunkIndex record of it.
        counts: messages per channel id in the chunk.

    Its bytes are the Chunk record and the MessageIndex records after it:
    ``index.chunk_length + index.message_index_length`` bytes of the input from
    ``index.chunk_start_offset`` (copied file to file by the writer).
    """

    index: ChunkIndex
    counts: dict[int, int]

    @property
    def length(self) -> int:
        """Bytes to copy: the chunk record and its message indexes."""
        return int(self.index.chunk_length + self.index.message_index_length)

    @property
    def start_ns(self) -> int:
        """Log time of the chunk's first message."""
        return int(self.index.message_start_time)


def _supported(compression: str) -> bool:
    if compression == "":
        return True
    if compression == "zstd":
        return zstandard is not None
    return compression == "lz4" and lz4_frame is not None


def chunk_copy_problem(chunk_indexes: Collection[ChunkIndex], max_id: int) -> str | None:
    """Why a file's chunks cannot be copied as they are; ``None`` when they can.

    Args:
        chunk_indexes: the summary's ChunkIndex records.
        max_id: the largest channel or schema id of the file.
    """
    if not chunk_indexes:
        return "no chunk index"
    if max_id > _MAX_ID:
        return f"channel/schema id {max_id} leaves no room for new channels"
    end = -1
    for ci in sorted(chunk_indexes, key=lambda c: (c.message_start_time, c.chunk_start_offset)):
        if not _supported(ci.compression):
            return f"chunk compression {ci.compression!r} not available"
        if ci.message_start_time < end:
            return "chunks overlap in log time"
        if not ci.message_index_offsets:  # readers that go by the indexes would skip it
            return "a chunk without message indexes"
        end = max(end, ci.message_end_time)
        lo = ci.chunk_start_offset + ci.chunk_length
        if any(
            not lo <= off < lo + ci.message_index_length
            for off in ci.message_index_offsets.values()
        ):
            return "message indexes not right after their chunk"
    return None


def _decompress(data: Any, compression: str, size: int) -> bytes:
    if compression == "zstd":
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        return bytes(lz4_frame.decompress(data))
    return bytes(data)


def _load(
    path: Path, ci: ChunkIndex, channels: Mapping[int, ChannelInfo], wanted: Collection[int]
) -> tuple[ChunkCopy, list[Entry]]:
    with path.open("rb") as f:
        f.seek(ci.chunk_start_offset)
        data = f.read(ci.chunk_length)
        indexes = f.read(ci.message_index_length)
    _check_indexes(path, ci, indexes)
    if len(data) != ci.chunk_length:
        raise CorruptLogError(f"{path}: chunk at {ci.chunk_start_offset} is cut short")
    op, length = _RECORD_HEAD.unpack_from(data, 0)
    if op != _CHUNK_OP or 9 + length != ci.chunk_length:
        raise CorruptLogError(f"{path}: no chunk record at offset {ci.chunk_start_offset}")
    _, _, usize, crc, clen = _CHUNK_HEAD.unpack_from(data, 9)
    where = f"{path}: chunk at byte {ci.chunk_start_offset}"
    if usize != ci.uncompressed_size or usize > _MAX_CHUNK:
        raise CorruptLogError(
            f"{where}: its size field ({usize} bytes) is out of range "
            f"(the index says {ci.uncompressed_size}; damaged)"
        )
    pos = 9 + _CHUNK_HEAD.size
    compression = data[pos : pos + clen].decode()
    (rlen,) = _U64.unpack_from(data, pos + clen)
    pos += clen + 8
    if pos + rlen > len(data):
        raise CorruptLogError(f"{where}: its records' length field is out of range (damaged)")
    records = _decompress(memoryview(data)[pos : pos + rlen], compression, usize)
    if len(records) != usize:
        raise CorruptLogError(f"{where}: holds {len(records)} bytes, not the {usize} it says")
    if crc and zlib.crc32(records) != crc:  # the copy would carry damaged bytes on
        raise CorruptLogError(
            f"{where} (log time {ci.message_start_time}-"
            f"{ci.message_end_time} ns) fails its CRC check: damaged"
        )
    entries: list[Entry] = []
    counts: dict[int, int] = {}
    pos, end = 0, len(records)
    while pos < end:
        op, length = _RECORD_HEAD.unpack_from(records, pos)
        if op == _MESSAGE_OP:
            cid, seq, log_ns, pub_ns = _MESSAGE_HEAD.unpack_from(records, pos + 9)
            counts[cid] = counts.get(cid, 0) + 1
            raw = None
            if cid in wanted:
                raw = RawMessage(
                    channels[cid], log_ns, pub_ns, records[pos + 31 : pos + 9 + length], seq
                )
            entries.append((log_ns, cid, raw))
        pos += 9 + length
    if pos != end:
        raise CorruptLogError(f"{path}: chunk at {ci.chunk_start_offset} has a torn record")
    entries.sort(key=_log_time)
    return ChunkCopy(ci, counts), entries


def _check_indexes(path: Path, ci: ChunkIndex, data: bytes) -> None:
    """The MessageIndex records after a chunk (copied with it) must be whole records.

    Raises:
        CorruptLogError: a record is not a MessageIndex or its lengths run past the region.
    """
    where = f"{path}: message indexes of the chunk at byte {ci.chunk_start_offset}"
    if len(data) != ci.message_index_length:
        raise CorruptLogError(f"{where} are cut short")
    pos = 0
    while pos < len(data):
        if pos + 9 + 6 > len(data):
            raise CorruptLogError(f"{where} end inside a record (damaged)")
        op, length = _RECORD_HEAD.unpack_from(data, pos)
        (n,) = struct.unpack_from("<I", data, pos + 11)  # after the u16 channel id
        if op != _MESSAGE_INDEX_OP or length != 6 + n or n % 16 or pos + 9 + length > len(data):
            raise CorruptLogError(
                f"{where}: a record's opcode or length field is out of range (damaged)"
            )
        pos += 9 + length


def _log_time(e: Entry) -> int:
    return e[0]


def iter_chunks(
    path: Path,
    chunk_indexes: Collection[ChunkIndex],
    channels: Mapping[int, ChannelInfo],
    wanted: Collection[int],
    prefetch: int = 2,
) -> Iterator[tuple[ChunkCopy, list[Entry]]]:
    """Every chunk in log-time order with its messages (see the module doc).

    Args:
        path: the MCAP file (opened afresh by the worker).
        chunk_indexes: the summary's ChunkIndex records (checked by
            :func:`chunk_copy_problem`).
        channels: channel id → channel of the file.
        wanted: channel ids whose payloads the caller needs.
        prefetch: chunks read ahead.

    Raises:
        CorruptLogError: a chunk cannot be read or decompressed.
    """
    order = sorted(chunk_indexes, key=lambda c: (c.message_start_time, c.chunk_start_offset))
    wanted = frozenset(wanted)
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="mcap-chunks") as pool:
        ahead: list[Future[tuple[ChunkCopy, list[Entry]]]] = []
        try:
            for i in range(len(order)):
                while len(ahead) <= prefetch and i + len(ahead) < len(order):
                    ahead.append(pool.submit(_load, path, order[i + len(ahead)], channels, wanted))
                try:
                    item = ahead.pop(0).result()
                except CorruptLogError:
                    raise
                except _ERRORS as err:
                    raise CorruptLogError(
                        f"{path}: could not read a chunk: {plain_error(err)}"
                    ) from None
                yield item
        finally:
            for fut in ahead:
                fut.cancel()
