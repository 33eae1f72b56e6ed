"""The multi-object tracker: frames of detections in, tracks and histories out.

Per frame: check the stamp, end every track after a long gap, move the
detections into ``map``, predict every track to the stamp, associate
(by source id when following ids, then gated Mahalanobis + Hungarian,
class-aware), update the matched tracks, start tentative tracks from the
rest, run the life cycle and store one state per live track. The
association step is :mod:`tracking.matching`; a track's bookkeeping, its
existence log-odds and its status are :mod:`tracking.lifecycle`.

Filters (batched over all tracks, :mod:`tracking.kalman`): constant velocity
for position, a ``[yaw, yaw_rate]`` filter for the heading (box headings
flipped by pi where they disagree with the motion or the track), a random
walk for the box size; each with the noise of the track's class.
``TrackerConfig(filter_backend="filterpy")`` runs the same filters as one filterpy
filter per track instead (:mod:`tracking.filterpy_bank`, the same numbers to rounding).
"""

from __future__ import annotations

import math

import numpy as np

from tracking.association import duplicates, score_logit
from tracking.config import TrackerConfig
from tracking.egopose import PoseBuffer
from tracking.filters import FilterBank, Filters
from tracking.framestore import FrameStore
from tracking.history_batch import histories_from_frames
from tracking.ingest import DetectionColumns, MapDetections, ingest
from tracking.lifecycle import (
    CLASS_OF,
    LABEL_CLASS,
    LiveTrack,
    as_track,
    coast_unmatched,
    record_hits,
)
from tracking.matching import associate, chi2_2dof_ppf
from tracking.stats import TrackerStats
from tracking.store import KP_XYZ, NCOL, WIDE
from tracking.types import (
    AgentClass,
    AgentHistory,
    DetectionFrame,
    EgoPose,
    Track,
    TrackState,
    TrackStatus,
)

__all__ = ["MultiObjectTracker", "TrackerStats"]


