"""Checking detections and moving them into ``map`` (``base_link -> map``).

Every detection that cannot be used is counted in the stats by its first
fault (class, non-finite value, size, frame, ego pose, position bound) and
left out; the rest come back as arrays in ``map``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from tracking.config import TrackerConfig
from tracking.egopose import PoseBuffer, PoseLookup
from tracking.keypoints import transform_keypoints_all
from tracking.stats import TrackerStats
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
        keypoints: [M] keypoints in map, or None.
        source_ids: [M] the source's track ids, or None.
    """

    xy: FloatArray
    z: FloatArray
    yaw: FloatArray
    size: FloatArray
    cls: npt.NDArray[np.int64]
    keypoints: list[Keypoints | None]
    source_ids: list[int | None]

    def __len__(self) -> int:
        return int(self.cls.shape[0])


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
        keypoints: [M] keypoints in the detection's frame, or None.
        track_ids: [M] the source's track ids, or None.
    """

    t_ns: int
    frame_ids: list[str]
    vals: FloatArray
    classes: list[AgentClass]
    keypoints: list[Keypoints | None]
    track_ids: list[int | None]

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
        return cls(frame.t_ns, [d.frame_id for d in dets], vals, [d.agent_class for d in dets],
                   [d.keypoints for d in dets], [d.track_id for d in dets])  # fmt: skip


def ingest(
    frame: DetectionFrame | DetectionColumns, config: TrackerConfig, poses: PoseBuffer,
    stats: TrackerStats,
) -> MapDetections:  # fmt: skip
    """Check the detections of ``frame`` and move them into ``map``."""
    cols = frame if isinstance(frame, DetectionColumns) else DetectionColumns.of(frame)
    classes = set(config.noise)
    if not config.track_unknown:
        classes.discard(AgentClass.UNKNOWN)
    vals = cols.vals  # [M, 7] x, y, z, yaw, l, w, h in the detection's frame
    cls_ok = [_known(c, classes) for c in cols.classes]
    frame_ids = set(cols.frame_ids)
    with np.errstate(invalid="ignore"):
        size_ok = (vals[:, 4:] > 0.0) & (vals[:, 4:] <= config.max_size_m)
    clean = all(cls_ok) and bool(np.isfinite(vals).all()) and bool(size_ok.all())
    if clean and frame_ids <= {config.map_frame}:
        ok = np.ones(len(cols), dtype=bool)  # the common case: nothing to count
        body = np.zeros(len(cols), dtype=bool)
    elif clean and len(frame_ids) == 1 and frame_ids <= set(config.body_frames):
        ok = np.ones(len(cols), dtype=bool)
        body = ok.copy()
    else:
        good_size = np.asarray(size_ok.all(axis=1), dtype=bool)
        ok, body = _check(cols.frame_ids, vals, np.array(cls_ok, dtype=bool), good_size, config,
                          stats)  # fmt: skip
    kps = list(cols.keypoints)
    if body.any():
        ok = _to_map(cols.t_ns, vals, kps, body, ok, config, poses, stats)
    with np.errstate(invalid="ignore"):
        in_bounds = (np.abs(vals[:, :2]) <= config.max_abs_position_m).all(axis=1)
    if not in_bounds.all():
        stats.out_of_bounds_detections += int((ok & ~in_bounds).sum())
        ok &= in_bounds
    keep = np.flatnonzero(ok)
    v = vals[keep]
    return MapDetections(
        xy=v[:, :2].copy(),
        z=v[:, 2].copy(),
        yaw=(v[:, 3] + np.pi) % (2.0 * np.pi) - np.pi,
        size=v[:, 4:].copy(),
        cls=np.array([int(cols.classes[i]) for i in keep], dtype=np.int64),
        keypoints=[kps[i] for i in keep],
        source_ids=[cols.track_ids[i] for i in keep],
    )


def _known(agent_class: object, classes: set[AgentClass]) -> bool:
    try:
        return agent_class in classes
    except TypeError:  # unhashable junk
        return False


def _check(
    frame_ids: list[str],
    vals: FloatArray,
    ok_cls: npt.NDArray[np.bool_],
    good_size: npt.NDArray[np.bool_],
    config: TrackerConfig,
    stats: TrackerStats,
) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """Usable rows and rows in a body frame; each fault counted once, by the first."""
    stats.unknown_class_detections += int((~ok_cls).sum())
    ok = ok_cls.copy()
    finite = np.isfinite(vals).all(axis=1)
    stats.nonfinite_detections += int((ok & ~finite).sum())
    ok &= finite
    stats.bad_size_detections += int((ok & ~good_size).sum())
    ok &= good_size
    in_map = np.array([f == config.map_frame for f in frame_ids], dtype=bool)
    in_body = np.array([f in config.body_frames for f in frame_ids], dtype=bool)
    known = in_map | in_body
    stats.unknown_frame_detections += int((ok & ~known).sum())
    ok &= known
    return ok, ok & in_body


def _to_map(
    t_ns: int,
    vals: FloatArray,
    kps: list[Keypoints | None],
    body: npt.NDArray[np.bool_],
    ok: npt.NDArray[np.bool_],
    config: TrackerConfig,
    poses: PoseBuffer,
    stats: TrackerStats,
) -> npt.NDArray[np.bool_]:
    """Move the ``body`` rows of ``vals`` (and their keypoints) into map, in place."""
    with np.errstate(invalid="ignore"):
        near = np.hypot(vals[:, 0], vals[:, 1]) <= config.max_range_m
    if not near[body].all():
        stats.out_of_bounds_detections += int((body & ~near).sum())
        ok = ok & ~(body & ~near)
        body = body & near
    pose, how = poses.lookup(t_ns)
    if pose is None or how is PoseLookup.MISSING:
        stats.no_pose_frames += 1
        stats.no_pose_detections += int(body.sum())
        return ok & ~body
    if how is PoseLookup.NEAREST:
        stats.nearest_pose_frames += 1
    c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    sel: npt.NDArray[np.bool_] | slice = slice(None) if body.all() else body
    x, y = vals[sel, 0].copy(), vals[sel, 1].copy()
    # base_link -> map: rotate by the ego yaw, translate by the ego position
    vals[sel, 0] = pose.x_m + c * x - s * y
    vals[sel, 1] = pose.y_m + s * x + c * y
    vals[sel, 2] += pose.z_m
    vals[sel, 3] += pose.yaw_rad
    moved = [(i, kp) for i in np.flatnonzero(body).tolist() if (kp := kps[i]) is not None]
    new = transform_keypoints_all([kp for _, kp in moved], pose.x_m, pose.y_m, pose.z_m,
                                  pose.yaw_rad)  # fmt: skip
    for (i, _), kp in zip(moved, new, strict=True):
        kps[i] = kp
    return ok
