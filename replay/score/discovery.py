"""Find the logs of an archive: MCAP files, rosbag2 directories, ROS 1 bags (splits once).

Rules, applied while walking each given path (sorted, so the order is stable):

* a directory with ``metadata.yaml`` is one rosbag2 log (its split files
  inside count once) and is not walked further;
* ``*.mcap`` is one log, except augmented outputs (``*.silm.mcap``), which
  ``replay run`` writes and scoring must not count again;
* ``*.bag`` is a ROS 1 log; ``NAME_0.bag, NAME_1.bag, …`` in one directory
  are one log with several parts only when they are the split parts of one
  recording (:func:`split_runs`): the names ``rosbag record --split`` gives
  (``_`` then an index without leading zeros, indices consecutive), the same
  channels, and each part starting where the previous one ended (at most
  :data:`SPLIT_OVERLAP_NS` before its last message, at most
  :data:`SPLIT_MAX_GAP_NS` after it). Their headers (the bag index) are read
  for this, not their messages. Anything else (``drive_0000.bag …``, parts
  that overlap in time or carry other topics, a part that cannot be read)
  is a log of its own;
* hidden entries (``.name``) and other files are ignored.

A log's ``input_hash`` identifies its contents for resuming: BLAKE2b over the
relative name, size, modification time (ns) and the first and last 1 MiB of
every part (not the whole file, so re-checking a large archive stays cheap; a
change in the middle changes the modification time).
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from replay import ReplayError
from replay.sources import open_log

_SPLIT_BAG = re.compile(r"^(?P<stem>.+)_(?P<index>0|[1-9]\d*)\.bag$")
SPLIT_MAX_GAP_NS = 5_000_000_000
"""Longest pause (ns) between the last message of a split part and the first of the next."""
SPLIT_OVERLAP_NS = 10_000_000
"""How far (ns) a split part may start before the previous one's last message (the
recorder stamps messages in its subscriber threads, so neighbours can swap by a little)."""
_SAMPLE = 1 << 20
AUGMENTED_SUFFIX = ".silm.mcap"


class DiscoveryError(ReplayError):
    """A path given to ``score`` does not exist or holds no log."""


@dataclass(frozen=True, slots=True)
class LogRef:
    """One log of the archive.

    Attributes:
        name: Stable name, unique in the batch (path relative to the archive root).
        paths: The file(s) or directory to open (several for a split ROS 1 bag).
        fmt: ``mcap``, ``rosbag2`` or ``ros1``.
        size_bytes: Total size of the parts.
    """

    name: str
    paths: tuple[Path, ...]
    fmt: str
    size_bytes: int

    def input_hash(self) -> str:
        """Content fingerprint (see the module docstring)."""
        h = hashlib.blake2b(digest_size=16)
        h.update(self.name.encode())
        for part in _files_of(self.paths):
            st = part.stat()
            size = st.st_size
            h.update(f"{part.name}:{size}:{st.st_mtime_ns}".encode())
            with part.open("rb") as f:
                h.update(f.read(_SAMPLE))
                if size > 2 * _SAMPLE:
                    f.seek(size - _SAMPLE)
                    h.update(f.read(_SAMPLE))
                elif size > _SAMPLE:
                    h.update(f.read())
        return h.hexdigest()


def _files_of(paths: Sequence[Path]) -> list[Path]:
    out: list[Path] = []
    for p in paths:
        out.extend(sorted(q for q in p.iterdir() if q.is_file()) if p.is_dir() else [p])
    return out


def _size(paths: Sequence[Path]) -> int:
    return sum(f.stat().st_size for f in _files_of(paths))


def _ref(root: Path, paths: list[Path], fmt: str, name: str | None = None) -> LogRef:
    first = paths[0]
    try:
        rel = first.relative_to(root) if root.is_dir() else Path(first.name)
    except ValueError:
        rel = Path(first.name)
    if name is not None:  # split parts: named after their stem, in the first part's folder
        rel = rel.parent / name
    return LogRef(name=rel.as_posix(), paths=tuple(paths), fmt=fmt, size_bytes=_size(paths))


@dataclass(frozen=True, slots=True)
class _PartHeader:
    """What a bag's index tells without reading its messages."""

    start_ns: int
    end_ns: int
    channels: frozenset[tuple[str, str]]  # (topic, type) of channels with more than one message


def _part_header(path: Path) -> _PartHeader | None:
    """Time range and channels of one bag; None when it cannot be read or is empty."""
    try:
        source = open_log(path)
    except ReplayError:
        return None
    try:
        start_ns, end_ns = source.time_range_ns()
        # a latched topic (/tf_static) is recorded once, into the first part only
        channels = frozenset(
            (c.topic, c.msgtype)
            for c in source.channels()
            if c.message_count < 0 or c.message_count > 1
        )
    finally:
        source.close()
    if (start_ns, end_ns) == (0, 0):
        return None
    return _PartHeader(start_ns, end_ns, channels)


