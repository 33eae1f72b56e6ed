"""Executors: run the job function over many jobs, yielding results as they finish.

Both run the same picklable job function (:func:`replay.score.adapter.score_log`):

* :class:`LocalPoolExecutor` — a process pool (``spawn`` start method, so
  workers do not inherit torch's threads), ``--workers N``;
* :class:`RayExecutor` — Ray tasks (``--executor ray``), on the cluster at
  ``--ray-address`` or on a local cluster it starts and stops itself. Ray is
  imported only here, only when this executor is built (``cluster`` extra).

A worker that dies (e.g. killed for memory) turns its job into a failed
result; the other jobs go on.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing as mp
import os
import signal
import sys
from collections.abc import Callable, Generator, Iterator, Sequence
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Protocol

from replay import ReplayError
from replay.score.jobs import STATUS_FAILED, LogJob, LogResult, remove_own_temp_dirs

JobFn = Callable[[LogJob], LogResult]


class ExecutorError(ReplayError):
    """An executor could not start (e.g. Ray missing or its cluster unreachable)."""


class Executor(Protocol):
    """Runs jobs; yields results in completion order."""

    name: str
    workers: int

    def run(self, fn: JobFn, jobs: Sequence[LogJob]) -> Iterator[LogResult]:
        """Start every job and yield each result as it finishes."""
        ...

    def close(self) -> None:
        """Stop what is still running and release the workers (safe to call twice)."""
        ...


def failed_result(job: LogJob, error: str) -> LogResult:
    """A failed result for a job whose worker did not report one."""
    return LogResult(
        name=job.ref.name,
        paths=tuple(str(p) for p in job.ref.paths),
        input_hash=job.input_hash,
        model=job.config.model,
        config_hash=job.config_hash,
        status=STATUS_FAILED,
        error=error,
    )


THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent(parent_pid: int) -> None:
    """Make this (worker) process end when ``parent_pid`` does, however it ends.

    Linux: ``prctl(PR_SET_PDEATHSIG, SIGTERM)``; on SIGTERM the worker removes its job's
    temporary directory and exits at once (an exception would be caught by the pool's
    worker loop, which would then wait for a parent that is gone). A parent already gone
    (the race before the call) ends it at once. Elsewhere nothing is set: a worker
    finds out at its next job that its pipe is closed.
    """
    signal.signal(signal.SIGTERM, _stop_now)
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent_pid:
        os._exit(0)


def _stop_now(signum: int, frame: object) -> None:
    remove_own_temp_dirs()
    os._exit(128 + signum)


def _init_worker(threads: int, parent_pid: int = 0) -> None:
    """Pool worker start-up: end with the parent; cap math-library threads so workers do
    not oversubscribe."""
    if parent_pid:
        die_with_parent(parent_pid)
    for name in THREAD_ENV:
        os.environ[name] = str(threads)
    try:
        import torch
    except ImportError:
        return
    torch.set_num_threads(threads)


class LocalPoolExecutor:
    """A local process pool of ``workers`` processes.

    Each worker gets one math thread (torch, OpenMP) unless told otherwise, as
    Ray gives its one-CPU tasks one thread: scale with workers, not threads.
    Measured on 8 generated logs (bench/score_timing.py), one worker with
    torch's default two threads took 52 s, with one thread 16.5 s; without the
    cap two workers also oversubscribe two cores.
    """

    name = "local"

    def __init__(self, workers: int = 1, threads_per_worker: int | None = None) -> None:
        if workers < 1:
            raise ExecutorError(f"--workers must be at least 1, got {workers}")
        self.workers = workers
        self.threads = threads_per_worker or 1
        self._pool: cf.ProcessPoolExecutor | None = None

    def run(self, fn: JobFn, jobs: Sequence[LogJob]) -> Iterator[LogResult]:
        """Submit every job to the pool; yield results as they complete.

        If a worker dies (the pool breaks), the jobs that had not finished are
        run again one at a time in a fresh one-process pool, so only the job
        that kills its worker is recorded as failed.
        """
        unfinished = yield from self._run_pool(fn, jobs, self.workers)
        while unfinished:
            first, rest = unfinished[0], unfinished[1:]
            left = yield from self._run_pool(fn, [first], 1)
            if left:  # it broke its worker again: record it and go on
                yield failed_result(
                    first,
                    "worker died while scoring this log (killed, e.g. out of memory, or crashed)",
                )
            unfinished = rest
        self.close()

    def _run_pool(
        self, fn: JobFn, jobs: Sequence[LogJob], workers: int
    ) -> Generator[LogResult, None, list[LogJob]]:
        """Run ``jobs`` in a new pool; returns the jobs lost to a broken pool."""
        self.close()
        self._pool = cf.ProcessPoolExecutor(
            max_workers=workers,
            mp_context=mp.get_context("spawn"),
            initializer=_init_worker,
            initargs=(self.threads, os.getpid()),
        )
        futures = {self._pool.submit(fn, job): job for job in jobs}
        lost: list[LogJob] = []
        for fut in cf.as_completed(futures):
            job = futures[fut]
            try:
                yield fut.result()
            except cf.CancelledError:
                continue
            except BrokenProcessPool:
                lost.append(job)
            except Exception as err:  # the result did not pickle/unpickle
                yield failed_result(job, f"worker failed: {type(err).__name__}: {err}")
        return sorted(lost, key=lambda j: j.ref.name)

    def close(self) -> None:
        """Cancel queued jobs and stop the workers."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        procs = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:  # running jobs: stop them now rather than wait (Ctrl-C)
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(timeout=5)


