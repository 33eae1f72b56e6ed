"""``replay score`` as a library call: discover → skip what is done → run → record → report."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

from replay.score.adapter import score_log
from replay.score.discovery import LogRef, discover_logs, merged_logs
from replay.score.executors import JobFn, make_executor
from replay.score.jobs import STATUS_OK, LogJob, LogResult, ScoreConfig
from replay.score.report import write_report
from replay.score.results import (
    Journal,
    ResultsError,
    result_key,
    summary,
    write_summary,
    write_table,
)


@dataclass(frozen=True, slots=True)
class BatchConfig:
    """One ``replay score`` invocation.

    Attributes:
        inputs: Archive directories and/or single logs.
        out_dir: Output directory (results, summary, report; reused to resume).
        score: Settings every job shares.
        executor: ``local`` (process pool) or ``ray``.
        workers: Pool processes, or CPUs of a local Ray cluster.
        ray_address: Address of a running Ray cluster (None: start a local one).
        compare: Another results directory to show deltas against in the report.
        report: Write ``report.html``.
        threads_per_worker: Math threads of each pool worker (None: 1).
    """

    inputs: tuple[Path, ...]
    out_dir: Path
    score: ScoreConfig = field(default_factory=ScoreConfig)
    executor: str = "local"
    workers: int = 1
    ray_address: str | None = None
    compare: Path | None = None
    report: bool = True
    threads_per_worker: int | None = None


@dataclass
class BatchOutcome:
    """What a batch did."""

    results: list[LogResult]
    skipped: int
    interrupted: bool
    wall_s: float
    table_path: Path | None = None
    report_path: Path | None = None

    @property
    def failed(self) -> list[LogResult]:
        """Results whose log failed."""
        return [r for r in self.results if r.status != STATUS_OK]


class Progress:
    """One line per finished log on a stream: done/failed counts and the ETA."""

    def __init__(self, total: int, stream: TextIO | None = None) -> None:
        self.total = total
        self.done = 0
        self.failed = 0
        self.t0 = time.perf_counter()
        self.stream = stream if stream is not None else sys.stderr

    def update(self, r: LogResult) -> None:
        """Count one finished log and print its line."""
        self.done += 1
        self.failed += r.status != STATUS_OK
        elapsed = time.perf_counter() - self.t0
        eta = elapsed / self.done * (self.total - self.done)
        what = (
            f"minFDE {r.overall.min_fde_m:.2f} m, {r.overall.scored} scored"
            if r.status == STATUS_OK and r.overall
            else r.error.splitlines()[0][:120]
        )
        print(
            f"[{self.done}/{self.total}] {r.status:6s} {r.name} ({r.duration_s:.1f} s; {what})"
            f" | failed {self.failed} | ETA {eta:.0f} s",
            file=self.stream,
            flush=True,
        )


def plan(
    refs: list[LogRef], score: ScoreConfig, previous: list[LogResult]
) -> tuple[list[LogJob], dict[str, LogResult]]:
    """Jobs still to run, and the earlier ok results that stand (by log name).

    A log is skipped when an earlier run scored it ``ok`` with the same input
    hash, model and config hash; failed logs are always retried.
    """
    config_hash = score.config_hash()
    done = {result_key(r): r for r in previous if r.status == STATUS_OK}
    jobs: list[LogJob] = []
    kept: dict[str, LogResult] = {}
    for ref in refs:
        h = ref.input_hash()
        hit = done.get((ref.name, h, score.model, config_hash))
        if hit is not None:
            kept[ref.name] = hit
        else:
            jobs.append(LogJob(ref=ref, input_hash=h, config=score, config_hash=config_hash))
    return jobs, kept


def run_batch(
    cfg: BatchConfig, fn: JobFn = score_log, progress: Callable[[int], Progress] | None = None
) -> BatchOutcome:
    """Score every log under ``cfg.inputs`` and write the results to ``cfg.out_dir``.

    Ctrl-C stops the executor; what finished is kept (journal, table, summary,
    report) and the outcome says ``interrupted``.

    Raises:
        DiscoveryError: no logs, or a missing input.
        ExecutorError: the executor could not start.
        ResultsError: the output directory is not writable.
    """
    t0 = time.perf_counter()
    refs = discover_logs(list(cfg.inputs))
    try:
        cfg.out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ResultsError(f"Could not create {cfg.out_dir}: {err}") from None
    journal = Journal(cfg.out_dir)
    jobs, kept = plan(refs, cfg.score, journal.load())
    if journal.torn_lines:
        print(
            f"replay score: warning: {journal.path}: {journal.torn_lines} torn line(s) "
            "skipped (an earlier run was killed while writing); their logs are scored "
            "again",
            file=sys.stderr,
        )
    fresh: dict[str, LogResult] = {}
    interrupted = False
    bar = (progress or (lambda n: Progress(n)))(len(jobs))
    if jobs:
        executor = make_executor(cfg.executor, cfg.workers, cfg.ray_address, cfg.threads_per_worker)
        try:
            for result in executor.run(fn, jobs):
                journal.append(result)
                fresh[result.name] = result
                bar.update(result)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            executor.close()
    results = [fresh.get(r.name) or kept[r.name] for r in refs if r.name in fresh or r.name in kept]
    outcome = BatchOutcome(
        results=results, skipped=len(kept), interrupted=interrupted, wall_s=time.perf_counter() - t0
    )
    _write_outputs(cfg, outcome, refs)
    return outcome


def _write_outputs(cfg: BatchConfig, outcome: BatchOutcome, refs: list[LogRef]) -> None:
    outcome.table_path = write_table(outcome.results, cfg.out_dir)
    payload = summary(
        outcome.results,
        discovered=len(refs),
        skipped=outcome.skipped,
        interrupted=outcome.interrupted,
        wall_s=outcome.wall_s,
        model=cfg.score.model,
        config_hash=cfg.score.config_hash(),
        executor=cfg.executor,
        workers=cfg.workers,
        merged_logs=merged_logs(refs),
    )
    write_summary(payload, cfg.out_dir)
    if cfg.report:
        outcome.report_path = write_report(cfg.out_dir, compare=cfg.compare)
