"""Where an output file may go: never onto an input, written under a temporary name.

Every output (``replay run``'s MCAP, ``replay view --save``'s recording) is written
as ``.<name>.<pid>.tmp`` beside its target and renamed when complete. A process
killed outright (SIGKILL, power loss) cannot remove its temporary file; the next
output to the same target removes those of processes that are no longer alive
(:func:`remove_stale_temps`).
"""

from __future__ import annotations

import glob
import os
from collections.abc import Iterable
from pathlib import Path

from replay import ReplayError


class OutputExistsError(ReplayError):
    """The output file exists and ``--force`` was not given."""


class OutputIsInputError(ReplayError):
    """The output would replace an input file or land inside an input's directory."""


def temp_path(path: Path) -> Path:
    """The temporary name of ``path`` for this process (beside it)."""
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists (on this machine)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def remove_stale_temps(path: Path) -> list[Path]:
    """Remove the temporary files of ``path`` left by processes no longer alive.

    Returns:
        The files removed.
    """
    removed = []
    for q in path.parent.glob(f".{glob.escape(path.name)}.*.tmp"):
        pid = q.name[len(path.name) + 2 : -len(".tmp")]
        if not pid.isdigit() or int(pid) == os.getpid() or pid_alive(int(pid)):
            continue
        try:
            q.unlink()
        except OSError:
            continue
        removed.append(q)
    return removed


def _resolved(p: Path) -> Path:
    try:
        return p.resolve()
    except (OSError, RuntimeError):  # a symlink loop: compare as written
        return p.absolute()


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)  # hard links too
    except OSError:
        return False


def check_not_input(output: Path, inputs: Iterable[Path]) -> None:
    """Refuse an output that is an input file, or lies inside an input directory.

    An input file inside a rosbag2 directory (its ``.db3``) protects every file of
    that directory (``metadata.yaml``, the other splits). Paths are compared after
    resolving symlinks, ``.`` and ``..``, and as files (hard links).

    Raises:
        OutputIsInputError: the output would replace or land inside an input.
    """
    out = _resolved(output)
    for p in inputs:
        src = _resolved(p)
        if src.is_dir():
            if out == src or out.is_relative_to(src):
                raise OutputIsInputError(
                    f"{output}: the output would be written inside the input directory {p}; "
                    "choose another path with -o"
                )
            continue
        protected = [src]
        if (src.parent / "metadata.yaml").is_file():  # a rosbag2 directory's file
            protected += [q for q in src.parent.iterdir() if q.is_file()]
        for q in protected:
            if out == q or _same_file(output, q):
                what = (
                    f"the input {p}"
                    if q == src
                    else f"{q.name} of the input's rosbag2 directory {src.parent}"
                )
                raise OutputIsInputError(
                    f"{output}: the output is {what}; writing it would replace the recording "
                    "(refused, also with --force); choose another path with -o"
                )


def check_target(path: Path, force: bool) -> None:
    """Refuse an existing target without ``force``, or a target that is a directory.

    Raises:
        OutputExistsError: it exists and not ``force``, or it is a directory.
    """
    if path.is_dir():
        raise OutputExistsError(f"{path}: output is a directory")
    if (path.exists() or path.is_symlink()) and not force:
        raise OutputExistsError(f"{path}: output exists (use --force to overwrite)")
