"""Log sources: one small interface (:class:`LogSource`) over MCAP, rosbag2 and ROS 1 bags.

``open_log(path)`` picks the backend from a typed map keyed by the detected
format; the pipeline only ever sees a :class:`LogSource`.
"""

from __future__ import annotations

import heapq
import stat
from collections.abc import Callable, Collection, Iterator, Sequence
from pathlib import Path

from replay.sources.base import (
    AttachmentRecord,
    ChannelInfo,
    ClosingSource,
    CorruptLogError,
    LogOpenError,
    LogSource,
    MetadataRecord,
    RawMessage,
    UnknownFormatError,
    normalise_msgtype,
)
from replay.sources.mcap_source import McapSource, is_mcap
from replay.sources.rosbag_source import RosbagSource

__all__ = [
    "BACKENDS",
    "AttachmentRecord",
    "ChannelInfo",
    "CorruptLogError",
    "LogOpenError",
    "LogSource",
    "MergedMcapSource",
    "MetadataRecord",
    "RawMessage",
    "UnknownFormatError",
    "detect_format",
    "normalise_msgtype",
    "open_log",
]

_SQLITE_MAGIC = b"SQLite format 3\x00"


class MergedMcapSource(ClosingSource):
    """Several MCAP files (the split parts of one recording) read as one log.

    Channels of equal (topic, type, encoding) in different files share one id.
    """

    def __init__(self, parts: Sequence[McapSource]) -> None:
        self.parts = list(parts)
        self.paths = tuple(p.path for p in parts)
        self.warnings = [w for p in parts for w in p.warnings]
        self.profile = parts[0].profile
        self._map: dict[tuple[int, int], ChannelInfo] = {}
        self._channels: dict[tuple[str, str, str], ChannelInfo] = {}
        for i, part in enumerate(parts):
            for ch in part.channels():
                key = (ch.topic, ch.msgtype, ch.message_encoding)
                if key not in self._channels:
                    self._channels[key] = _with_id(ch, len(self._channels) + 1, 0)
                merged = self._channels[key]
                self._channels[key] = _with_id(merged, merged.id, ch.message_count, add=True)
                self._map[(i, ch.id)] = self._channels[key]

    def channels(self) -> list[ChannelInfo]:
        """All channels, in id order."""
        return sorted(self._channels.values(), key=lambda c: c.id)

    def time_range_ns(self) -> tuple[int, int]:
        """First and last message time over all parts (ns)."""
        ranges = [p.time_range_ns() for p in self.parts if p.time_range_ns() != (0, 0)]
        return (min(r[0] for r in ranges), max(r[1] for r in ranges)) if ranges else (0, 0)

    def message_counts(self) -> dict[int, int]:
        """Messages per merged channel id."""
        return {c.id: c.message_count for c in self._channels.values()}

    def definitions(self) -> dict[str, str]:
        """Definitions of every part (the first part's win)."""
        out: dict[str, str] = {}
        for p in reversed(self.parts):
            out.update(p.definitions())
        return out

    def metadata(self) -> list[MetadataRecord]:
        """Metadata records of every part."""
        return [m for p in self.parts for m in p.metadata()]

    def attachments(self) -> list[AttachmentRecord]:
        """Attachments of every part."""
        return [a for p in self.parts for a in p.attachments()]

    def raw_messages(
        self,
        start_ns: int | None = None,
        end_ns: int | None = None,
        topics: Collection[str] | None = None,
    ) -> Iterator[RawMessage]:
        """Messages of every part merged in log-time order."""

        def part_iter(i: int, part: McapSource) -> Iterator[RawMessage]:
            for m in part.raw_messages(start_ns, end_ns, topics):
                yield m._replace(channel=self._map[(i, m.channel.id)])

        its = [part_iter(i, p) for i, p in enumerate(self.parts)]
        yield from heapq.merge(*its, key=lambda m: m.log_time_ns)

    def close(self) -> None:
        """Close every part."""
        for p in self.parts:
            p.close()


