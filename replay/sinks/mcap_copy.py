"""The augmented MCAP, written with the input's chunks copied byte for byte.

Layout: the input's Schema and Channel records (their ids kept, since a copied
chunk's bytes name them), the new ``/silm/`` ones (ids above the input's), the
copied metadata and attachments, then each input chunk with its MessageIndex
records exactly as in the input, each followed by a chunk of the ``/silm/``
messages from its start time up to the next input chunk's (so ``/silm/`` chunks
overlap input chunks in log time; readers merge them through the chunk
index). Then DataEnd and a rebuilt summary section: Schema, Channel,
Statistics, ChunkIndex (input chunks at their new offsets), AttachmentIndex,
MetadataIndex and SummaryOffset records, and the Footer. The ``/silm/`` chunks and the
summary section are built by :mod:`replay.sinks.mcap_records`.

The temporary-file and rename behaviour is :class:`~replay.sinks.mcap_out.AugmentedMcapWriter`'s.
The bytes are written by one worker thread, in the order the calls came
(compression, CRCs and file writes release the GIL): the caller only queues.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import IO

from mcap.data_stream import RecordBuilder
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
)

from replay import __version__
from replay.sinks.mcap_out import OutputContext, OutputWriteError, TempOutput
from replay.sinks.mcap_records import SilmChunk, summary_section
from replay.sources.base import AttachmentRecord, ChannelInfo, MetadataRecord
from replay.sources.mcap_chunks import ChunkCopy, lz4_frame, zstandard

_MAGIC = b"\x89MCAP0\r\n"


class ChunkCopyWriter(OutputContext):
    """Writes one output MCAP around copied input chunks (see the module doc).

    Args:
        path: Target path.
        source: the input MCAP the chunks are copied from.
        profile: MCAP profile of the input.
        force: Overwrite an existing target.
        schemas: the input's Schema records by id.
        channels: the input's Channel records by id.
        chunk_size: largest ``/silm/`` chunk (uncompressed bytes).
        compression: ``/silm/`` chunk compression: ``zstd``, ``lz4`` or ``none``.

    Raises:
        OutputExistsError: ``path`` exists and not ``force``.
        OutputWriteError: the temporary file cannot be created.
    """

    def __init__(
        self,
        path: Path,
        source: Path,
        profile: str,
        force: bool,
        schemas: Mapping[int, Schema],
        channels: Mapping[int, Channel],
        chunk_size: int = 4 * 1024 * 1024,
        compression: str = "zstd",
    ) -> None:
        self.path = path
        self._out = TempOutput(path, force, buffered=False)
        self.tmp_path = self._out.tmp_path
        try:
            self._src: IO[bytes] = source.open("rb", buffering=0)
        except OSError as err:
            self._out.abort()
            raise OutputWriteError(f"{source}: cannot read the input again: {err}") from None
        self._pending = bytearray()
        self._pos = 0
        self._chunk_size = chunk_size
        self._compression = compression if compression in ("zstd", "lz4") else ""
        self._schemas: dict[int, Schema] = dict(sorted(schemas.items()))
        self._channels: dict[int, Channel] = dict(sorted(channels.items()))
        # a new channel whose schema the input has (name, encoding, text) reuses its record
        self._new_schemas: dict[tuple[str, str, bytes], int] = {
            (sc.name, sc.encoding, sc.data): sid for sid, sc in self._schemas.items()
        }
        self._stats = Statistics(
            attachment_count=0,
            channel_count=0,
            channel_message_counts={},
            chunk_count=0,
            message_count=0,
            message_end_time=0,
            message_start_time=0,
            metadata_count=0,
            schema_count=0,
        )
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._silm = SilmChunk()
        self.messages_written = 0
        self.out_of_order = 0
        self._last_log_time = -1
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="mcap-write")
        self._jobs: deque[Future[None]] = deque()
        self._do(self._emit, _MAGIC)
        self._do(self._put, Header(profile, f"silm-replay {__version__}"))
        for s in self._schemas.values():
            self._do(self._put, s)
        for c in self._channels.values():
            self._do(self._put, c)

    # ------------------------------------------------------------ worker
    def _do(self, fn: Callable[..., None], *args: object) -> None:
        """Queue one byte-level step for the writer thread (at most 16 waiting)."""
        while self._jobs and (self._jobs[0].done() or len(self._jobs) >= 16):
            self._check(self._jobs.popleft())
        self._jobs.append(self._pool.submit(fn, *args))

    def _check(self, job: Future[None]) -> None:
        err = job.exception()
        if isinstance(err, OSError):
            raise OutputWriteError(f"{self.path}: could not write output: {err}") from None
        if err is not None:
            raise err

    def _wait(self) -> None:
        while self._jobs:
            self._check(self._jobs.popleft())

    # ------------------------------------------------------------------ bytes
    def _emit(self, data: bytes) -> None:
        self._pending += data
        self._pos += len(data)
        if len(self._pending) >= 1 << 20:
            self._flush()

    def _flush(self) -> None:
        if self._pending:
            self._out.write(bytes(self._pending))
            self._pending.clear()

    def _copy(self, offset: int, length: int) -> None:
        """Copy input bytes to the output file to file (``copy_file_range``, else read/write)."""
        self._flush()
        src, dst = self._src.fileno(), self._out.stream.fileno()
        done = 0
        if hasattr(os, "copy_file_range"):
            try:
                while done < length:
                    k = os.copy_file_range(src, dst, length - done, offset + done)
                    if k <= 0:
                        break
                    done += k
            except OSError:  # not supported between these files: read and write below
                pass
        while done < length:
            data = os.pread(src, min(length - done, 1 << 22), offset + done)
            if not data:
                raise OutputWriteError(f"{self.path}: input ended inside a chunk")
            self._out.write(data)
            done += len(data)
        self._pos += length

    def _put(self, rec: Schema | Channel | Header) -> None:
        self._record(rec)

    def _record(self, rec: Schema | Channel | Header | Metadata | Attachment | DataEnd) -> int:
        b = RecordBuilder()
        rec.write(b)
        data = b.end()
        self._emit(data)
        return len(data)

    # --------------------------------------------------------------- channels
    def copy_channel(self, ch: ChannelInfo, fallback_schema: tuple[str, str, bytes] | None) -> int:
        """An input channel keeps its id and its own schema (``fallback_schema`` unused)."""
        if ch.id not in self._channels:
            raise OutputWriteError(f"{self.path}: input channel {ch.id} not in the input summary")
        return ch.id

    def new_channel(self, topic: str, message_encoding: str, schema: tuple[str, str, bytes]) -> int:
        """Register a new (``/silm/``) channel above the input's ids; returns its id.

        A schema equal to one of the input's (name, encoding, text) is that record.
        """
        sid = 0
        if schema[1]:
            sid = self._new_schemas.get(schema, 0)
            if not sid:
                sid = max(self._schemas, default=0) + 1
                self._schemas[sid] = Schema(sid, schema[2], schema[1], schema[0])
                self._new_schemas[schema] = sid
                self._do(self._put, self._schemas[sid])
        cid = max(self._channels, default=0) + 1
        self._channels[cid] = Channel(cid, topic, message_encoding, {}, sid)
        self._do(self._put, self._channels[cid])
        return cid

    def output_channel(self, input_channel_id: int) -> int:
        """Output id of an input channel: the same id."""
        return input_channel_id

    # --------------------------------------------------------------- messages
    def _count(self, counts: Mapping[int, int], start_ns: int, end_ns: int) -> None:
        st = self._stats
        n = sum(counts.values())
        if not n:
            return
        for cid, k in counts.items():
            st.channel_message_counts[cid] = st.channel_message_counts.get(cid, 0) + k
        if st.message_count == 0:
            st.message_start_time, st.message_end_time = start_ns, end_ns
        st.message_start_time = min(st.message_start_time, start_ns)
        st.message_end_time = max(st.message_end_time, end_ns)
        st.message_count += n
        self.messages_written += n

    def write(
        self,
        channel_id: int,
        log_time_ns: int,
        publish_time_ns: int,
        data: bytes,
        sequence: int = 0,
    ) -> None:
        """Add one (``/silm/``) message to the pending ``/silm/`` chunk."""
        if log_time_ns < self._last_log_time:
            self.out_of_order += 1
        self._last_log_time = max(self._last_log_time, log_time_ns)
        self._silm.add(channel_id, log_time_ns, publish_time_ns, data, sequence)
        self._count({channel_id: 1}, log_time_ns, log_time_ns)
        if self._silm.size >= self._chunk_size:
            self._finish_silm_chunk()

    def copy_chunk(self, chunk: ChunkCopy) -> None:
        """Write one input chunk (and its message indexes) exactly as it was."""
        self._finish_silm_chunk()
        self._stats.chunk_count += 1
        self._count(chunk.counts, chunk.index.message_start_time, chunk.index.message_end_time)
        self._do(self._copy_chunk, chunk)

    def _copy_chunk(self, chunk: ChunkCopy) -> None:
        ci = chunk.index
        shift = self._pos - ci.chunk_start_offset
        self._chunk_indexes.append(
            replace(
                ci,
                chunk_start_offset=self._pos,
                message_index_offsets={k: v + shift for k, v in ci.message_index_offsets.items()},
            )
        )
        self._copy(ci.chunk_start_offset, chunk.length)

    def _compress(self, data: bytes) -> bytes:
        if self._compression == "zstd" and zstandard is not None:
            return zstandard.ZstdCompressor().compress(data)
        if self._compression == "lz4" and lz4_frame is not None:
            return bytes(lz4_frame.compress(data))
        self._compression = ""
        return data

    def _finish_silm_chunk(self) -> None:
        c = self._silm
        if not c.parts:
            return
        self._silm = SilmChunk()
        self._stats.chunk_count += 1
        self._do(self._write_silm_chunk, c)

    def _write_silm_chunk(self, c: SilmChunk) -> None:
        data = b"".join(c.parts)
        packed = self._compress(data)
        records, index = c.records(data, packed, self._compression, self._pos)
        self._chunk_indexes.append(index)
        self._emit(records)

    # ------------------------------------------------------ metadata, attachments
    def copy_metadata(self, records: Iterable[MetadataRecord]) -> None:
        """Copy metadata records verbatim."""
        for m in records:
            self.add_metadata(m.name, dict(m.data))

    def copy_attachments(self, records: Iterable[AttachmentRecord]) -> None:
        """Copy attachments verbatim."""
        for a in records:
            self._finish_silm_chunk()
            self._stats.attachment_count += 1
            self._do(self._attachment, a)

    def _attachment(self, a: AttachmentRecord) -> None:
        offset = self._pos
        length = self._record(
            Attachment(a.create_time_ns, a.log_time_ns, a.name, a.media_type, a.data)
        )
        self._attachment_indexes.append(
            AttachmentIndex(
                offset, length, a.log_time_ns, a.create_time_ns, len(a.data), a.name, a.media_type
            )
        )

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Add a metadata record (e.g. the run record)."""
        self._finish_silm_chunk()
        self._stats.metadata_count += 1
        self._do(self._metadata, name, dict(data))

    def _metadata(self, name: str, data: dict[str, str]) -> None:
        offset = self._pos
        length = self._record(Metadata(name, data))
        self._metadata_indexes.append(MetadataIndex(offset, length, name))

    # ----------------------------------------------------------------- finish
    def _summary(self) -> bytes:
        st = self._stats
        st.schema_count, st.channel_count = len(self._schemas), len(self._channels)
        return summary_section(
            self._pos,
            self._schemas.values(),
            self._channels.values(),
            st,
            self._chunk_indexes,
            self._attachment_indexes,
            self._metadata_indexes,
        )

    def finish(self) -> Path:
        """Complete the file and rename it to the target; returns the target."""
        try:
            self._finish_silm_chunk()
            self._wait()
            self._pool.shutdown()
            self._record(DataEnd(0))
            self._emit(self._summary())
            self._emit(_MAGIC)
            self._flush()
        except OSError as err:
            self.abort()
            raise OutputWriteError(f"{self.path}: could not finish output: {err}") from None
        except BaseException:
            self.abort()
            raise
        self._src.close()
        return self._out.commit()

    def abort(self) -> None:
        """Drop the partial output (temporary file removed; target untouched)."""
        self._pool.shutdown(wait=True, cancel_futures=True)
        self._jobs.clear()
        self._src.close()
        self._out.abort()
