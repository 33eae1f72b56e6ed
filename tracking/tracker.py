"""The multi-object tracker: frames of detections in, tracks and histories out.

Per frame: check the stamp, end every track after a long gap, move the
detections into ``map``, predict every track to the stamp, associate
(by source id when following ids, then gated Mahalanobis + Hungarian,
class-aware), update the matched tracks, start tentative tracks from the
rest, run the life cycle and store one state per live track.

Filters (batched over all tracks, :mod:`tracking.kalman`): constant velocity
for position, a ``[yaw, yaw_rate]`` filter for the heading (box headings
flipped by pi where they disagree with the motion or the track), a random
walk for the box size; each with the noise of the track's class.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from tracking.association import assign, innovation_inverse, log_det, mahalanobis_cost
from tracking.config import TrackerConfig
from tracking.egopose import PoseBuffer
from tracking.filters import FilterBank
from tracking.history import StoredTrack, histories_from_stores
from tracking.ingest import DetectionColumns, MapDetections, ingest
from tracking.stats import TrackerStats
from tracking.store import TrackBuffer
from tracking.types import (
    AgentClass,
    AgentHistory,
    DetectionFrame,
    EgoPose,
    Keypoints,
    Track,
    TrackState,
    TrackStatus,
)

__all__ = ["MultiObjectTracker", "TrackerStats"]


@dataclass(slots=True)
class _Live:
    """Bookkeeping of one live track (its filter state is a row of the bank)."""

    track_id: int
    agent_class: AgentClass
    status: TrackStatus
    hits: int
    last_update_ns: int
    source_id: int | None
    buf: TrackBuffer


class MultiObjectTracker:
    """Tracks agents in ``map`` from frames of detections.

    Feed ego poses (``base_link`` in ``map``, in time order, ideally a little
    ahead of the detections) with :meth:`add_ego_pose` and frames with
    :meth:`update`; read :meth:`active_tracks`, :meth:`latest_states` or
    :meth:`histories` at any time; drain :meth:`finished_tracks` now and then
    (a deleted track is held only until drained) and call :meth:`finish` at
    the end of the log. A live track keeps all its states. Everything skipped
    or odd in the input is counted in :attr:`stats`.

    Example::

        trk = MultiObjectTracker(TrackerConfig())
        trk.add_ego_pose(pose)
        trk.update(frame)
        hist = trk.histories(t_ns, steps=5, dt_s=0.5)

    Args:
        config: the tracker configuration (default ``TrackerConfig()``).
    """

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config or TrackerConfig()
        self.stats = TrackerStats()
        self._poses = PoseBuffer(self.config.pose_tolerance_s, self.config.pose_buffer_s)
        self._bank = FilterBank(self.config)
        self._live: list[_Live] = []  # row i of the bank is self._live[i]
        self._finished: list[_Live] = []
        self._by_source: dict[int, _Live] = {}
        self._last_t_ns: int | None = None
        self._next_id = 1
        self._gate = float(chi2.ppf(self.config.gate_prob, df=2))
        self._fallback_m = np.zeros(max(int(c) for c in AgentClass) + 1)
        for cls, r in self.config.fallback_radius_m.items():
            self._fallback_m[int(cls)] = r

    # ------------------------------------------------------------------ input
    def add_ego_pose(self, pose: EgoPose) -> None:
        """Store an ego pose (``base_link`` in ``map``); fed in time order.

        A pose in other frames, non-finite, repeated or older than the newest
        one is counted in the stats and dropped.
        """
        if (
            pose.frame_id != self.config.map_frame
            or pose.child_frame_id not in self.config.body_frames
        ):
            self.stats.wrong_frame_poses += 1
            return
        why = self._poses.add(pose)
        if why is not None:
            setattr(self.stats, why, getattr(self.stats, why) + 1)

    def update(self, frame: DetectionFrame | DetectionColumns) -> None:
        """Process one frame of detections (in a body frame or already in ``map``).

        ``frame`` may also be the frame's :class:`~tracking.ingest.DetectionColumns`
        (a reader that decodes straight to arrays); the result is the same.
        """
        t = frame.t_ns
        last = self._last_t_ns
        if last is not None and t == last:
            self.stats.duplicate_frames += 1
            return
        if last is not None and t < last:
            self.stats.out_of_order_frames += 1
            return
        if last is not None and (t - last) * 1e-9 > self.config.max_gap_s:
            self.stats.log_gaps += 1
            self._end_all()
        self.stats.frames += 1
        if not (len(frame) if isinstance(frame, DetectionColumns) else frame.detections):
            self.stats.empty_frames += 1
        dets = ingest(frame, self.config, self._poses, self.stats)
        self.stats.detections += len(dets)
        if self._live and last is not None:
            self._bank.predict((t - last) * 1e-9)
        rows, cols, new = self._associate(dets)
        if len(rows):
            flips = self._bank.update(
                rows, dets.xy[cols], dets.yaw[cols], dets.size[cols], dets.z[cols]
            )
            self.stats.heading_flips += flips
        updated = np.zeros(len(self._live), dtype=bool)
        updated[rows] = True
        kps: list[Keypoints | None] = [None] * len(self._live)
        for r, c in zip(rows.tolist(), cols.tolist(), strict=True):
            kps[r] = dets.keypoints[c]
            self._hit(self._live[r], t)
        keep = self._age_unmatched(t, updated)
        if keep is not None:
            updated = updated[keep]
            kps = [k for k, kk in zip(kps, keep.tolist(), strict=True) if kk]
        self._spawn(t, dets, new)
        # new tracks carry the keypoints of the detection that started them
        updated = np.concatenate([updated, np.ones(len(new), dtype=bool)])
        kps.extend(dets.keypoints[j] for j in new.tolist())
        rows_out = self._bank.rows(updated)
        for i, lt in enumerate(self._live):
            lt.buf.append(t, rows_out[i], kps[i])
        self._last_t_ns = t

    # ---------------------------------------------------------- association
    def _associate(self, dets: MapDetections) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Matched (track rows, detection rows) and the unmatched detection rows."""
        m = len(dets)
        rows: list[int] = []
        cols: list[int] = []
        free = np.ones(m, dtype=bool)
        if self.config.follow_ids and m:
            self._follow_ids(dets, rows, cols, free)
        free_t = np.ones(len(self._live), dtype=bool)
        free_t[rows] = False
        ti, di = np.flatnonzero(free_t), np.flatnonzero(free)
        bank = self._bank
        if len(ti) and len(di):
            S_inv = innovation_inverse(bank.P[ti, :2, :2], bank.R_pos[ti])
            d2 = mahalanobis_cost(bank.x[ti, :2], S_inv, dets.xy[di])
            nll = d2 + log_det(bank.P[ti, :2, :2], bank.R_pos[ti])[:, None]
            allowed = bank.cls[ti][:, None] == dets.cls[di][None, :]
            a = assign(d2, allowed, self._gate, cost=nll)
            rows.extend(ti[a.tracks].tolist())
            cols.extend(di[a.detections].tolist())
            free[di[a.detections]] = False
            free_t[ti[a.tracks]] = False
        if free.any() and free_t.any():
            self._fallback(dets, rows, cols, free, free_t)
        rows_a, cols_a = np.array(rows, dtype=np.intp), np.array(cols, dtype=np.intp)
        order = np.argsort(rows_a, kind="stable")  # track order: cheap bank updates
        return rows_a[order], cols_a[order], np.flatnonzero(free)

    def _fallback(
        self,
        dets: MapDetections,
        rows: list[int],
        cols: list[int],
        free: np.ndarray,
        free_t: np.ndarray,
    ) -> None:
        """A left-over confirmed track and detection of its class closer than the class
        radius are the same object even outside the gate (no duplicate track)."""
        bank = self._bank
        ti = np.array(
            [
                i
                for i in np.flatnonzero(free_t).tolist()
                if self._live[i].status is not TrackStatus.TENTATIVE
                and self._fallback_m[bank.cls[i]] > 0.0
            ],
            dtype=np.intp,
        )
        if not len(ti):
            return
        di = np.flatnonzero(free)
        dist = np.hypot(*(dets.xy[di][None, :, :] - bank.x[ti, None, :2]).transpose(2, 0, 1))
        allowed = bank.cls[ti][:, None] == dets.cls[di][None, :]
        a = assign(dist / self._fallback_m[bank.cls[ti]][:, None], allowed, 1.0)
        rows.extend(ti[a.tracks].tolist())
        cols.extend(di[a.detections].tolist())
        free[di[a.detections]] = False

    def _follow_ids(
        self, dets: MapDetections, rows: list[int], cols: list[int], free: np.ndarray
    ) -> None:
        row_of = {id(lt): i for i, lt in enumerate(self._live)}
        seen: set[int] = set()
        for j, sid in enumerate(dets.source_ids):
            if sid is None:
                continue
            if sid in seen:
                self.stats.duplicate_id_detections += 1
                continue
            seen.add(sid)
            lt = self._by_source.get(sid)
            if lt is None:
                continue  # a new source id: left free, so it starts a track
            if int(lt.agent_class) != int(dets.cls[j]):
                self.stats.class_mismatch_detections += 1
            rows.append(row_of[id(lt)])
            cols.append(j)
            free[j] = False

    # ------------------------------------------------------------ life cycle
    def _hit(self, lt: _Live, t: int) -> None:
        lt.hits += 1
        lt.last_update_ns = t
        if lt.status is not TrackStatus.CONFIRMED and lt.hits >= self.config.confirm_hits:
            if lt.status is TrackStatus.TENTATIVE:
                self.stats.tracks_confirmed += 1
            lt.status = TrackStatus.CONFIRMED

    def _age_unmatched(self, t: int, updated: np.ndarray) -> np.ndarray | None:
        """Coast or delete the tracks not updated at ``t``; the kept rows, or None if all."""
        cfg = self.config
        keep = np.ones(len(self._live), dtype=bool)
        for i in np.flatnonzero(~updated).tolist():
            lt = self._live[i]
            age_s = (t - lt.last_update_ns) * 1e-9
            if lt.status is TrackStatus.TENTATIVE:
                if age_s > cfg.tentative_max_age_s:
                    keep[i] = False
            elif age_s > cfg.max_coast_s:
                keep[i] = False
            else:
                lt.status = TrackStatus.COASTING
        if keep.all():
            return None
        for i in np.flatnonzero(~keep).tolist():
            self._retire(self._live[i])
        self._live = [lt for lt, k in zip(self._live, keep.tolist(), strict=True) if k]
        self._bank.keep(keep)
        return keep

    def _retire(self, lt: _Live) -> None:
        self.stats.tracks_deleted += 1
        if lt.source_id is not None and self._by_source.get(lt.source_id) is lt:
            del self._by_source[lt.source_id]
        if lt.status is TrackStatus.TENTATIVE:
            return  # never confirmed: not a track anyone reads
        lt.status = TrackStatus.DELETED
        lt.buf.trim_coasted_tail()
        self._finished.append(lt)

    def _end_all(self) -> None:
        for lt in self._live:
            self._retire(lt)
        self._live = []
        self._bank.keep(np.zeros(0, dtype=bool))

    def _spawn(self, t: int, dets: MapDetections, new: np.ndarray) -> None:
        if not len(new):
            return
        self._bank.add(dets.cls[new], dets.xy[new], dets.yaw[new], dets.size[new], dets.z[new])
        confirmed = self.config.confirm_hits <= 1
        for j in new.tolist():
            sid = dets.source_ids[j] if self.config.follow_ids else None
            if sid is not None and sid in self._by_source:
                sid = None  # a duplicate of a followed id: keep the first owner
            lt = _Live(
                track_id=self._next_id,
                agent_class=AgentClass(int(dets.cls[j])),
                status=TrackStatus.CONFIRMED if confirmed else TrackStatus.TENTATIVE,
                hits=1,
                last_update_ns=t,
                source_id=sid,
                buf=TrackBuffer(),
            )
            self._next_id += 1
            self.stats.tracks_created += 1
            self.stats.tracks_confirmed += int(confirmed)
            if sid is not None:
                self._by_source[sid] = lt
            self._live.append(lt)

    # ---------------------------------------------------------------- output
    def active_tracks(
        self, confirmed_only: bool = True, since_ns: int | None = None
    ) -> list[Track]:
        """Live tracks (confirmed and coasting; tentative too unless ``confirmed_only``).

        Args:
            confirmed_only: leave out tentative tracks.
            since_ns: only the states at or after this stamp (a live track keeps
                all its states; on a long log, ask for the window you need); a
                track with none there is left out.
        """
        out = []
        for lt in self._live:
            if confirmed_only and lt.status is TrackStatus.TENTATIVE:
                continue
            tr = _as_track(lt, since_ns)
            if tr.states:
                out.append(tr)
        return out

    def latest_states(self, confirmed_only: bool = True) -> list[tuple[int, TrackState]]:
        """(track id, newest state) of each live track; cheap enough to call every frame."""
        out = []
        for lt in self._live:
            if confirmed_only and lt.status is TrackStatus.TENTATIVE:
                continue
            out.append((lt.track_id, lt.buf.state(lt.buf.n - 1)))
        return out

    def histories(self, t_ns: int, steps: int, dt_s: float) -> list[AgentHistory]:
        """One causal fixed-rate history per confirmed live track that exists at ``t_ns``."""
        stored: list[StoredTrack] = []
        for lt in self._live:
            if lt.status is TrackStatus.TENTATIVE:
                continue
            t, rows = lt.buf.view()
            if t[0] > t_ns:
                continue
            stored.append((lt.track_id, lt.agent_class, t, rows, lt.buf.keypoints_view()))
        return histories_from_stores(stored, t_ns, steps, dt_s, self.config.history_max_age_s)

    def drop_states_before(self, t_ns: int) -> None:
        """Forget the live tracks' states older than ``t_ns`` (each keeps at least its newest).

        For long logs: a caller that never reads further back (a streaming
        pipeline) keeps memory bounded. Histories, :meth:`active_tracks` and
        finished tracks then start at ``t_ns``; nothing newer changes.
        """
        for lt in self._live:
            lt.buf.drop_before(t_ns)

    def finished_tracks(self) -> list[Track]:
        """Tracks deleted or ended since the last call (drained: each returned once)."""
        out = [_as_track(lt) for lt in self._finished]
        self._finished = []
        return out

    def discard_finished(self, end: bool = False) -> int:
        """Drop the finished tracks without building them (a caller that never reads them).

        Args:
            end: first end every live track, as :meth:`finish` does.

        Returns:
            How many were dropped.
        """
        if end:
            self._end_all()
        n = len(self._finished)
        self._finished = []
        return n

    def finish(self) -> list[Track]:
        """End of log: end every live track and return all finished tracks not yet drained."""
        self._end_all()
        return self.finished_tracks()


def _as_track(lt: _Live, since_ns: int | None = None) -> Track:
    return Track(
        track_id=lt.track_id,
        agent_class=lt.agent_class,
        status=lt.status,
        states=lt.buf.to_states(since_ns),
    )
