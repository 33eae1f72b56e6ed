"""``silm_msgs/msg/KeypointsArray`` → keypoints per detection index, and the join with detections.

A KeypointsArray belongs to the detections message with the same header
stamp on ``detections_topic``; ``AgentKeypoints.detection_index`` indexes
that message's objects array.
"""

from __future__ import annotations

import dataclasses
from typing import Any, overload

import numpy as np
import numpy.typing as npt

from replay.decode.objects import stamp_ns
from tracking.ingest import DetectionColumns, KeypointBlock
from tracking.keypoints import frozen_keypoints
from tracking.store import KP_CONF, KP_DERIVED, KP_FLAG, KP_OBSERVED, KP_XYZ, WIDE
from tracking.types import NUM_KEYPOINTS, Detection, DetectionFrame, FloatArray, Keypoints

KEYPOINTS_TYPE = "silm_msgs/msg/KeypointsArray"

# columns of a ``KeypointBlock`` row: 27 xyz, 9 confidences, the flag
_XYZ, _CONF, _FLAG = (
    slice(0, KP_CONF - KP_XYZ),
    slice(KP_CONF - KP_XYZ, KP_FLAG - KP_XYZ),
    KP_FLAG - KP_XYZ,
)


@dataclasses.dataclass(frozen=True, slots=True, eq=False)
class KeypointRun:
    """Entries of one KeypointsArray read as columns, in message order (of two entries with
    one detection index, the later wins). The arrays are read-only; ``xyz_m`` and
    ``confidence`` are views of ``rows``.

    Attributes:
        index: [m] detection index of each entry (int64).
        xyz_m: [m, 9, 3] float64 points in the message's frame (m).
        confidence: [m, 9] float64.
        derived: [m] bool, as ``Keypoints.derived``.
        rows: [m, WIDE - KP_XYZ] float64, each entry as a :class:`KeypointBlock` row (27 xyz,
            9 confidences, ``KP_OBSERVED`` / ``KP_DERIVED``).
    """

    index: npt.NDArray[np.int64]
    xyz_m: FloatArray
    confidence: FloatArray
    derived: npt.NDArray[np.bool_]
    rows: FloatArray

    @classmethod
    def of(
        cls,
        index: npt.NDArray[Any],
        xyz_m: npt.NDArray[Any],
        confidence: npt.NDArray[Any],
        derived: npt.NDArray[Any],
    ) -> KeypointRun:
        """A run of copies of these ([m], [m, 9, 3], [m, 9], [m] nonzero for derived; any
        strides and number types, as views of a message's records)."""
        m = len(index)
        rows = np.empty((m, WIDE - KP_XYZ))  # [m, 27 + 9 + 1]
        rows[:, _XYZ] = xyz_m.reshape(m, 3 * NUM_KEYPOINTS)
        rows[:, _CONF] = confidence
        flag = derived != 0
        rows[:, _FLAG] = np.where(flag, float(KP_DERIVED), float(KP_OBSERVED))
        idx = index.astype(np.int64)
        for arr in (idx, flag, rows):
            arr.setflags(write=False)
        return cls(idx, rows[:, _XYZ].reshape(m, NUM_KEYPOINTS, 3), rows[:, _CONF], flag, rows)


@dataclasses.dataclass(frozen=True, slots=True)
class KeypointsSet:
    """Keypoints of one detections message: its stamp and index → keypoints.

    Attributes:
        walked: index → keypoints of the entries read one by one (all of them when there is
            no ``run``).
        run: the entries read as columns (after the walked ones in the message), or None.
    """

    t_ns: int
    frame_id: str
    detections_topic: str
    walked: dict[int, Keypoints]
    run: KeypointRun | None = None
    _joined: dict[int, Keypoints] | None = dataclasses.field(
        default=None, init=False, repr=False, compare=False
    )

    @property
    def by_index(self) -> dict[int, Keypoints]:
        """Index → keypoints of every entry (the run's after the walked ones; a later entry
        wins); one ``Keypoints`` of the run's rows per entry, built on the first call."""
        run = self.run
        if run is None:
            return self.walked
        joined = self._joined
        if joined is None:
            kps = map(frozen_keypoints, run.xyz_m, run.confidence, run.derived.tolist())
            joined = dict(self.walked)
            joined.update(zip(run.index.tolist(), kps, strict=True))
            object.__setattr__(self, "_joined", joined)
        return joined


