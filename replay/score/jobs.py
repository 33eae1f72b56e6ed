"""One log = one job: the values that travel to a worker and back, and the jobs' temp dirs.

The job function that turns a :class:`LogJob` into a :class:`LogResult` is
:func:`replay.score.adapter.score_log`.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

from replay.json_safe import json_ready
from replay.pipeline.config import DEFAULT_MIN_SCORE
from replay.score.discovery import LogRef
from replay.sinks.outfile import pid_alive

STATUS_OK = "ok"
STATUS_FAILED = "failed"


@dataclass(frozen=True, slots=True)
class ScoreConfig:
    """What every job of a batch shares.

    Attributes:
        model: Predictor name (``silm``, ``cv`` …, as ``replay run --model``).
        checkpoint: SILM checkpoint; None for the bundled one.
        write_logs_dir: Where to keep each augmented log (None: a temporary file).
        run_options: Further ``RunConfig`` fields as (name, value) pairs.
    """

    model: str = "silm"
    checkpoint: Path | None = None
    write_logs_dir: Path | None = None
    run_options: tuple[tuple[str, object], ...] = ()

    def config_hash(self) -> str:
        """Hash of everything that changes the scores (not where logs are written).

        Run options at their defaults hash as if given (so a default that changes
        between versions is a new key, and an option given at its default is not); the
        package's version and the checkpoint's hash are in it too (a new release or
        model scores anew).
        """
        given = {"min_score": DEFAULT_MIN_SCORE, **dict(self.run_options)}
        options = sorted((k, json.dumps(v, sort_keys=True, default=str)) for k, v in given.items())
        payload: dict[str, object] = {
            "model": self.model,
            "run_options": options,
            "version": _package_version(),
        }
        if self.model != "cv":
            payload["checkpoint_sha"] = _file_digest(self.checkpoint_path())
        raw = json.dumps(payload, sort_keys=True, default=str).encode()
        return hashlib.blake2b(raw, digest_size=8).hexdigest()

    def checkpoint_path(self) -> Path:
        """The checkpoint the model loads (the bundled one when none is given)."""
        if self.checkpoint is not None:
            return self.checkpoint
        from silm.checkpoint import default_checkpoint_path  # deferred: it imports torch

        return Path(default_checkpoint_path())


def _package_version() -> str:
    try:
        return importlib.metadata.version("silm-replay")
    except importlib.metadata.PackageNotFoundError:  # run from a source tree
        return "source"


def _file_digest(path: Path) -> str:
    try:
        return hashlib.blake2b(path.read_bytes(), digest_size=16).hexdigest()
    except OSError:
        return f"missing:{path}"


@dataclass(frozen=True, slots=True)
class LogJob:
    """One log to score."""

    ref: LogRef
    input_hash: str
    config: ScoreConfig
    config_hash: str


@dataclass(frozen=True, slots=True)
class ClassStat:
    """Scores of one class in one log (``agent_class`` ``all`` for every class)."""

    agent_class: str
    scored: int
    min_ade_m: float
    min_fde_m: float
    miss_rate: float


@dataclass(frozen=True, slots=True)
class HorizonStat:
    """Mean displacement of the best mode ``horizon_s`` after the prediction time."""

    horizon_s: float
    scored: int
    mean_de_m: float


@dataclass(frozen=True, slots=True)
class LogResult:
    """What a job reports back (one row per log, one per class, one per horizon step)."""

    name: str
    paths: tuple[str, ...]
    input_hash: str
    model: str
    config_hash: str
    status: str
    error: str = ""
    duration_s: float = 0.0
    log_duration_s: float = 0.0
    predicted: int = 0
    augmented_path: str = ""
    overall: ClassStat | None = None
    per_class: tuple[ClassStat, ...] = ()
    horizons: tuple[HorizonStat, ...] = ()
    extra: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> dict[str, object]:
        """JSON-ready dict (NaN kept as None)."""
        out = json_ready(asdict(self))
        assert isinstance(out, dict)
        return out


TEMP_PREFIX = "replay-score-"
"""A job's temporary directory: ``replay-score-<pid>-<random>`` in the system's temp dir."""


def remove_stale_temp_dirs() -> list[Path]:
    """Remove the temporary directories of jobs whose process is gone (killed outright).

    Returns:
        The directories removed.
    """
    removed = []
    for pid, d in _temp_dirs():
        if pid != os.getpid() and not pid_alive(pid):
            shutil.rmtree(d, ignore_errors=True)
            removed.append(d)
    return removed


def remove_own_temp_dirs() -> None:
    """Remove this process's job directories (a worker told to stop, in its last moment)."""
    for pid, d in _temp_dirs():
        if pid == os.getpid():
            shutil.rmtree(d, ignore_errors=True)


def _temp_dirs() -> Iterator[tuple[int, Path]]:
    for d in Path(tempfile.gettempdir()).glob(f"{TEMP_PREFIX}*-*"):
        pid = d.name[len(TEMP_PREFIX) :].split("-", 1)[0]
        if pid.isdigit():
            yield int(pid), d
