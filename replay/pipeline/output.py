"""Output side of a run: channel setup, the log-time reorder buffer, the run record.

Input messages are copied as they are read, but through a reorder buffer
that holds ``lag_ns`` of log time, so the ``/silm/`` messages (stamped at
their prediction time, known only once its future is) land in log-time order.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import heapq
import importlib.metadata
import json
import platform
import threading
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from replay import ReplayError
from replay.decode.cdr_readers import same_layout
from replay.decode.typestore import MessageDecoder
from replay.encode import Encoder
from replay.encode.messages import MARKERS, METRICS, PREDICTED, TRACKED
from replay.sinks.mcap_copy import ChunkCopyWriter
from replay.sinks.mcap_out import AugmentedMcapWriter
from replay.sources.base import ChannelInfo
from replay.sources.mcap_chunks import ChunkCopy

SILM_TOPICS: dict[str, str] = {
    "/silm/tracks": TRACKED,
    "/silm/predictions": PREDICTED,
    "/silm/metrics": METRICS,
    "/silm/markers": MARKERS,
}
"""New output topic → message type."""

RUN_METADATA_NAME = "silm_replay_run"
_PACKAGES = (
    "silm-replay",
    "numpy",
    "scipy",
    "torch",
    "filterpy",
    "rosbags",
    "mcap",
    "mcap-ros2-support",
    "rerun-sdk",
)


_Item = tuple[int, int, int, int, Any, int]
"""(log time, arrival number, output channel id, publish time, data, sequence): tuples
order by the first two fields and compare faster than a dataclass. A copied input
chunk is an item with channel id -1, keyed by its first log time, the chunk as data."""


@dataclass
class ReorderBuffer:
    """Holds messages for ``lag_ns`` of log time and writes them in log-time order."""

    writer: AugmentedMcapWriter | ChunkCopyWriter
    lag_ns: int
    _heap: list[_Item] = field(default_factory=list)
    _seq: int = 0
    peak: int = 0

    def reserve(self, n: int) -> int:
        """Reserve ``n`` arrival numbers now for messages pushed later; returns the first.

        Messages of equal log time are written in arrival order, so a message pushed
        late with a reserved number lands where it would have had it been pushed now.
        """
        first = self._seq
        self._seq += n
        return first

    def push(
        self,
        channel_id: int,
        log_time_ns: int,
        publish_ns: int,
        data: bytes,
        sequence: int = 0,
        seq: int | None = None,
    ) -> None:
        """Queue one message (output channel id; ``seq``: a number from :meth:`reserve`)."""
        if seq is None:
            seq = self._seq
            self._seq += 1
        heapq.heappush(self._heap, (log_time_ns, seq, channel_id, publish_ns, data, sequence))
        if len(self._heap) > self.peak:
            self.peak = len(self._heap)

    def push_chunk(self, chunk: ChunkCopy) -> None:
        """Queue one input chunk to copy (written before later-stamped messages)."""
        heapq.heappush(self._heap, (chunk.start_ns, self._seq, -1, 0, chunk, 0))
        self._seq += 1

    def pending(self) -> int:
        """Items queued and not written yet."""
        return len(self._heap)

    def watermark(self, now_ns: int) -> int:
        """Messages at or before this log time are written on the next flush."""
        return now_ns - self.lag_ns

    def flush(self, upto_ns: int | None = None) -> None:
        """Write every queued message with log time <= ``upto_ns`` (all when None)."""
        h = self._heap
        w = self.writer
        while h and (upto_ns is None or h[0][0] <= upto_ns):
            log_ns, _, channel_id, publish_ns, data, sequence = heapq.heappop(h)
            if channel_id < 0:
                assert isinstance(w, ChunkCopyWriter)
                w.copy_chunk(data)
            else:
                w.write(channel_id, log_ns, publish_ns, data, sequence)


class DamagedSchemaError(ReplayError):
    """A channel's schema text is damaged and the project has no definition of its type."""


def schema_repairs(
    channels: Iterable[ChannelInfo], decoder: MessageDecoder, path: str
) -> dict[int, tuple[str, str, bytes]]:
    """The schema an output channel carries instead of the log's damaged one.

    A log definition the decoder could not use (it does not parse, or its encoding is
    not a ROS one) is not copied into the output, where rosbags could not read it: the
    channel gets the project's definition of its type (rendered by the typestore).

    Returns:
        input channel id → (name, encoding, text) of its replacement schema.

    Raises:
        DamagedSchemaError: the project knows no definition of a damaged channel's type.
    """
    out = {}
    for ch in channels:
        if ch.id not in decoder.unusable:
            continue
        text = ""
        if decoder.knows(ch):
            store = decoder.store(ch.ros_version)
            with contextlib.suppress(Exception):  # rosbags cannot render this type
                text, _ = store.generate_msgdef(ch.msgtype, ros_version=ch.ros_version)
        if not text:
            raise DamagedSchemaError(
                f"{path}: the schema of {ch.topic} ({ch.msgtype or ch.schema_name!r}) is "
                "damaged and the project has no definition of that type to write instead"
            )
        enc = "ros1msg" if ch.ros_version == 1 else "ros2msg"
        out[ch.id] = (ch.msgtype, enc, text.encode())
    return out


