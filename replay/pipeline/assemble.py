"""Streaming join of detections, keypoints and ego poses into tracker input, in stamp order.

A detections frame is held until (a) its keypoints arrived (same header
stamp; only when the log has a keypoints channel) and (b) an ego pose at or
after its stamp arrived, so the tracker can interpolate — or until the log
has moved ``hold_ns`` past it, whichever comes first. Ego poses are handed
on as soon as they come (the tracker buffers them), so they run ahead of the
frames they serve.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from replay.decode.keypoints import KeypointsSet, attach_keypoints
from tracking.ingest import DetectionColumns
from tracking.types import DetectionFrame, EgoPose

Frame = DetectionFrame | DetectionColumns
"""A detections message as objects or, from the direct readers, as the tracker's columns."""


@dataclass
class _Held:
    frame: Frame
    log_time_ns: int
    keypoints: KeypointsSet | None = None


@dataclass
class Assembler:
    """Joins the three input streams.

    Attributes:
        want_keypoints: the log has a keypoints channel (wait for it).
        hold_ns: longest a frame waits for its keypoints or a later ego pose (log time).
        orphan_keypoints: keypoint entries whose index named no detection.
        unmatched_keypoints: keypoints messages with no detections message of their stamp.
    """

    want_keypoints: bool = False
    hold_ns: int = 500_000_000
    orphan_keypoints: int = 0
    unmatched_keypoints: int = 0
    frames_without_keypoints: int = 0
    _held: deque[_Held] = field(default_factory=deque)
    _early_kps: dict[int, KeypointsSet] = field(default_factory=dict)
    _last_ego_ns: int = -(2**62)
    _poses: list[EgoPose] = field(default_factory=list)

    def add_frame(self, frame: Frame, log_time_ns: int) -> None:
        """A decoded detections message (``log_time_ns``: when the log recorded it)."""
        held = _Held(frame, log_time_ns, self._early_kps.pop(frame.t_ns, None))
        self._held.append(held)

    def add_keypoints(self, kps: KeypointsSet) -> None:
        """A decoded keypoints message."""
        for h in self._held:
            if h.frame.t_ns == kps.t_ns and h.keypoints is None:
                h.keypoints = kps
                return
        self._early_kps[kps.t_ns] = kps
        if len(self._early_kps) > 64:  # never matched: drop the oldest
            self._early_kps.pop(min(self._early_kps))
            self.unmatched_keypoints += 1

    def never_matched_keypoints(self) -> int:
        """Keypoints messages no detections message of their stamp came for (so far)."""
        return self.unmatched_keypoints + len(self._early_kps)

    def add_pose(self, pose: EgoPose) -> None:
        """A decoded ego pose (``base_link`` in ``map``)."""
        self._last_ego_ns = max(self._last_ego_ns, pose.t_ns)
        self._poses.append(pose)

    def _ready(self, h: _Held, now_ns: int) -> bool:
        if now_ns - h.log_time_ns > self.hold_ns:
            return True
        kp_ok = h.keypoints is not None or not self.want_keypoints
        return kp_ok and self._last_ego_ns >= h.frame.t_ns

    def pop_ready(self, now_ns: int, flush: bool = False) -> tuple[list[EgoPose], list[Frame]]:
        """Poses to feed first, then the frames that may go to the tracker now (stamp order)."""
        poses, self._poses = self._poses, []
        out: list[Frame] = []
        held = sorted(self._held, key=lambda h: h.frame.t_ns)
        keep: deque[_Held] = deque()
        for i, h in enumerate(held):
            if flush or self._ready(h, now_ns):
                out.append(self._join(h))
            else:
                keep.extend(held[i:])  # keep stamp order: later frames wait too
                break
        self._held = keep
        return poses, out

    def _join(self, h: _Held) -> Frame:
        if h.keypoints is None:
            if self.want_keypoints:
                self.frames_without_keypoints += 1
            return h.frame
        frame, orphans = attach_keypoints(h.frame, h.keypoints)
        self.orphan_keypoints += orphans
        return frame
