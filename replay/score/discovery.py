"""Find the logs of an archive: MCAP files, rosbag2 directories, ROS 1 bags (splits once).

Rules, applied while walking each given path (sorted, so the order is stable):

* a directory with ``metadata.yaml`` is one rosbag2 log (its split files
  inside count once) and is not walked further;
* ``*.mcap`` is one log, except augmented outputs (``*.silm.mcap``), which
  ``replay run`` writes and scoring must not count again;
* ``*.bag`` is a ROS 1 log; ``NAME_0.bag, NAME_1.bag, …`` (``rosbag record
  --split``) in one directory are one log with several parts;
* hidden entries (``.name``) and other files are ignored.

A log's ``input_hash`` identifies its contents for resuming: BLAKE2b over the
relative name, size and the first and last 1 MiB of every part (not the whole
file, so re-checking a large archive stays cheap).
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from replay import ReplayError

_SPLIT_BAG = re.compile(r"^(?P<stem>.+)_(?P<index>\d+)\.bag$")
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
            size = part.stat().st_size
            h.update(f"{part.name}:{size}".encode())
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


def _ref(root: Path, paths: list[Path], fmt: str) -> LogRef:
    first = paths[0]
    try:
        rel = first.relative_to(root) if root.is_dir() else Path(first.name)
    except ValueError:
        rel = Path(first.name)
    name = rel.as_posix()
    if len(paths) > 1:  # split bag: name it after the stem
        match = _SPLIT_BAG.match(first.name)
        stem = match.group("stem") if match else first.stem
        name = (rel.parent / f"{stem}.bag").as_posix()
    return LogRef(name=name, paths=tuple(paths), fmt=fmt, size_bytes=_size(paths))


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
            key, index = (match.group("stem"), int(match.group("index"))) if match else (p.name, -1)
            bags.setdefault(key, []).append((index, p))
    for parts in bags.values():
        yield _ref(root, [p for _, p in sorted(parts)], "ros1")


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