def setup_channels(
    writer: AugmentedMcapWriter | ChunkCopyWriter,
    channels: Iterable[ChannelInfo],
    decoder: MessageDecoder,
    encoder: Encoder,
    warnings: list[str] | None = None,
) -> dict[str, int]:
    """Copy every input channel (schemas filled in where the log has none); add ``/silm/``.

    A ``/silm/`` type the input also carries gets the input's schema record, so the
    output has one schema per type name (:func:`silm_schemas`).

    Args:
        warnings: gets the definitions of the log that could not be used and each
            ``/silm/`` type whose input definition has other fields than the project's.

    Returns:
        ``/silm/`` topic → output channel id.
    """
    channels = list(channels)
    repairs = schema_repairs(channels, decoder, "input")
    for k, ch in enumerate(channels):
        if ch.id in repairs:
            name, enc, data = repairs[ch.id]
            ch = channels[k] = replace(
                ch, schema_name=name, schema_encoding=enc, schema_text=data.decode()
            )
            if warnings is not None:
                warnings.append(
                    f"{ch.topic}: the log's schema of {name} is damaged; the "
                    "output carries the project's definition instead"
                )
        fallback = None
        if not ch.schema_text and decoder.knows(ch):
            store = decoder.store(ch.ros_version)
            try:
                text, _ = store.generate_msgdef(ch.msgtype, ros_version=ch.ros_version)
                enc = "ros1msg" if ch.ros_version == 1 else "ros2msg"
                fallback = (ch.schema_name or ch.msgtype, enc, text.encode())
            except Exception:  # rosbags cannot render this type; copy without schema
                fallback = None
        writer.copy_channel(ch, fallback)
    schemas = silm_schemas(channels, decoder, encoder, warnings)
    return {
        topic: writer.new_channel(topic, encoder.message_encoding, schemas[topic])
        for topic in SILM_TOPICS
    }


def silm_schemas(
    channels: Iterable[ChannelInfo],
    decoder: MessageDecoder,
    encoder: Encoder,
    warnings: list[str] | None = None,
) -> dict[str, tuple[str, str, bytes]]:
    """The schema (name, encoding, text) of each ``/silm/`` topic.

    The project's, unless an input channel carries a schema of the same name and
    encoding whose types have the project's fields (its text may differ, e.g. in
    comments): then the input's, so that one name has one schema in the output.
    An input definition with other fields is reported in ``warnings`` (the output
    then holds two schemas of that name: the project's bytes follow its own).
    """
    out = {topic: encoder.schema(typename) for topic, typename in SILM_TOPICS.items()}
    if warnings is not None:
        warnings.extend(w for w in decoder.warnings if w not in warnings)
    ros_version = encoder.ros_version
    for topic, typename in SILM_TOPICS.items():
        name, encoding, _ = out[topic]
        ch = next(
            (
                c
                for c in channels
                if c.schema_name == name
                and c.schema_text
                and c.schema_encoding == encoding
                and c.ros_version == ros_version
            ),
            None,
        )
        if ch is None or any(w.startswith(f"{ch.topic}: ") for w in decoder.warnings):
            continue  # (a definition the decoder could not use is not reused)
        if same_layout(decoder.store(ros_version), encoder.store, typename):
            out[topic] = (name, encoding, ch.schema_text.encode())
        elif warnings is not None:
            warnings.append(
                f"{ch.topic}: the log's definition of {name} has other fields than "
                f"the project's; {topic} is written with the project's"
            )
    return out


def file_sha256(paths: Iterable[Path], stop: threading.Event | None = None) -> str:
    """SHA-256 over the bytes of the input files (a directory: its files in name order).

    Args:
        paths: the input files or directories.
        stop: when set (from another thread), give up early and return "".
    """
    h = hashlib.sha256()
    for p in paths:
        files = sorted(q for q in p.rglob("*") if q.is_file()) if p.is_dir() else [p]
        for f in files:
            with f.open("rb") as fh:
                while chunk := fh.read(1 << 22):
                    if stop is not None and stop.is_set():
                        return ""
                    h.update(chunk)
    return h.hexdigest()


class BackgroundHash:
    """:func:`file_sha256` in a worker thread, started now and read at the end of a run.

    hashlib and file reads release the GIL, so on a log with a big sensor channel the
    hash overlaps the (Python-bound) replay instead of adding to it.
    """

    def __init__(self, paths: Iterable[Path]) -> None:
        self._paths = list(paths)
        self._stop = threading.Event()
        self._result: str | BaseException = ""
        self._thread = threading.Thread(target=self._work, name="input-sha256", daemon=True)
        self._thread.start()

    def _work(self) -> None:
        try:
            self._result = file_sha256(self._paths, self._stop)
        except BaseException as err:  # handed to the caller of result()
            self._result = err

    def result(self) -> str:
        """The hex digest (waits for the worker); re-raises its error, if any."""
        self._thread.join()
        if isinstance(self._result, BaseException):
            raise self._result
        return self._result

    def cancel(self) -> None:
        """Stop the worker (the run failed)."""
        self._stop.set()
        self._thread.join()


@functools.cache
def _versions() -> tuple[tuple[str, str], ...]:
    """(package, version) of the packages a run depends on (and Python's): read once a
    process (importlib.metadata scans the installed distributions: 40 ms a run)."""
    out = {"python": platform.python_version()}
    for name in _PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "not installed"
    return tuple(out.items())


def package_versions() -> dict[str, str]:
    """Versions of the packages a run depends on (and Python's)."""
    return dict(_versions())


def run_record(
    config: dict[str, Any],
    model: dict[str, Any],
    input_sha256: str,
    metrics: dict[str, Any],
    counts: dict[str, Any],
) -> dict[str, str]:
    """The string map of the run metadata record (JSON values)."""
    return {
        "config": json.dumps(config, sort_keys=True, default=str),
        "model": json.dumps(model, sort_keys=True, default=str),
        "checkpoint_sha256": str(model.get("checkpoint_sha256", "")),
        "versions": json.dumps(package_versions(), sort_keys=True),
        "input_sha256": input_sha256,
        "metrics": json.dumps(metrics, sort_keys=True, default=str),
        "counts": json.dumps(counts, sort_keys=True, default=str),
    }
