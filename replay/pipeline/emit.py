"""Scored scenes → the four ``/silm/`` messages, pushed into the reorder buffer.

The bytes come from :mod:`replay.encode.cdr_writers` (checked equal to rosbags'
serialisation of :mod:`replay.encode.messages`' objects).

Scoring (Protocol A definitions, see :mod:`replay.pipeline.scores`): the
future of each predicted agent comes from the ground-truth channel when the
run has one (matched at the prediction time), else from the tracker's
RTS-smoothed track; only agents whose F future steps are all observed are
scored.

A released scene's future is taken at once (it depends on what the tracker
knows at that moment) and its output order is fixed then too (reorder-buffer
sequence numbers reserved); the scoring and writing wait until its prediction
is in -- the forward pass may still run in the background -- or until the
output buffer cannot hold the scene any longer.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from replay.encode import Encoder, cdr_writers
from replay.pipeline.output import ReorderBuffer
from replay.pipeline.scores import MOVING_M, AgentScore, ScoreTotals, aggregate
from replay.pipeline.stage import Scene
from replay.pipeline.state import RunState
from replay.pipeline.truth import gt_futures, stack_futures, tracker_futures
from silm.metrics import min_ade, min_fde
from tracking.types import Track


class Emitter:
    """Scores released scenes and writes their messages."""

    def __init__(
        self,
        state: RunState,
        encoder: Encoder,
        reorder: ReorderBuffer,
        ids: dict[str, int],
        miss_threshold_m: float,
    ) -> None:
        self.state, self.enc, self.reorder, self.ids = state, encoder, reorder, ids
        self.miss_m = miss_threshold_m
        self.totals = ScoreTotals()
        self.agents_predicted = 0
        self.agents_scored = 0
        self._finished: dict[int, Track] = {}
        self._dropped_ns = -(2**62)
        # released scenes waiting for their prediction: (scene, truth, first reserved seq)
        self._waiting: deque[tuple[Scene, tuple[Any, Any, Any], int]] = deque()

    def _collect(self, final: bool) -> dict[int, Track]:
        """Drain the tracker's finished tracks; live + recent finished tracks by id.

        Finished tracks are kept only for the tracker-future scoring (no GT channel).
        """
        tr = self.state.tracker
        if self.state.gt is not None:  # futures come from the ground truth
            tr.discard_finished(end=final)
            return {}
        drained = tr.finish() if final else tr.finished_tracks()
        for t in drained:
            self._finished[t.track_id] = t
        return self._finished

    def _prune(self, oldest_ns: int | None) -> None:
        state = self.state
        if oldest_ns is None:
            oldest_ns = self.state.latest_stamp_ns
        cut = oldest_ns - 2_000_000_000
        # states older than the smoothing window of the oldest unreleased scene and the
        # history window of the next prediction time are never read again
        if cut - self._dropped_ns >= 1_000_000_000:  # once a second of log time is enough
            self._dropped_ns = cut
            state.tracker.drop_states_before(cut - state.history_span_ns)
        for tid in [k for k, t in self._finished.items() if t.states[-1].t_ns < cut]:
            del self._finished[tid]
        if self.state.gt is not None:
            self.state.gt.prune(cut)

    def emit(
        self, scenes: list[Scene], final: bool = False, force_log_ns: int | None = None
    ) -> None:
        """Take the futures of released scenes; score and write those whose prediction is in.

        Args:
            scenes: scenes released by the prediction stage, in order.
            final: the log has ended (everything is scored and written).
            force_log_ns: also wait for and write every scene at or before this log time.
        """
        state = self.state
        finished = self._collect(final)
        if scenes:
            tracks = dict(finished)
            if state.gt is None and not final:
                since = min(sc.t_ns for sc in scenes) - 2_000_000_000  # the smoothing window
                live = state.tracker.active_tracks(False, since_ns=since)
                tracks.update({t.track_id: t for t in live})
            futures = self._tracker_futures(scenes, tracks) if state.gt is None else {}
            for s in scenes:
                self._waiting.append((s, self._truth(s, futures), self.reorder.reserve(4)))
        self._finish(final, force_log_ns)
        self._prune(state.stage.oldest_t_ns())

    def _finish(self, final: bool, force_log_ns: int | None) -> None:
        w = self._waiting
        while w and (
            final
            or w[0][0].predicted()
            or (force_log_ns is not None and w[0][0].log_time_ns <= force_log_ns)
        ):
            s, truth, seq = w.popleft()
            s.resolve()
            s.scores = self._score(s, *truth)
            self.totals.add(s.scores)
            self._write(s, seq)

    def _tracker_futures(
        self, scenes: list[Scene], tracks: dict[int, Track]
    ) -> dict[tuple[int, int], tuple[Any, Any]]:
        """(track id, scene time) -> the track's smoothed future: each track smoothed once
        for every released scene it is in (:func:`tracker_futures`)."""
        state = self.state
        times: dict[int, list[int]] = {}
        for s in scenes:
            for h in s.histories:
                if h.track_id in tracks:
                    times.setdefault(h.track_id, []).append(s.t_ns)
        out: dict[tuple[int, int], tuple[Any, Any]] = {}
        for tid, ts in times.items():
            for t_ns, fut in zip(
                ts, tracker_futures(tracks[tid], ts, state.F, state.dt_s), strict=True
            ):
                out[(tid, t_ns)] = fut
        return out

    def _truth(
        self, s: Scene, futures: dict[tuple[int, int], tuple[Any, Any]]
    ) -> tuple[Any, Any, Any]:
        """(GT keys or Nones, futures [N, F, 2], fully observed [N]) at release time."""
        state = self.state
        n = len(s.histories)
        if state.gt is not None:
            xy_now = np.array([h.xy_m[-1] for h in s.histories]).reshape(n, 2)
            return gt_futures(state.gt, s.t_ns, xy_now, state.F, state.dt_s)
        none = (np.zeros((state.F, 2)), np.zeros(state.F, dtype=bool))
        fut, full = stack_futures([futures.get((h.track_id, s.t_ns), none) for h in s.histories])
        return [None] * n, fut, full

    def _score(self, s: Scene, keys: list[bytes | None], fut: Any, full: Any) -> list[AgentScore]:
        assert s.xy_map is not None
        self.agents_predicted += len(s.histories)
        idx = np.flatnonzero(full)
        if not len(idx):
            return []
        ade = min_ade(s.xy_map[idx], fut[idx])  # [S]
        fde = min_fde(s.xy_map[idx], fut[idx])  # [S]
        self.agents_scored += len(idx)
        now = np.array([s.histories[i].xy_m[-1] for i in idx.tolist()]).reshape(len(idx), 2)
        moving = np.hypot(*(fut[idx, -1] - now).T) >= MOVING_M  # [S] the future's travel
        return [
            AgentScore(
                s.histories[i].track_id,
                keys[i],
                s.histories[i].agent_class,
                float(a),
                float(f),
                bool(f > self.miss_m),
                bool(mv),
            )
            for i, a, f, mv in zip(
                idx.tolist(), ade.tolist(), fde.tolist(), moving.tolist(), strict=True
            )
        ]

    def _write(self, s: Scene, seq: int) -> None:
        state, ros1 = self.state, self.enc.ros_version == 1
        assert s.xy_map is not None and s.probs is not None
        overall, per_class = aggregate(s.scores)
        moving = aggregate(s.scores, moving=True)
        world = state.place.world  # the log's world frame (map, odom, world, ...)
        out = [
            (
                "/silm/tracks",
                cdr_writers.tracks_bytes(
                    ros1, s.t_ns, s.histories, frame=world, existence=s.existence
                ),
            ),
            (
                "/silm/predictions",
                cdr_writers.predictions_bytes(
                    ros1,
                    s.t_ns,
                    s.histories,
                    s.xy_map,
                    s.probs,
                    state.dt_s,
                    frame=world,
                    existence=s.existence,
                ),
            ),
            (
                "/silm/metrics",
                cdr_writers.metrics_bytes(
                    ros1,
                    s.t_ns,
                    state.horizon_ns,
                    int(s.xy_map.shape[1]),
                    self.miss_m,
                    len(s.histories),
                    overall,
                    per_class,
                    s.scores,
                    moving,
                    frame=world,
                ),
            ),
            (
                "/silm/markers",
                cdr_writers.markers_bytes(
                    ros1, s.t_ns, s.histories, s.xy_map, s.probs, state.period_ns, frame=world
                ),
            ),
        ]
        for i, (topic, data) in enumerate(out):
            self.reorder.push(self.ids[topic], s.log_time_ns, s.log_time_ns, data, seq=seq + i)
