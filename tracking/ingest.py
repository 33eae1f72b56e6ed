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
from tracking.keypoints import transform_keypoints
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


def ingest(
    frame: DetectionFrame, config: TrackerConfig, poses: PoseBuffer, stats: TrackerStats
) -> MapDetections:
    """Check the detections of ``frame`` and move them into ``map``."""
    dets = frame.detections
    classes = set(config.noise)
    if not config.track_unknown:
        classes.discard(AgentClass.UNKNOWN)
    # [M, 7] x, y, z, yaw, l, w, h in the detection's frame
    vals = np.array(
        [(d.x_m, d.y_m, d.z_m, d.yaw_rad, d.length_m, d.width_m, d.height_m) for d in dets],
        dtype=np.float64,
    ).reshape(len(dets), 7)
    ok_cls = np.array([d.agent_class in classes for d in dets], dtype=bool)
    stats.unknown_class_detections += int((~ok_cls).sum())
    ok = ok_cls.copy()
    finite = np.isfinite(vals).all(axis=1)
    stats.nonfinite_detections += int((ok & ~finite).sum())
    ok &= finite
    with np.errstate(invalid="ignore"):
        good_size = ((vals[:, 4:] > 0.0) & (vals[:, 4:] <= config.max_size_m)).all(axis=1)
    stats.bad_size_detections += int((ok & ~good_size).sum())
    ok &= good_size
    in_map = np.array([d.frame_id == config.map_frame for d in dets], dtype=bool)
    in_body = np.array([d.frame_id in config.body_frames for d in dets], dtype=bool)
    known = in_map | in_body
    stats.unknown_frame_detections += int((ok & ~known).sum())
    ok &= known
    body = ok & in_body
    kps = [d.keypoints for d in dets]
    if body.any():
        ok = _to_map(frame.t_ns, vals, kps, body, ok, config, poses, stats)
    with np.errstate(invalid="ignore"):
        in_bounds = (np.abs(vals[:, :2]) <= config.max_abs_position_m).all(axis=1)
    stats.out_of_bounds_detections += int((ok & ~in_bounds).sum())
    ok &= in_bounds
    keep = np.flatnonzero(ok)
    v = vals[keep]
    return MapDetections(
        xy=v[:, :2].copy(),
        z=v[:, 2].copy(),
        yaw=(v[:, 3] + np.pi) % (2.0 * np.pi) - np.pi,
        size=v[:, 4:].copy(),
        cls=np.array([int(dets[i].agent_class) for i in keep], dtype=np.int64),
        keypoints=[kps[i] for i in keep],
        source_ids=[dets[i].track_id for i in keep],
    )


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
    x, y = vals[body, 0], vals[body, 1]
    # base_link -> map: rotate by the ego yaw, translate by the ego position
    vals[body, 0] = pose.x_m + c * x - s * y
    vals[body, 1] = pose.y_m + s * x + c * y
    vals[body, 2] += pose.z_m
    vals[body, 3] += pose.yaw_rad
    for i in np.flatnonzero(body):
        kp = kps[i]
        if kp is not None:
            kps[i] = transform_keypoints(kp, pose.x_m, pose.y_m, pose.z_m, pose.yaw_rad)
    return ok
