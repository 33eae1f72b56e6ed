"""Prediction times → batched SILM forward passes → scores once the future is known.

Scenes (the confirmed tracks' histories at one prediction time) queue in
``pending`` until ``batch_size`` of them wait or the oldest has waited
``max_wait_ns``; one ``predict`` call then serves them all. Predicted scenes
wait in ``awaiting`` until the log has passed their horizon (plus a margin),
then are scored and handed back for writing.

With a ``worker`` (``"process"`` or ``"thread"``, :mod:`replay.pipeline.worker`) a
batch's forward pass runs there while the caller goes on decoding and tracking; a
released scene carries its batch's :class:`~replay.pipeline.scene.Job` and
:meth:`~replay.pipeline.scene.Scene.resolve` waits for it. Which scenes are released
when depends only on the stamps, never on the worker, so the output is the same either way.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from replay.pipeline.scene import Job, PredictFn, Prediction, Scene
from replay.pipeline.worker import PackedScene, Runner, ThreadRunner, fork_runner
from silm.scene import SceneColumns


@dataclass
class PredictionStage:
    """Batches scenes for the predictor and releases them when their future is known.

    Attributes:
        predict: scenes → per scene (xy_map [N, M, F, 2], probs [N, M]); None when a
            ``runner`` that has its own is given.
        batch_size: scenes per forward pass.
        max_wait_ns: longest a scene waits for its batch to fill (stamp clock).
        ready_after_ns: horizon + margin: a scene is scored when the stamps reach t + this.
        worker: where the forward passes run: ``"none"`` (inline, in the caller),
            ``"thread"`` or ``"process"`` (see the module doc).
        worker_init: run first in a ``"process"`` worker (e.g. torch's thread count).
        runner: a worker already started (its ``worker`` kind given too); else
            :meth:`start` starts one.
    """

    predict: PredictFn | None
    batch_size: int
    max_wait_ns: int
    ready_after_ns: int
    worker: str = "none"
    worker_init: Callable[[], None] | None = None
    pending: deque[Scene] = field(default_factory=deque)
    awaiting: deque[Scene] = field(default_factory=deque)
    batches: int = 0
    scenes_predicted: int = 0
    runner: Runner | None = None

    def __post_init__(self) -> None:
        if self.worker not in ("none", "thread", "process"):
            raise ValueError(f"worker must be 'none', 'thread' or 'process', got {self.worker!r}")
        if self.predict is None and self.runner is None:
            raise ValueError("a stage needs a predict function or a runner")

    @property
    def background(self) -> bool:
        """True when the forward passes run outside the caller's thread."""
        return self.worker != "none"

    def start(self, prepare: Callable[[], None] | None = None) -> None:
        """Start the worker (if there is one) and run ``prepare`` (the predictor's one-time
        set-up) in it now. A ``"process"`` worker is forked here: before the caller starts
        threads of its own. Errors of ``prepare`` surface with the first batch (the worker
        runs it again).
        """
        if self.runner is not None or self.worker == "none":
            return
        assert self.predict is not None
        if self.worker == "process":
            predict = self.predict
            self.runner = fork_runner(lambda: (predict, prepare, None), self.worker_init)
            if self.runner is None:
                self.worker = "thread"
        if self.runner is None:
            self.runner = ThreadRunner(self.predict, prepare)

    def _worker(self) -> Runner:
        if self.runner is None:
            self.start()
        assert self.runner is not None
        return self.runner

    def add(self, scene: Scene) -> None:
        """Queue one scene."""
        self.pending.append(scene)

    def _run_batch(self, n: int) -> None:
        batch = [self.pending.popleft() for _ in range(min(n, len(self.pending)))]
        if not batch:
            return
        if self.background:
            job = Job(batch, self._worker().submit(batch))
            for scene in batch:
                scene.job = job
        else:
            assert self.predict is not None
            for scene, (xy, pr) in zip(batch, self.predict(batch), strict=True):
                scene.xy_map, scene.probs = xy, pr
        self.awaiting.extend(batch)
        self.batches += 1
        self.scenes_predicted += len(batch)

    def advance(self, now_ns: int, force_log_ns: int | None = None) -> list[Scene]:
        """Run due batches; return the scenes whose future is known at stamp ``now_ns``.

        Args:
            now_ns: newest stamp the tracker has seen.
            force_log_ns: also release every scene to be written at or before this log
                time, ready or not (the output buffer cannot hold it longer).
        """
        while len(self.pending) >= self.batch_size:
            self._run_batch(self.batch_size)
        forced = force_log_ns is not None and any(
            s.log_time_ns <= force_log_ns for s in self.pending
        )
        if self.pending and (now_ns - self.pending[0].t_ns >= self.max_wait_ns or forced):
            self._run_batch(len(self.pending))
        out = []
        while self.awaiting and (
            self.awaiting[0].t_ns + self.ready_after_ns <= now_ns
            or (force_log_ns is not None and self.awaiting[0].log_time_ns <= force_log_ns)
        ):
            out.append(self.awaiting.popleft())
        return out

    def drain(self) -> list[Scene]:
        """End of log: predict and release everything."""
        while self.pending:
            self._run_batch(self.batch_size)
        out = list(self.awaiting)
        self.awaiting.clear()
        return out

    def close(self) -> None:
        """Stop the worker (batches not started are dropped)."""
        if self.runner is not None:
            self.runner.close()
            self.runner = None

    def oldest_t_ns(self) -> int | None:
        """Stamp of the oldest scene not yet released."""
        ts = [q[0].t_ns for q in (self.pending, self.awaiting) if q]
        return min(ts) if ts else None


def predictor_fn(predictor: Any, scene_input: Any) -> PredictFn:
    """Wrap a ``silm.predictor.Predictor``: scenes → (xy_map, probs) in history order.

    A scene goes to the predictor as ``scene_input(histories, ego)``; one whose histories
    the worker process got as columns (a :class:`~replay.pipeline.worker.PackedScene`) as
    ``silm.scene.SceneColumns`` of those columns, no history rebuilt (such scenes come only
    in the worker process).
    """

    def run(scenes: Sequence[Scene | PackedScene]) -> list[Prediction]:
        inputs, history_ids = [], []
        for s in scenes:
            c = s.columns if isinstance(s, PackedScene) else None
            if c is None:
                inputs.append(scene_input(s.histories, s.ego))
                history_ids.append([h.track_id for h in s.histories])
                continue
            inputs.append(
                SceneColumns(
                    track_ids=np.array(c.track_ids, np.int64),
                    agent_class=np.array(c.classes, np.int64),
                    t_ns=c.stamps_ns[0],
                    dt_s=c.dts_s[0],
                    xy_m=c.xy_m,
                    vel_mps=c.vel_mps,
                    yaw_rad=c.yaw_rad,
                    valid=c.valid,
                    keypoints_xyz_m=c.keypoints_xyz_m,
                    keypoints_conf=c.keypoints_conf,
                    ego=s.ego,
                )
            )
            history_ids.append(c.track_ids)
        out = []
        for ids, p in zip(history_ids, predictor.predict(inputs), strict=True):
            got = np.asarray(p.track_ids).tolist()
            xy, probs = np.asarray(p.xy_map, dtype=np.float64), np.asarray(p.probs, np.float64)
            if got != ids or len(set(ids)) < len(ids):  # not in the histories' order
                index = {int(t): i for i, t in enumerate(got)}
                order = [index[i] for i in ids]
                xy, probs = xy[order], probs[order]
            out.append((xy, probs))
        return out

    return run
