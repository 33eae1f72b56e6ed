"""Where a run's forward passes execute: a forked worker process, a worker thread, or inline.

The prediction stage hands each batch of scenes to a *runner* and gets a
:class:`~concurrent.futures.Future` of its per-scene ``(xy_map, probs)`` back.

- :class:`ThreadRunner`: one worker thread. Torch lets go of the GIL inside the
  forward pass, but the predictor's own Python (features, pose rows, outputs)
  holds it, and so competes with the main thread's decoding and tracking.
- :class:`ProcessRunner`: a child process forked from the run, which loads the
  predictor itself (a run forks it first, so the loading overlaps the run's own start),
  or is handed the batch function the parent already has.
  The batches travel over a pipe with the
  histories packed into a few arrays a scene (the predictor takes them as they
  are: no history is rebuilt there), the predictions come back the same way. The
  child has its own interpreter and GIL, so no prediction step waits for the main
  thread or makes it wait. It is forked before the run starts any thread
  of its own (a fork copies only the calling thread), ignores Ctrl-C (the parent
  stops it), exits when its pipe closes, and is terminated when the run ends.

Which scenes are released when depends only on the stamps, never on the runner,
so a run's output is the same with each.
"""

from __future__ import annotations

import contextlib
import functools
import multiprocessing as mp
import pickle
import signal
import sys
import traceback
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any, NamedTuple, NoReturn, Protocol

import numpy as np

from replay import ReplayError
from replay.pipeline.scene import PredictFn, Prediction, Scene
from tracking.history import frozen_histories
from tracking.types import AgentClass, AgentHistory, EgoPose

Loaded = tuple[PredictFn, Callable[[], None] | None, Any]
"""What a worker process loads: the batch function, the predictor's set-up, its info."""
_FIELDS = ("xy_m", "vel_mps", "yaw_rad", "valid", "keypoints_xyz_m", "keypoints_conf", "size_m")
"""AgentHistory array fields, packed as one [N, ...] array each per scene."""


class PredictionWorkerError(ReplayError):
    """The prediction worker process ended without answering."""


class Runner(Protocol):
    """Runs batches of scenes through the predictor somewhere."""

    def submit(self, scenes: list[Scene]) -> Future[list[Prediction]]:
        """Start one batch; the future holds its per-scene (xy_map, probs)."""
        ...

    def close(self) -> None:
        """Stop (a batch not yet started is dropped)."""
        ...


def fork_available() -> bool:
    """True where a run can fork its prediction worker (Linux, with ``fork``)."""
    return sys.platform.startswith("linux") and "fork" in mp.get_all_start_methods()


class ThreadRunner:
    """The batches in one worker thread of this process (see the module doc)."""

    def __init__(self, predict: PredictFn, prepare: Callable[[], None] | None = None) -> None:
        self._predict = predict
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="silm-predict")
        if prepare is not None:  # its errors surface with the first batch (it runs again)
            self._pool.submit(prepare)

    def submit(self, scenes: list[Scene]) -> Future[list[Prediction]]:
        """Start one batch in the worker thread."""
        return self._pool.submit(self._predict, scenes)

    def close(self) -> None:
        """Stop the thread (waits for a running batch)."""
        self._pool.shutdown(wait=True, cancel_futures=True)


