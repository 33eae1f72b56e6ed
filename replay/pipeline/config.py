"""The one configuration of a replay run, and its summary."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from replay import ReplayError
from replay.decode.roles import RoleOverrides
from tracking.types import AgentClass

ABSOLUTE_TIME_S = 1.0e8
"""``--start``/``--end`` at or above this many seconds are absolute (epoch) times."""
PREDICT_WORKERS = ("auto", "process", "thread", "none")
"""``RunConfig.predict_worker`` values."""


class TimeWindowError(ReplayError):
    """``--start``/``--end`` select no part of the log."""


DEFAULT_MIN_SCORE = 0.5
"""Default detection score threshold (chosen on the train drives of ``kitti_logs``, see
``bench/RESULTS.md``): PointRCNN's false positives mostly score below it; labelled boxes,
tracked objects and the generator's true detections score above it."""


@dataclass(frozen=True)
class RunConfig:
    """What ``replay run`` does.

    Attributes:
        inputs: the log (one path, or the split files of one recording).
        output: output MCAP; ``None`` = ``<log>.silm.mcap`` beside the input.
        force: overwrite an existing output.
        start_s: start, seconds from the log start (or absolute when >= 1e8).
        end_s: end, likewise.
        roles: topics forced by the user.
        class_map: integer class id → class (ROS 1 vision_msgs).
        rate_hz: prediction rate; ``None`` = the model's own rate (1 / dt).
        model: ``silm`` (a checkpoint) or ``cv`` (constant-velocity baseline).
        checkpoint: checkpoint path; ``None`` = the bundled one.
        batch_size: scenes per forward pass.
        max_wait_s: longest a scene waits for its batch (log time).
        miss_threshold_m: miss when minFDE exceeds this (Protocol A: 2 m).
        gt_match_m: track-to-ground-truth gate at the prediction time (m).
        margin_s: a scene is scored this long after its horizon (data settles).
        compression: output chunk compression (``zstd``, ``lz4``, ``none``).
        hash_input: record the input's SHA-256 in the run metadata.
        follow_ids: let the tracker follow source track ids (TrackedObjects input).
        min_score: detections (and tracked objects) whose score — the detector's
            confidence, existence probability where set — is below this are left out
            before tracking (counted as ``below_score_detections``);
            :data:`DEFAULT_MIN_SCORE` by default.
        predict_worker: where the model's forward passes run while the log is decoded
            and tracked (one torch thread): ``process`` (a forked child process, with its
            own GIL), ``thread`` (a thread of this process), ``none`` (inline), or
            ``auto`` (``process`` where the platform forks, else ``thread``). The output
            is the same with each. The CV baseline always runs inline (its numpy "forward"
            is cheaper than any hand-off).
        tune_process: tune the whole process for the run, restored after it where it can
            be: the garbage collector's generations frozen, glibc's malloc thresholds
            raised (:mod:`replay.pipeline.alloc`; kept), and with the forward passes in a
            thread one torch thread and a short GIL switch interval. For a caller that owns
            the process (the ``replay`` CLI, ``replay score``'s pool workers); off by
            default, so that ``run()`` as a library call changes nothing process-wide.
        chunk_copy: copy an indexed MCAP input's chunks into the output byte for byte
            (when its layout allows, see ``replay.pipeline.run``) instead of every message
            record by record; the messages are the same either way.
    """

    inputs: tuple[Path, ...]
    output: Path | None = None
    force: bool = False
    start_s: float | None = None
    end_s: float | None = None
    roles: RoleOverrides = field(default_factory=RoleOverrides)
    class_map: dict[int, AgentClass] = field(default_factory=dict)
    rate_hz: float | None = None
    model: str = "silm"
    checkpoint: Path | None = None
    batch_size: int = 32
    max_wait_s: float = 10.0
    miss_threshold_m: float = 2.0
    gt_match_m: float = 2.0
    margin_s: float = 0.5
    compression: str = "zstd"
    hash_input: bool = True
    follow_ids: bool = False
    min_score: float = DEFAULT_MIN_SCORE
    predict_worker: str = "auto"
    chunk_copy: bool = True
    tune_process: bool = False

    def __post_init__(self) -> None:
        if not self.inputs:
            raise ValueError("RunConfig needs at least one input path")
        if self.rate_hz is not None and not (self.rate_hz > 0 and math.isfinite(self.rate_hz)):
            raise ValueError(f"rate_hz must be > 0, got {self.rate_hz}")
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size}")
        if self.model not in ("silm", "cv"):
            raise ValueError(f"model must be 'silm' or 'cv', got {self.model!r}")
        if self.predict_worker not in PREDICT_WORKERS:
            raise ValueError(
                f"predict_worker must be one of {', '.join(PREDICT_WORKERS)}, "
                f"got {self.predict_worker!r}"
            )
        if not (0.0 <= self.min_score <= 1.0):
            raise ValueError(f"--min-score must be in [0, 1], got {self.min_score}")
        self._check_times()

    def _check_times(self) -> None:
        """``--start``/``--end`` finite, not negative, and the end after the start."""
        for name, v in (("start", self.start_s), ("end", self.end_s)):
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise ValueError(f"--{name} must be seconds >= 0, got {v}")
        s, e = self.start_s, self.end_s
        if (
            s is not None
            and e is not None
            and (s >= ABSOLUTE_TIME_S) == (e >= ABSOLUTE_TIME_S)
            and e <= s
        ):
            raise ValueError(f"--end ({e:g} s) must be after --start ({s:g} s)")

    def output_path(self) -> Path:
        """The output path (default ``<log>.silm.mcap`` beside the first input)."""
        if self.output is not None:
            return self.output
        first = self.inputs[0]
        stem = first.name[: -len(first.suffix)] if first.suffix and first.is_file() else first.name
        return first.with_name(f"{stem}.silm.mcap")

    def time_window_ns(self, log_start_ns: int) -> tuple[int | None, int | None]:
        """``[start, end)`` in log-time ns from the relative/absolute seconds."""

        def conv(v: float | None) -> int | None:
            if v is None:
                return None
            return round(v * 1e9) if v >= ABSOLUTE_TIME_S else log_start_ns + round(v * 1e9)

        return conv(self.start_s), conv(self.end_s)

    def check_window(self, log_range_ns: tuple[int, int], where: str) -> None:
        """Raise unless ``--start``/``--end`` select some of the log (before anything is written).

        Args:
            log_range_ns: the log's first and last message time (``(0, 0)``: empty, not checked).
            where: the log, for the message.

        Raises:
            TimeWindowError: the window ends before it starts, or lies outside the log.
        """
        log_start, log_end = log_range_ns
        if (self.start_s is None and self.end_s is None) or log_range_ns == (0, 0):
            return
        start, end = self.time_window_ns(log_start)

        def rel(t_ns: int) -> str:  # seconds from the log start
            return f"{(t_ns - log_start) / 1e9:.3f} s"

        span = f"the log spans 0 to {rel(log_end)} from its start"
        if start is not None and end is not None and end <= start:
            raise TimeWindowError(
                f"{where}: the window ends ({rel(end)}) before it starts ({rel(start)}); {span}"
            )
        if start is not None and start > log_end:
            raise TimeWindowError(
                f"{where}: --start is {rel(start)} from the log start, after its end; {span}"
            )
        if end is not None and end <= log_start:
            raise TimeWindowError(
                f"{where}: --end is {rel(end)} from the log start, before its first message; {span}"
            )

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready view (for the run metadata record)."""
        d = dataclasses.asdict(self)
        d["inputs"] = [str(p) for p in self.inputs]
        d["output"] = str(self.output_path())
        d["checkpoint"] = str(self.checkpoint) if self.checkpoint else None
        d["class_map"] = {str(k): v.name.lower() for k, v in self.class_map.items()}
        del d["tune_process"]  # how the process ran, not what was computed
        return d