def _filter_bank(config: TrackerConfig) -> Filters:
    """The filter bank of ``config.filter_backend`` (filterpy is imported only when chosen:
    its import takes seconds)."""
    if config.filter_backend == "filterpy":
        from tracking.filterpy_bank import FilterpyBank  # deferred: filterpy (a 2.5 s import)

        return FilterpyBank(config)
    return FilterBank(config)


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
        self._bank = _filter_bank(self.config)
        self._store = FrameStore()  # the states of the live tracks
        self._live: list[LiveTrack] = []  # row i of the bank is self._live[i]
        self._finished: list[LiveTrack] = []
        self._by_source: dict[int, LiveTrack] = {}
        self._last_t_ns: int | None = None
        self._next_id = 1
        self._gate = chi2_2dof_ppf(self.config.gate_prob)
        self._fallback_m = np.zeros(max(int(c) for c in AgentClass) + 1)
        for cls, r in self.config.fallback_radius_m.items():
            self._fallback_m[int(cls)] = r
        self._birth = np.zeros_like(self._fallback_m)  # [n_classes] birth score
        for cls, b in self.config.birth_min_score.items():
            self._birth[int(cls)] = b
        self._any_birth = bool(np.count_nonzero(self._birth > 0.0))
        self._nms_m = np.zeros_like(self._fallback_m)  # [n_classes] suppression radius
        for cls, r in self.config.nms_radius_m.items():
            self._nms_m[int(cls)] = r
        self._any_nms = bool(np.count_nonzero(self._nms_m > 0.0))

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
        if self._any_nms and len(dets) > 1:
            dup = duplicates(dets.xy, dets.cls, dets.score, self._nms_m)
            if np.count_nonzero(dup):
                self.stats.duplicate_detections += int(np.count_nonzero(dup))
                dets = dets.take((~dup).nonzero()[0])
        self.stats.detections += len(dets)
        if self._live and last is not None:
            self._bank.predict((t - last) * 1e-9)
        rows, cols, new = associate(
            dets,
            self._live,
            self._bank,
            self._by_source,
            self.stats,
            follow_ids=self.config.follow_ids,
            gate=self._gate,
            fallback_m=self._fallback_m,
        )
        m = len(dets)
        src = np.empty(len(self._live), dtype=np.intp)  # the detection of each row (m: none)
        src[:] = m
        if len(rows):
            flips = self._bank.update(
                rows, dets.xy[cols], dets.yaw[cols], dets.size[cols], dets.z[cols]
            )
            self.stats.heading_flips += flips
            src[rows] = cols
            record_hits(
                self._live, rows, t, dets.label[cols], dets.score[cols], self.config, self.stats
            )
        keep = self._age_unmatched(t, src != m)
        if keep is not None:
            src = src[keep]
        if len(new) and self._any_birth:
            born = dets.score[new] >= self._birth[dets.cls[new]]
            if np.count_nonzero(born) < len(new):
                self.stats.unborn_detections += len(new) - int(np.count_nonzero(born))
                new = new[born]
        if len(new):
            self._spawn(t, dets, new)
            src = np.concatenate([src, new])  # a new track has the detection that started it
        if self._live:
            updated = src != m
            block = np.empty((len(self._live), WIDE))  # [N, WIDE] rows of the store
            self._bank.rows(updated, out=block[:, :NCOL])
            block[:, KP_XYZ:] = dets.kp[src]  # (row m of dets.kp: no keypoints)
            self._store.append(t, [lt.key for lt in self._live], block, updated)
        self._last_t_ns = t

    # ------------------------------------------------------------ life cycle
    def _age_unmatched(self, t: int, updated: np.ndarray) -> np.ndarray | None:
        """Coast or delete the tracks not updated at ``t``; the kept rows, or None if all."""
        drop = coast_unmatched(self._live, t, updated, self.config)
        if not drop:
            return None
        for i in drop:
            self._retire(self._live[i])
        keep = np.ones(len(self._live), dtype=bool)
        keep[drop] = False
        self._live = [lt for lt, k in zip(self._live, keep.tolist(), strict=True) if k]
        self._bank.keep(keep)
        return keep

    def _retire(self, lt: LiveTrack) -> None:
        self.stats.tracks_deleted += 1
        if lt.source_id is not None and self._by_source.get(lt.source_id) is lt:
            del self._by_source[lt.source_id]
        if lt.status is TrackStatus.TENTATIVE:  # never confirmed: not a track anyone reads
            self._store.forget(lt.key)
            return
        lt.status = TrackStatus.DELETED
        lt.buf = self._store.release(lt.key)
        lt.buf.trim_coasted_tail()
        self._finished.append(lt)

    def _end_all(self) -> None:
        for lt in self._live:
            self._retire(lt)
        self._live = []
        self._bank.keep(np.zeros(0, dtype=bool))

    def _spawn(self, t: int, dets: MapDetections, new: np.ndarray) -> None:
        self._bank.add(dets.cls[new], dets.xy[new], dets.yaw[new], dets.size[new], dets.z[new])
        cfg = self.config
        logits = score_logit(dets.score[new], cfg.existence_max_logit).tolist()
        for j, c, lab, g in zip(
            new.tolist(), dets.cls[new].tolist(), dets.label[new].tolist(), logits, strict=True
        ):
            confirmed = cfg.confirm_hits <= 1 and g >= cfg.confirm_min_logit
            sid = dets.source_ids[j] if self.config.follow_ids else None
            if sid is not None and sid in self._by_source:
                sid = None  # a duplicate of a followed id: keep the first owner
            lt = LiveTrack(
                track_id=self._next_id,
                agent_class=CLASS_OF[c],
                status=TrackStatus.CONFIRMED if confirmed else TrackStatus.TENTATIVE,
                hits=1,
                last_update_ns=t,
                source_id=sid,
                key=self._store.open(),
                label=lab,
                votes=[int(i == lab) for i in range(len(LABEL_CLASS))],
                logit=g,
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
            tr = as_track(lt, self._store.buffer(lt.key, since_ns))
            if tr.states:
                out.append(tr)
        return out

    def latest_states(self, confirmed_only: bool = True) -> list[tuple[int, TrackState]]:
        """(track id, newest state) of each live track; cheap enough to call every frame."""
        out = []
        for lt in self._live:
            if confirmed_only and lt.status is TrackStatus.TENTATIVE:
                continue
            out.append((lt.track_id, self._store.newest(lt.key)))
        return out

    def histories(self, t_ns: int, steps: int, dt_s: float) -> list[AgentHistory]:
        """One causal fixed-rate history per confirmed live track that exists at ``t_ns``
        (and whose existence log-odds are at least ``report_min_logit``)."""
        floor = self.config.report_min_logit
        tracks = [
            (lt.track_id, lt.agent_class, lt.key)
            for lt in self._live
            if lt.status is not TrackStatus.TENTATIVE and lt.logit >= floor
        ]
        labels = {lt.track_id: lt.label for lt in self._live}
        return histories_from_frames(
            self._store, tracks, t_ns, steps, dt_s, self.config.history_max_age_s, labels
        )

    def existence_probabilities(self) -> dict[int, float]:
        """Track id -> existence probability of every live track: the logistic of its
        existence log-odds (each detection adds the log-odds of its score, each miss takes
        ``miss_logit`` off; clipped to +-``existence_max_logit``)."""
        return {lt.track_id: 1.0 / (1.0 + math.exp(-lt.logit)) for lt in self._live}

    def drop_states_before(self, t_ns: int) -> None:
        """Forget the live tracks' states older than ``t_ns`` (each keeps at least its newest).

        For long logs: a caller that never reads further back (a streaming
        pipeline) keeps memory bounded. Histories, :meth:`active_tracks` and
        finished tracks then start at ``t_ns``; nothing newer changes.
        """
        for lt in self._live:
            self._store.drop_before(lt.key, t_ns)

    def finished_tracks(self) -> list[Track]:
        """Tracks deleted or ended since the last call (drained: each returned once)."""
        out = [as_track(lt, lt.buf) for lt in self._finished if lt.buf is not None]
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
