"""The detections of one frame as columns: as a reader gives them, and as they enter ``map``.

:class:`DetectionColumns` (with its keypoints as a :class:`KeypointBlock`, or one
``Keypoints`` a detection) is what :func:`tracking.ingest.ingest` reads;
:class:`MapDetections` is what it gives back, checked and in ``map``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from tracking import TrackingError
from tracking.store import KP_CONF, KP_DERIVED, KP_FLAG, KP_OBSERVED, KP_XYZ, WIDE
from tracking.types import AgentClass, DetectionFrame, FloatArray, Keypoints


@dataclass(slots=True)
class MapDetections:
    """The usable detections of one frame, in ``map``.

    Attributes:
        xy: [M, 2] position (m).
        z: [M] height of the box centre (m).
        yaw: [M] heading (rad).
        size: [M, 3] length, width, height (m).
        cls: [M] class as an int (``AgentClass`` value).
        label: [M] fine label (``ObjectLabel`` value, one of the class's; the class's
            default where the source gave none or one of another class).
        kp: [M + 1, WIDE - KP_XYZ] keypoints in map, confidences and ``KP_*`` flag of
            each detection (the keypoint columns of a :mod:`tracking.store` wide row),
            then a row of zeros (no keypoints) that ``kp[M]`` gives.
        source_ids: [M] the source's track ids, or None.
        score: [M] score of each detection in [0, 1] (1 where the source gave none).
    """

    xy: FloatArray
    z: FloatArray
    yaw: FloatArray
    size: FloatArray
    cls: npt.NDArray[np.int64]
    label: npt.NDArray[np.int64]
    kp: FloatArray
    source_ids: list[int | None]
    score: FloatArray

    def __len__(self) -> int:
        return int(self.cls.shape[0])

    def take(self, idx: npt.NDArray[np.intp]) -> MapDetections:
        """The detections of rows ``idx`` (the keypoints' zero row stays last)."""
        return MapDetections(
            self.xy[idx],
            self.z[idx],
            self.yaw[idx],
            self.size[idx],
            self.cls[idx],
            self.label[idx],
            self.kp[np.append(idx, len(self))],
            [self.source_ids[i] for i in idx.tolist()],
            self.score[idx],
        )


@dataclass(frozen=True, slots=True)
class KeypointBlock:
    """The keypoints of a frame's M detections as one block, in the detection's frame.

    A reader that has the keypoints of a message as columns builds this instead of one
    ``Keypoints`` per detection; :func:`ingest` takes ``rows`` as its keypoint block.

    Attributes:
        rows: [M + 1, WIDE - KP_XYZ] float64, the keypoint columns of a :mod:`tracking.store`
            wide row for each detection: the 9 points (m) [9, 3] row-major, their 9
            confidences and the ``KP_*`` flag (``KP_NONE`` and zeros where a detection has
            none); then a row of zeros. Owned by the block's one frame: :func:`ingest` moves
            the points into ``map`` in place.
    """

    rows: FloatArray

    @classmethod
    def of(cls, kps: Sequence[Keypoints | None]) -> KeypointBlock:
        """The block of one ``Keypoints`` (or None) per detection."""
        return cls(_keypoint_rows(kps))


@dataclass(slots=True)
class DetectionColumns:
    """The detections of one frame as columns: what :func:`ingest` reads of them.

    A reader that decodes straight to columns skips building ``Detection``
    objects; :meth:`of` turns a ``DetectionFrame`` into the same columns.

    Attributes:
        t_ns: the frame's stamp.
        frame_ids: [M] frame of each detection.
        vals: [M, 7] x, y, z, yaw, length, width, height in that frame (read once by
            :func:`ingest`, which changes it in place).
        classes: [M] class of each detection (``AgentClass``; junk is counted, not raised).
        keypoints: [M] keypoints in the detection's frame, or None; or all of them as one
            :class:`KeypointBlock` (read once by :func:`ingest`, which changes it in place).
        track_ids: [M] the source's track ids, or None.
        labels: [M] fine label of each detection (``ObjectLabel`` value, or None: the
            class's), or None for all.
        scores: [M] score of each detection (detector confidence or existence
            probability, in [0, 1]), or None: 1 for all.
    """

    t_ns: int
    frame_ids: list[str]
    vals: FloatArray
    classes: list[AgentClass]
    keypoints: list[Keypoints | None] | KeypointBlock
    track_ids: list[int | None]
    labels: list[int | None] | None = None
    scores: FloatArray | None = None

    def __len__(self) -> int:
        return len(self.classes)

    @classmethod
    def of(cls, frame: DetectionFrame) -> DetectionColumns:
        """The columns of a frame's ``Detection`` objects."""
        dets = frame.detections
        vals = np.array(
            [(d.x_m, d.y_m, d.z_m, d.yaw_rad, d.length_m, d.width_m, d.height_m) for d in dets],
            dtype=np.float64,
        ).reshape(len(dets), 7)
        labels = [d.label for d in dets]
        scores = np.fromiter((d.score for d in dets), dtype=np.float64, count=len(dets))
        return cls(
            frame.t_ns,
            [d.frame_id for d in dets],
            vals,
            [d.agent_class for d in dets],
            [d.keypoints for d in dets],
            [d.track_id for d in dets],
            labels if labels.count(None) < len(labels) else None,
            scores,
        )


def _keypoint_rows(kps: Sequence[Keypoints | None] | KeypointBlock, m: int = -1) -> FloatArray:
    """[M + 1, WIDE - KP_XYZ] keypoint columns (:mod:`tracking.store`) of ``kps``, then zeros.

    A block's own rows (checked: [m + 1, WIDE - KP_XYZ] float64 when ``m`` >= 0).
    """
    if isinstance(kps, KeypointBlock):
        block = kps.rows
        if m >= 0 and (block.shape != (m + 1, WIDE - KP_XYZ) or block.dtype != np.float64):
            raise TrackingError(f"keypoint block {block.dtype} {block.shape} for {m} detections")
        return block
    n = len(kps)
    out = np.zeros((n + 1, WIDE - KP_XYZ))
    got = [kp for kp in kps if kp is not None]
    if not got:
        return out
    k = len(got)
    rows: slice | list[int] = (
        slice(0, n) if k == n else [i for i, kp in enumerate(kps) if kp is not None]
    )
    out[rows, : KP_CONF - KP_XYZ] = np.concatenate([kp.xyz_m for kp in got]).reshape(k, -1)
    out[rows, KP_CONF - KP_XYZ : KP_FLAG - KP_XYZ] = np.concatenate(
        [kp.confidence for kp in got]
    ).reshape(k, -1)
    out[rows, KP_FLAG - KP_XYZ] = [KP_DERIVED if kp.derived else KP_OBSERVED for kp in got]
    return out