def _with_id(ch: ChannelInfo, cid: int, count: int, add: bool = False) -> ChannelInfo:
    n = (ch.message_count if add else 0) + count
    return ChannelInfo(
        cid,
        ch.topic,
        ch.msgtype,
        ch.message_encoding,
        ch.schema_name,
        ch.schema_encoding,
        ch.schema_text,
        dict(ch.metadata),
        n,
    )


def detect_format(path: Path) -> str:
    """The format of one path: ``mcap``, ``rosbag2``, ``ros1``, ``mcap-dir``.

    Raises:
        LogOpenError: the path does not exist.
        UnknownFormatError: the path is no log the project reads.
    """
    if not path.exists():
        raise LogOpenError(f"{path}: no such file or directory")
    try:
        return _detect(path)
    except OSError as err:  # unreadable (EACCES), vanished, an I/O error
        raise LogOpenError(f"{path}: cannot read the log: {err.strerror or err}") from None


def _detect(path: Path) -> str:
    if not path.is_dir() and not stat.S_ISREG(path.stat().st_mode):
        raise UnknownFormatError(
            f"{path}: not a regular file (a FIFO, socket or device); give a log file or directory"
        )
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return "rosbag2"
        if any(is_mcap(p) for p in sorted(path.glob("*.mcap"))):
            return "mcap-dir"
        raise UnknownFormatError(f"{path}: directory holds no metadata.yaml and no .mcap files")
    if is_mcap(path):
        return "mcap"
    with path.open("rb") as f:
        head = f.read(16)
    if head == _SQLITE_MAGIC:
        return "rosbag2"
    if path.suffix == ".bag" or head.startswith(b"#ROSBAG V2.0"):
        if not head.startswith(b"#ROSBAG V2.0"):
            raise CorruptLogError(f"{path}: .bag file without the ROS 1 bag header")
        return "ros1"
    raise UnknownFormatError(
        f"{path}: unknown log format (not MCAP, rosbag2 or ROS 1 bag; first bytes {head[:8]!r})"
    )


def _open_mcap_dir(paths: Sequence[Path]) -> LogSource:
    files = [p for d in paths for p in sorted(d.glob("*.mcap"))]
    return _open_mcaps(files)


def _open_mcaps(files: Sequence[Path]) -> LogSource:
    parts = [McapSource(p) for p in files]
    if len(parts) == 1:
        return parts[0]
    return MergedMcapSource(parts)


BACKENDS: dict[str, Callable[[Sequence[Path]], LogSource]] = {
    "mcap": _open_mcaps,
    "mcap-dir": _open_mcap_dir,
    "rosbag2": lambda paths: RosbagSource(paths),
    "ros1": lambda paths: RosbagSource(paths),
}
"""Format name → opener of one log from its paths (the typed backend map)."""


def open_log(path: Path | str | Sequence[Path | str]) -> LogSource:
    """Open a log from one path, or from the split files of one recording.

    Args:
        path: An ``.mcap`` file, a rosbag2 directory or ``.db3`` file, a ROS 1
            ``.bag``, or a sequence of ``.bag`` / ``.mcap`` parts of one log.

    Raises:
        LogOpenError: missing path, unknown format, corrupt file, mixed formats.
    """
    raw = [path] if isinstance(path, str | Path) else list(path)
    paths = [Path(p) for p in raw]
    if not paths:
        raise LogOpenError("no log path given")
    seen: dict[Path, Path] = {}
    for p in paths:
        key = p.resolve() if p.exists() else p
        if key in seen:
            raise LogOpenError(
                f"{p}: given twice (as {seen[key]} and {p}); every message would be read twice"
            )
        seen[key] = p
    formats = {detect_format(p) for p in paths}
    if len(formats) > 1:
        raise LogOpenError(
            f"{paths[0]}: parts of one log must share a format, got {sorted(formats)}"
        )
    fmt = formats.pop()
    if fmt == "rosbag2" and len(paths) > 1:
        raise LogOpenError(
            f"{paths[0]}: open one rosbag2 directory at a time (it holds its splits)"
        )
    return BACKENDS[fmt](paths)
