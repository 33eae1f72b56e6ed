"""The job function, and the one bridge from a scoring job to ``replay run``'s library function.

:func:`run_pipeline` calls :func:`replay.pipeline.run` — exactly what
``replay run`` calls — and turns its :class:`~replay.pipeline.summary.RunSummary`
into the fields of a :class:`~replay.score.jobs.LogResult`. Per-horizon
errors are not in the run summary; they are measured on the augmented log
just written (:mod:`replay.score.horizon`).

:func:`score_log`, the job function, runs it on one log and turns its outcome
into a :class:`~replay.score.jobs.LogResult`. It never raises for a bad log (the
error is recorded and the batch goes on); only ``KeyboardInterrupt`` passes
through. It is a plain module-level function of picklable values, so the process
pool and Ray run exactly the same code.

A log counts as failed (the run raises, or this module raises
:class:`ScoreJobError`) when it cannot be read, when no agent was predicted
(no detections), or when messages of the role channels failed to decode (in the
input, or the ``/silm/`` and reference channels of the augmented log the horizons
are measured on).
"""

from __future__ import annotations

import math
import os
import tempfile
import time
import traceback
from pathlib import Path
from typing import TYPE_CHECKING, Any

from replay import ReplayError
from replay.score.horizon import SCORING_ROLES, horizon_errors
from replay.score.jobs import (
    STATUS_FAILED,
    STATUS_OK,
    TEMP_PREFIX,
    ClassStat,
    LogJob,
    LogResult,
    remove_stale_temp_dirs,
)
from replay.view.reader import read_view_data

if TYPE_CHECKING:
    from replay.pipeline.summary import RunSummary

_DROPPED = (  # tracker stats key -> what happened to the detections it counts
    ("unknown_frame_detections", "in a frame neither map nor the ego's body frame (not placed)"),
    ("no_pose_detections", "without an ego pose near their stamp"),
    ("unknown_class_detections", "of a class the tracker does not track (see --class-map)"),
    ("nonfinite_detections", "with NaN or infinite values"),
    ("bad_size_detections", "with a zero, negative or absurd box size"),
    ("out_of_bounds_detections", "absurdly far away"),
)


class ScoreJobError(ReplayError):
    """A log ran but cannot be scored (no predictions, decode errors)."""


def _stat(name: str, d: dict[str, Any]) -> ClassStat:
    def f(key: str) -> float:
        v = d.get(key)
        return float(v) if v is not None else math.nan

    return ClassStat(
        agent_class=name,
        scored=int(d.get("scored", 0)),
        min_ade_m=f("min_ade_m"),
        min_fde_m=f("min_fde_m"),
        miss_rate=f("miss_rate"),
    )


def nothing_predicted_cause(summary: RunSummary) -> str:
    """Why a run predicted no agent, in words, from its tracker counts, roles and warnings.

    (A run that predicts nothing now raises with its own reason, see
    :func:`replay.pipeline.run.run`; this covers a summary that reaches scoring anyway.)
    """
    t = summary.tracker
    frames, used = int(t.get("frames", 0)), int(t.get("detections", 0))
    dropped = [(int(t.get(key, 0)), what) for key, what in _DROPPED if t.get(key, 0)]
    total = used + sum(n for n, _ in dropped)
    det = summary.roles.get("detections") or "no detections topic"
    if frames == 0:
        parts = [f"no detections message reached the tracker ({det})"]
    elif total == 0:
        parts = [f"the {frames} detections messages ({det}) hold no detection"]
    else:
        parts = [f"{n} of {total} detections {what}" for n, what in sorted(dropped, reverse=True)]
    if summary.roles.get("ego") is None:
        parts.append("the log has no ego pose (no odometry or /tf)")
    if t.get("wrong_frame_poses", 0):
        parts.append(
            f"{t['wrong_frame_poses']} ego poses in the wrong frame (not the body frame in map)"
        )
    if used:
        parts.append(
            f"{used} detections used, {t.get('tracks_confirmed', 0)} tracks "
            "confirmed, none tracked long enough for a prediction"
        )
    return "; ".join([*parts, *summary.warnings])