def keypoints_array(msg: Any) -> KeypointsSet:
    """Decode one KeypointsArray; agents without exactly 9 points are skipped."""
    out: dict[int, Keypoints] = {}
    for a in msg.agents:
        if len(a.points) != NUM_KEYPOINTS or len(a.confidence) != NUM_KEYPOINTS:
            continue
        xyz = np.array([[p.x, p.y, p.z] for p in a.points], dtype=np.float64)
        out[int(a.detection_index)] = Keypoints(
            xyz_m=xyz,
            confidence=np.asarray(a.confidence, dtype=np.float64),
            derived=bool(a.derived),
        )
    return KeypointsSet(stamp_ns(msg.header.stamp), msg.header.frame_id, msg.detections_topic, out)


@overload
def attach_keypoints(frame: DetectionFrame, kps: KeypointsSet) -> tuple[DetectionFrame, int]: ...


@overload
def attach_keypoints(
    frame: DetectionColumns, kps: KeypointsSet
) -> tuple[DetectionColumns, int]: ...


def attach_keypoints(
    frame: DetectionFrame | DetectionColumns, kps: KeypointsSet
) -> tuple[DetectionFrame | DetectionColumns, int]:
    """Put the keypoints on the detections they index.

    Returns:
        The new frame (columns for columns) and how many keypoint entries indexed no
        detection.
    """
    if isinstance(frame, DetectionColumns):
        return _attach_columns(frame, kps)
    dets = list(frame.detections)
    orphans = 0
    for i, kp in kps.by_index.items():
        if 0 <= i < len(dets):
            d = dets[i]  # positional rebuild: several times cheaper than dataclasses.replace
            dets[i] = Detection(
                d.t_ns,
                d.frame_id,
                d.x_m,
                d.y_m,
                d.z_m,
                d.length_m,
                d.width_m,
                d.height_m,
                d.yaw_rad,
                d.agent_class,
                d.score,
                d.vx_mps,
                d.vy_mps,
                kp,
                d.track_id,
                d.label,
            )
        else:
            orphans += 1
    return DetectionFrame(frame.t_ns, frame.frame_id, tuple(dets)), orphans


def _attach_columns(frame: DetectionColumns, kps: KeypointsSet) -> tuple[DetectionColumns, int]:
    """:func:`attach_keypoints` for columns: the keypoints as one :class:`KeypointBlock`
    (from the run's rows, no ``Keypoints`` built), the same values as ``by_index`` gives."""
    rows = _start_rows(frame.keypoints)  # [n + 1, WIDE - KP_XYZ]
    n = len(rows) - 1
    run, missed = kps.run, 0
    won: range | dict[int, int] = range(0)  # detection indices the run sets
    if run is not None:
        index = run.index.tolist()
        lo, m = (index[0], len(index)) if index else (0, 0)
        if lo >= 0 and lo + m <= n and index == list(range(lo, lo + m)):  # the usual
            won = range(lo, lo + m)
            rows[lo : lo + m] = run.rows
        else:  # repeated, out-of-range or unordered indices: each index's last entry
            won = dict(zip(index, range(m), strict=True))
            to = [i for i in won if 0 <= i < n]
            missed += len(won) - len(to)
            rows[to] = run.rows[[won[i] for i in to]]
    for i, kp in kps.walked.items():
        if i in won:
            continue  # the run's entry wins (as in ``by_index``)
        if 0 <= i < n:
            rows[i, _XYZ] = kp.xyz_m.reshape(3 * NUM_KEYPOINTS)
            rows[i, _CONF] = kp.confidence
            rows[i, _FLAG] = KP_DERIVED if kp.derived else KP_OBSERVED
        else:
            missed += 1
    return DetectionColumns(
        frame.t_ns,
        frame.frame_ids,
        frame.vals,
        frame.classes,
        KeypointBlock(rows),
        frame.track_ids,
        frame.labels,
        frame.scores,
    ), missed


def _start_rows(old: list[Keypoints | None] | KeypointBlock) -> FloatArray:
    """[n + 1, WIDE - KP_XYZ] rows of the keypoints a frame already has (a new array)."""
    if isinstance(old, KeypointBlock):
        return old.rows.copy()
    if old.count(None) == len(old):
        return np.zeros((len(old) + 1, WIDE - KP_XYZ))
    return KeypointBlock.of(old).rows