class RayExecutor:
    """Ray tasks, one per job (``num_cpus=1`` each).

    Args:
        address: Ray cluster address (``ray://…`` or ``host:port``); None starts
            a local cluster with ``workers`` CPUs, stopped again by :meth:`close`.
        workers: CPUs of the local cluster (ignored with an address).
    """

    name = "ray"

    def __init__(self, address: str | None = None, workers: int = 2) -> None:
        try:
            import ray
        except ImportError:
            raise ExecutorError(
                "--executor ray needs Ray: pip install 'silm-replay[cluster]'"
            ) from None
        self._ray: Any = ray
        self.workers = workers
        self.address = address
        self._started = False
        self._pending: list[Any] = []
        try:
            if not ray.is_initialized():
                if address is None:
                    ray.init(
                        num_cpus=workers,
                        include_dashboard=False,
                        log_to_driver=False,
                        configure_logging=False,
                    )
                else:
                    ray.init(address=address, log_to_driver=False)
                self._started = True
        except (ConnectionError, RuntimeError, ValueError) as err:
            raise ExecutorError(
                f"Could not start or reach Ray at {address or 'local'}: {err}"
            ) from None

    def run(self, fn: JobFn, jobs: Sequence[LogJob]) -> Iterator[LogResult]:
        """Submit one task per job; yield results as tasks finish."""
        ray = self._ray
        remote = ray.remote(num_cpus=1, max_retries=0)(fn)
        by_ref = {remote.remote(job): job for job in jobs}
        self._pending = list(by_ref)
        while self._pending:
            done, self._pending = ray.wait(self._pending, num_returns=1)
            ref = done[0]
            try:
                yield ray.get(ref)
            except Exception as err:  # RayTaskError, WorkerCrashedError …
                yield failed_result(by_ref[ref], f"ray task failed: {type(err).__name__}: {err}")
        self.close()

    def close(self) -> None:
        """Cancel unfinished tasks; shut down the cluster if this executor started it."""
        ray = self._ray
        for ref in self._pending:
            with contextlib.suppress(Exception):  # already finished or gone
                ray.cancel(ref, force=True)
        self._pending = []
        if self._started and ray.is_initialized():
            ray.shutdown()
            self._started = False


def make_executor(
    kind: str, workers: int, ray_address: str | None = None, threads_per_worker: int | None = None
) -> Executor:
    """``local`` or ``ray`` executor (``threads_per_worker`` applies to the local pool).

    Raises:
        ExecutorError: unknown kind, or the executor could not start.
    """
    if kind == "local":
        return LocalPoolExecutor(workers, threads_per_worker)
    if kind == "ray":
        return RayExecutor(ray_address, workers)
    raise ExecutorError(f"unknown executor {kind!r} (local or ray)")
