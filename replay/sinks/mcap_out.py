"""The augmented-MCAP writer: the input's records copied raw, plus new ``/silm/`` channels.

The file is written under a temporary name beside the target and renamed
when :meth:`AugmentedMcapWriter.finish` completes; :meth:`abort` removes it.
An existing target is refused unless ``force``. Messages must be given in
log-time order (the pipeline's reorder buffer sees to it).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import IO, Self

from mcap.writer import CompressionType, Writer

from replay import ReplayError, __version__
from replay.sinks.outfile import OutputExistsError, check_target, remove_stale_temps, temp_path
from replay.sources.base import AttachmentRecord, ChannelInfo, MetadataRecord

__all__ = ["AugmentedMcapWriter", "OutputExistsError", "OutputWriteError", "TempOutput"]


class OutputWriteError(ReplayError):
    """The output file could not be written."""


class TempOutput:
    """The output file under a temporary name beside ``path``, renamed on :meth:`commit`.

    Temporary files of ``path`` left by dead processes are removed first
    (:func:`replay.sinks.outfile.remove_stale_temps`).

    Raises:
        OutputExistsError: ``path`` exists and not ``force``.
        OutputWriteError: the directory is missing or the temporary file cannot be created.
    """

    def __init__(self, path: Path, force: bool = False, buffered: bool = True) -> None:
        self.path = path
        check_target(path, force)
        if not path.parent.is_dir():
            raise OutputWriteError(f"{path}: output directory {path.parent} does not exist")
        remove_stale_temps(path)
        self.tmp_path = temp_path(path)
        try:
            self.stream: IO[bytes] = self.tmp_path.open("wb", buffering=-1 if buffered else 0)
        except OSError as err:
            raise OutputWriteError(f"{self.tmp_path}: cannot create output: {err}") from None
        self._done = False
        self.committed = False  # renamed to the target

    def write(self, data: bytes) -> None:
        """Append bytes (all of them, also on an unbuffered stream)."""
        view = memoryview(data)
        while view:
            n = self.stream.write(view)
            view = view[n or 0 :]

    def commit(self) -> Path:
        """Close the file and rename it to the target; returns the target."""
        try:
            self.stream.close()
            os.replace(self.tmp_path, self.path)
        except OSError as err:
            self.abort()
            raise OutputWriteError(f"{self.path}: could not finish output: {err}") from None
        self._done = self.committed = True
        return self.path

    def abort(self) -> None:
        """Drop the partial output (temporary file removed; target untouched)."""
        if self._done:
            return
        self._done = True
        try:
            self.stream.close()
        finally:
            self.tmp_path.unlink(missing_ok=True)


class OutputContext:
    """``with writer:`` — the output is committed by ``finish()`` inside the block; a block
    left any other way (an error, an interrupt, no ``finish``) drops the partial output."""

    _out: TempOutput

    def abort(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        if not self._out.committed:
            self.abort()


class AugmentedMcapWriter(OutputContext):
    """Writes one output MCAP.

    Args:
        path: Target path (``<log>.silm.mcap``).
        profile: MCAP profile, ``ros2`` or ``ros1``.
        force: Overwrite an existing target.
        chunk_size: MCAP chunk size in bytes.
        compression: ``zstd``, ``lz4`` or ``none``.

    Raises:
        OutputExistsError: ``path`` exists and not ``force``.
        OutputWriteError: the temporary file cannot be created.
    """

    def __init__(
        self,
        path: Path,
        profile: str = "ros2",
        force: bool = False,
        chunk_size: int = 4 * 1024 * 1024,
        compression: str = "zstd",
    ) -> None:
        self.path = path
        self._out = TempOutput(path, force)
        self.tmp_path = self._out.tmp_path
        self._stream = self._out.stream
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}.get(
            compression, CompressionType.NONE
        )
        self._writer = Writer(self._stream, chunk_size=chunk_size, compression=comp)
        try:
            self._writer.start(profile=profile, library=f"silm-replay {__version__}")
        except OSError as err:
            self.abort()
            raise self._failed(err) from None
        self._schemas: dict[tuple[str, str, bytes], int] = {}
        self._channel_ids: dict[int, int] = {}
        self.messages_written = 0
        self._last_log_time = -1
        self.out_of_order = 0

    def _schema_id(self, name: str, encoding: str, data: bytes) -> int:
        if not encoding:
            return 0
        key = (name, encoding, data)
        if key not in self._schemas:
            self._schemas[key] = self._writer.register_schema(name, encoding, data)
        return self._schemas[key]

    def copy_channel(self, ch: ChannelInfo, fallback_schema: tuple[str, str, bytes] | None) -> int:
        """Register an input channel (its own schema, else ``fallback_schema``); returns its id."""
        if ch.schema_encoding and ch.schema_text:
            schema = (ch.schema_name, ch.schema_encoding, ch.schema_text.encode())
        else:
            schema = fallback_schema or ("", "", b"")
        sid = self._schema_id(*schema)
        cid = self._writer.register_channel(ch.topic, ch.message_encoding, sid, dict(ch.metadata))
        self._channel_ids[ch.id] = cid
        return cid

    def new_channel(self, topic: str, message_encoding: str, schema: tuple[str, str, bytes]) -> int:
        """Register a new (``/silm/``) channel; returns the output channel id."""
        return self._writer.register_channel(topic, message_encoding, self._schema_id(*schema), {})

    def output_channel(self, input_channel_id: int) -> int:
        """Output id of an input channel registered with :meth:`copy_channel`."""
        return self._channel_ids[input_channel_id]

    def write(
        self,
        channel_id: int,
        log_time_ns: int,
        publish_time_ns: int,
        data: bytes,
        sequence: int = 0,
    ) -> None:
        """Write one message record (output channel id)."""
        if log_time_ns < self._last_log_time:
            self.out_of_order += 1
        self._last_log_time = max(self._last_log_time, log_time_ns)
        try:
            self._writer.add_message(channel_id, log_time_ns, data, publish_time_ns, sequence)
        except OSError as err:  # disk full (ENOSPC), I/O error
            raise self._failed(err) from None
        self.messages_written += 1

    def _failed(self, err: OSError) -> OutputWriteError:
        return OutputWriteError(f"{self.path}: could not write output: {err.strerror or err}")

    def copy_metadata(self, records: Iterable[MetadataRecord]) -> None:
        """Copy metadata records verbatim."""
        try:
            for m in records:
                self._writer.add_metadata(m.name, dict(m.data))
        except OSError as err:
            raise self._failed(err) from None

    def copy_attachments(self, records: Iterable[AttachmentRecord]) -> None:
        """Copy attachments verbatim."""
        try:
            for a in records:
                self._writer.add_attachment(
                    a.create_time_ns, a.log_time_ns, a.name, a.media_type, a.data
                )
        except OSError as err:
            raise self._failed(err) from None

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Add a new metadata record (e.g. the run record)."""
        try:
            self._writer.add_metadata(name, data)
        except OSError as err:
            raise self._failed(err) from None

    def finish(self) -> Path:
        """Complete the file and rename it to the target; returns the target."""
        try:
            self._writer.finish()
        except OSError as err:
            self.abort()
            raise OutputWriteError(
                f"{self.path}: could not finish output: {err.strerror or err}"
            ) from None
        return self._out.commit()

    def abort(self) -> None:
        """Drop the partial output (temporary file removed; target untouched)."""
        self._out.abort()