def _continues(prev: _PartHeader, part: _PartHeader) -> bool:
    """Whether ``part`` is the next split part of the recording ``prev`` is a part of."""
    return (
        part.channels == prev.channels
        and prev.end_ns - SPLIT_OVERLAP_NS <= part.start_ns <= prev.end_ns + SPLIT_MAX_GAP_NS
    )


def split_runs(parts: Sequence[tuple[int, Path]]) -> list[list[Path]]:
    """Group the ``NAME_<index>.bag`` files of one stem into recordings.

    Args:
        parts: (index, path) of each file with the stem, in any order.

    Returns:
        The recordings in index order: each a list of parts (one for a log of its own),
        consecutive by index, channels and time (see the module docstring).
    """
    ordered = sorted(parts)
    if len(ordered) < 2:
        return [[p for _, p in ordered]]
    runs: list[list[Path]] = []
    prev: tuple[int, _PartHeader | None] | None = None
    for index, path in ordered:
        head = _part_header(path)
        joins = (
            prev is not None
            and index == prev[0] + 1
            and head is not None
            and prev[1] is not None
            and _continues(prev[1], head)
        )
        if joins:
            runs[-1].append(path)
        else:
            runs.append([path])
        prev = (index, head)
    return runs


def _split_refs(
    root: Path, stem: str, parts: list[tuple[int, Path]], taken: set[str]
) -> Iterable[LogRef]:
    """The logs of one stem's ``NAME_<index>.bag`` files (``taken``: names of other files)."""
    runs = split_runs(parts)
    merged = [run for run in runs if len(run) > 1]
    for run in runs:
        if len(run) == 1:
            yield _ref(root, run, "ros1")
            continue
        name = f"{stem}.bag"
        if len(merged) > 1 or name in taken:  # say which parts, so the names stay unique
            first, last = (_SPLIT_BAG.match(p.name) for p in (run[0], run[-1]))
            assert first is not None and last is not None
            name = f"{stem}_{first.group('index')}-{last.group('index')}.bag"
        yield _ref(root, run, "ros1", name)


def _walk_dir(root: Path, directory: Path) -> Iterable[LogRef]:
    entries = sorted(p for p in directory.iterdir() if not p.name.startswith("."))
    bags: dict[str, list[tuple[int, Path]]] = {}
    for p in entries:
        if p.is_dir():
            if (p / "metadata.yaml").is_file():
                yield _ref(root, [p], "rosbag2")
            else:
                yield from _walk_dir(root, p)
        elif p.suffix == ".mcap" and not p.name.endswith(AUGMENTED_SUFFIX):
            yield _ref(root, [p], "mcap")
        elif p.suffix == ".bag":
            match = _SPLIT_BAG.match(p.name)
            if match:
                bags.setdefault(match.group("stem"), []).append((int(match.group("index")), p))
            else:
                yield _ref(root, [p], "ros1")
    taken = {p.name for p in entries}
    for stem, parts in bags.items():
        yield from _split_refs(root, stem, parts, taken)


def merged_logs(refs: Sequence[LogRef]) -> list[dict[str, object]]:
    """The logs read from several files, for the report: ``{"log": name, "parts": [paths]}``."""
    return [{"log": r.name, "parts": [str(p) for p in r.paths]} for r in refs if len(r.paths) > 1]


def discover_logs(paths: Sequence[Path]) -> list[LogRef]:
    """Every log under ``paths`` (files or directories), each once, sorted by name.

    Raises:
        DiscoveryError: a path does not exist, or nothing under the paths is a log.
    """
    found: dict[tuple[Path, ...], LogRef] = {}
    for path in paths:
        if not path.exists():
            raise DiscoveryError(f"{path}: no such file or directory")
        if path.is_dir() and (path / "metadata.yaml").is_file():
            refs: Iterable[LogRef] = [_ref(path.parent, [path], "rosbag2")]
        elif path.is_dir():
            refs = _walk_dir(path, path)
        elif path.suffix in (".mcap", ".bag"):
            refs = [_ref(path.parent, [path], "mcap" if path.suffix == ".mcap" else "ros1")]
        else:
            raise DiscoveryError(f"{path}: not an .mcap, .bag or rosbag2 directory")
        for ref in refs:
            found.setdefault(tuple(p.resolve() for p in ref.paths), ref)
    if not found:
        raise DiscoveryError(f"no logs found under {', '.join(map(str, paths))}")
    refs_sorted = sorted(found.values(), key=lambda r: r.name)
    names = [r.name for r in refs_sorted]
    if len(set(names)) != len(names):  # same relative name under two roots: qualify them
        refs_sorted = [LogRef(str(r.paths[0]), r.paths, r.fmt, r.size_bytes) for r in refs_sorted]
    return refs_sorted