class ProcessRunner:
    """The batches in a forked child process (see the module doc).

    Args:
        load: run in the child after the fork: returns the batch function (scenes, there
            :class:`PackedScene` values, -> per scene (xy_map, probs)), the predictor's
            one-time set-up (run right after, its errors surface with the first batch,
            which runs it again) and what the parent may know of the predictor
            (:meth:`info`; picklable). An error is raised in the parent by :meth:`info`
            (or the first batch).
        init: run first in the child (e.g. torch's thread count).

    Raises:
        OSError: the process could not be forked.
    """

    def __init__(self, load: Callable[[], Loaded], init: Callable[[], None] | None = None) -> None:
        ctx = mp.get_context("fork")
        self._conn, child_conn = ctx.Pipe(duplex=True)
        self._proc = ctx.Process(
            target=_serve,
            args=(child_conn, self._conn, load, init),
            name="silm-predict",
            daemon=True,
        )
        with warnings.catch_warnings():  # 3.12+: "fork of a multi-threaded process" (torch's
            warnings.simplefilter("ignore", DeprecationWarning)  # idle pool; none of ours)
            self._proc.start()
        child_conn.close()
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="silm-predict-ipc")
        self._info: tuple[Any] | None = None

    def private_mb(self) -> float | None:
        """The child's private memory now (MB; its pages shared with this process since
        the fork are not counted); None when it is gone or the platform does not say."""
        try:
            text = Path(f"/proc/{self._proc.pid}/smaps_rollup").read_text()
        except OSError:
            return None
        kb = sum(
            int(line.split()[1])
            for line in text.splitlines()
            if line.startswith(("Private_Clean:", "Private_Dirty:"))
        )
        return kb / 1024.0

    def info(self) -> Any:
        """What ``load`` returned of the predictor (waits for it); raises ``load``'s error."""
        if self._info is None:
            self._info = (self._receive(),)
        return self._info[0]

    @property
    def pid(self) -> int | None:
        """The child's process id."""
        return self._proc.pid

    def submit(self, scenes: list[Scene]) -> Future[list[Prediction]]:
        """Send one batch to the child (from a helper thread; the caller goes on)."""
        return self._pool.submit(self._call, scenes)

    def _call(self, scenes: list[Scene]) -> list[Prediction]:
        self.info()  # the child's first answer (when the caller did not wait for it)
        try:
            self._conn.send_bytes(pack_scenes(scenes))
        except OSError:
            self._died()
        out: list[Prediction] = self._receive()
        return out

    def _receive(self) -> Any:
        try:
            reply = self._conn.recv_bytes()
        except (EOFError, OSError):
            self._died()
        status, value, caught = pickle.loads(reply)
        for category, message in caught:
            warnings.warn(message, category, stacklevel=1)
        if status == "error":
            raise value
        return value

    def _died(self) -> NoReturn:
        self._proc.join(timeout=1.0)
        raise PredictionWorkerError(
            f"the prediction worker process (pid {self._proc.pid}) ended without an "
            f"answer (exit code {self._proc.exitcode})"
        ) from None

    def close(self) -> None:
        """Stop the child and reap it (a batch not yet sent is dropped)."""
        self._pool.shutdown(wait=False, cancel_futures=True)
        if self._proc.is_alive():
            self._proc.terminate()  # it holds nothing to save; a blocked recv then ends
        self._proc.join(timeout=5.0)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join()
        self._pool.shutdown(wait=True)
        self._conn.close()


def fork_runner(
    load: Callable[[], Loaded], init: Callable[[], None] | None = None
) -> ProcessRunner | None:
    """A :class:`ProcessRunner`, or None (with a ``RuntimeWarning``) where this process
    cannot fork one (limits, memory): the caller then runs the batches in a thread, which
    gives the same output."""
    try:
        return ProcessRunner(load, init)
    except OSError as err:
        warnings.warn(
            f"prediction runs in a thread: could not fork a worker ({err})",
            RuntimeWarning,
            stacklevel=3,
        )
        return None


def _serve(
    conn: Connection,
    parent_end: Connection,
    load: Callable[[], Loaded],
    init: Callable[[], None] | None,
) -> None:
    """The child: load, report, prepare, then answer batches until the pipe closes."""
    parent_end.close()  # else the parent's death would not close the pipe for us
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the CLI's handler, inherited by fork
    caught: list[tuple[type[Warning], str]] = []

    def guarded(fn: Callable[..., Any], *args: Any) -> Any:
        with warnings.catch_warnings(record=True) as got:
            warnings.simplefilter("default")
            try:
                return fn(*args)
            finally:
                caught.extend((w.category, str(w.message)) for w in got)

    def answer(reply: bytes) -> bool:
        caught.clear()
        try:
            conn.send_bytes(reply)
        except OSError:
            return False
        return True

    if init is not None:
        init()
    try:
        predict, prepare, info = guarded(load)
        reply = pickle.dumps(("ok", info, caught), protocol=pickle.HIGHEST_PROTOCOL)
    except BaseException as err:  # handed to the parent, which raises it
        answer(_error_reply(err, caught))
        return
    if not answer(reply):
        return
    if prepare is not None:
        with contextlib.suppress(Exception):  # raised again by the first batch, which prepares
            guarded(prepare)
    while True:
        try:
            data = conn.recv_bytes()
        except (EOFError, OSError):
            return
        try:
            scenes = unpack_scenes(data)
            reply = pickle.dumps(
                ("ok", guarded(predict, scenes), caught), protocol=pickle.HIGHEST_PROTOCOL
            )
        except BaseException as err:  # handed to the parent, which raises it
            reply = _error_reply(err, caught)
        if not answer(reply):
            return