def run_pipeline(job: LogJob, output: Path) -> dict[str, Any]:
    """Run the pipeline on ``job``'s log into ``output``; the result fields it yields.

    Raises:
        ReplayError: the run failed, or :class:`ScoreJobError` (see the module docstring).
    """
    # deferred: the pipeline (decoders, sinks; about 0.8 s of imports) only where a job runs,
    # not in the batch's parent process, which hands the jobs out
    from replay.pipeline.config import RunConfig
    from replay.pipeline.run import run

    options = dict(job.config.run_options)
    # the pool already runs logs side by side (a forked worker per job measured 3-6 % slower
    # at 2 workers on 2 cores), and a Ray worker's own threads make forking it unwise
    options.setdefault("predict_worker", "thread")
    # a job runs in a pool or Ray worker process of the batch's own, never the caller's
    options.setdefault("tune_process", True)
    cfg = RunConfig(
        inputs=tuple(job.ref.paths),
        output=output,
        force=True,
        model=job.config.model,
        checkpoint=job.config.checkpoint,
        **options,  # type: ignore[arg-type]
    )
    summary = run(cfg)
    failures = {k: v for k, v in dict(summary.decode_failures).items() if v}
    if failures:
        first = next(iter(dict(summary.first_failure).values()), "")
        raise ScoreJobError(f"decode errors: {failures} (first: {first})")
    if summary.agents_predicted == 0:
        raise ScoreJobError(f"no agent was predicted: {nothing_predicted_cause(summary)}")
    written = read_view_data(output, roles=SCORING_ROLES)
    if written.decode_failures:  # horizon rows would be missing without a word
        raise ScoreJobError(f"the augmented log's messages do not decode: {written.warnings[0]}")
    metrics = summary.metrics
    per_class = tuple(_stat(name, d) for name, d in metrics.get("per_class", {}).items())
    # the moving agents (future travels >= 1 m over the horizon) as rows of their own
    moving = metrics.get("moving", {})
    per_class += (_stat("moving", moving.get("overall", {})),) if moving else ()
    per_class += tuple(
        _stat(f"moving {name}", d) for name, d in moving.get("per_class", {}).items()
    )
    model = dict(summary.model)
    return {
        "log_duration_s": float(summary.log_duration_s),
        "predicted": int(summary.agents_predicted),
        "overall": _stat("all", metrics.get("overall", {})),
        "per_class": per_class,
        "horizons": tuple(horizon_errors(written)),
        "extra": {
            "wall_run_s": float(summary.wall_s),
            "messages_in": float(summary.messages_in),
            "scenes": float(summary.scenes),
            "future_steps": float(model.get("future_steps", 0)),
            "dt_s": float(model.get("dt_s", 0.0)),
        },
    }


def _augmented_path(job: LogJob, tmp: Path) -> Path:
    out_dir = job.config.write_logs_dir
    safe = job.ref.name.replace("/", "__")
    if safe.endswith((".mcap", ".bag")):
        safe = safe.rsplit(".", 1)[0]
    return (out_dir if out_dir is not None else tmp) / f"{safe}.silm.mcap"


def score_log(job: LogJob) -> LogResult:
    """Score one log with the ``replay run`` pipeline; errors become a failed result.

    Args:
        job: The log and the batch settings.

    Returns:
        The result (``status`` ``ok`` or ``failed`` with ``error``).
    """
    t0 = time.perf_counter()
    base = {
        "name": job.ref.name,
        "paths": tuple(str(p) for p in job.ref.paths),
        "input_hash": job.input_hash,
        "model": job.config.model,
        "config_hash": job.config_hash,
    }
    remove_stale_temp_dirs()
    try:
        with tempfile.TemporaryDirectory(prefix=f"{TEMP_PREFIX}{os.getpid()}-") as tmp:
            out = _augmented_path(job, Path(tmp))
            out.parent.mkdir(parents=True, exist_ok=True)
            outcome = run_pipeline(job, out)
            kept = str(out) if job.config.write_logs_dir is not None else ""
    except KeyboardInterrupt:
        raise
    except Exception as err:  # a bad log must not stop the batch
        tb = traceback.extract_tb(err.__traceback__)
        where = f" ({tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno})" if tb else ""
        return LogResult(
            **base,  # type: ignore[arg-type]
            status=STATUS_FAILED,
            error=f"{type(err).__name__}: {err}{where}",
            duration_s=time.perf_counter() - t0,
        )
    return LogResult(
        **base,  # type: ignore[arg-type]
        status=STATUS_OK,
        duration_s=time.perf_counter() - t0,
        augmented_path=kept,
        **outcome,
    )