def _error_reply(err: BaseException, caught: list[tuple[type[Warning], str]]) -> bytes:
    try:
        return pickle.dumps(("error", err, caught), protocol=pickle.HIGHEST_PROTOCOL)
    except Exception:  # an exception that does not pickle: its type, text and traceback
        text = "".join(traceback.format_exception(err)).rstrip()
        return pickle.dumps(("error", RuntimeError(text), caught))


# --------------------------------------------------------------------- transport
def pack_scenes(scenes: Sequence[Scene]) -> bytes:
    """A batch as bytes: per scene its stamps, ego pose and histories as [N, ...] arrays.

    A scene whose histories differ in length is sent as the histories themselves.
    """
    items = []
    for s in scenes:
        hs = s.histories
        cols: tuple[Any, ...] | list[AgentHistory]
        try:
            cols = (
                [h.track_id for h in hs],
                [int(h.agent_class) for h in hs],
                [h.t_ns for h in hs],
                [h.dt_s for h in hs],
                [h.keypoints_derived for h in hs],
                *(np.stack([getattr(h, f) for h in hs]) for f in _FIELDS),
            )
        except ValueError:  # no histories, or steps that differ
            cols = list(hs)
        items.append((s.t_ns, s.log_time_ns, s.ego, cols))
    return pickle.dumps(items, protocol=pickle.HIGHEST_PROTOCOL)


class HistoryColumns(NamedTuple):
    """A scene's histories as :func:`pack_scenes` sends them: per history its id, class,
    stamp, step and derived flag, and its arrays stacked, one row a history."""

    track_ids: list[int]
    classes: list[int]  # AgentClass ints
    stamps_ns: list[int]
    dts_s: list[float]
    derived: list[bool]
    xy_m: np.ndarray  # [N, T, 2] map (m)
    vel_mps: np.ndarray  # [N, T, 2] map (m/s)
    yaw_rad: np.ndarray  # [N, T] map (rad)
    valid: np.ndarray  # [N, T] bool
    keypoints_xyz_m: np.ndarray  # [N, T, 9, 3] map (m)
    keypoints_conf: np.ndarray  # [N, T, 9]
    size_m: np.ndarray  # [N, 3] (m)

    def uniform(self) -> bool:
        """True when every history has the same stamp and the same step."""
        t, dt = self.stamps_ns, self.dts_s
        return t.count(t[0]) == len(t) and dt.count(dt[0]) == len(dt)

    def histories(self) -> list[AgentHistory]:
        """The histories themselves (their arrays read-only views of these)."""
        return frozen_histories(
            self.track_ids,
            [AgentClass(c) for c in self.classes],
            self.stamps_ns,
            self.dts_s,
            self.xy_m,
            self.vel_mps,
            self.yaw_rad,
            self.valid,
            self.keypoints_xyz_m,
            self.keypoints_conf,
            self.size_m,
            self.derived,
        )


@dataclass(eq=False)
class PackedScene:
    """A scene as the worker process hands it to the batch function, in place of a
    :class:`~replay.pipeline.scene.Scene` (:func:`unpack_scenes`).

    Attributes:
        t_ns: prediction time (header-stamp clock).
        log_time_ns: log time its messages are written at.
        ego: ego pose at ``t_ns``, if known.
        packed: its histories as columns, or (where they differ in length) as histories.
    """

    t_ns: int
    log_time_ns: int
    ego: EgoPose | None
    packed: HistoryColumns | list[AgentHistory]

    @property
    def columns(self) -> HistoryColumns | None:
        """The histories as columns, where they came so and share one stamp and step."""
        c = self.packed
        return c if isinstance(c, HistoryColumns) and c.uniform() else None

    @functools.cached_property
    def histories(self) -> list[AgentHistory]:
        """The histories (built from the columns on first use)."""
        c = self.packed
        return c.histories() if isinstance(c, HistoryColumns) else c


def unpack_scenes(data: bytes) -> list[PackedScene]:
    """The scenes of :func:`pack_scenes`, their histories as columns where they were sent so."""
    out = []
    for t_ns, log_time_ns, ego, cols in pickle.loads(data):
        packed = cols if isinstance(cols, list) else HistoryColumns(*cols)
        out.append(PackedScene(t_ns, log_time_ns, ego, packed))
    return out
