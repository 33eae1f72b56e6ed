"""Shared helpers of the dataset adapters: dense track arrays -> windows.

Legend: O objects of a file, S samples (frames) of a file, T history, F future.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from silm.features import (
    F32,
    SceneArrays,
    derived_keypoint_arrays,
    map_to_scene_xy,
    scene_reference,
)
from tracking.types import NUM_KEYPOINTS

MIN_MOVE_M = 0.25  # a step moving less than this keeps the previous heading


def motion_heading(xy: npt.ArrayLike, valid: npt.ArrayLike) -> F32:
    """[N, T] headings from backward displacements within the window (no future used).

    A step whose displacement is under ``MIN_MOVE_M`` (or has no valid
    predecessor) holds the last heading; steps before the first motion take
    the first heading seen; an agent that never moves gets 0.
    """
    p = np.asarray(xy, dtype=np.float64)
    v = np.asarray(valid, dtype=bool)
    n, t = v.shape
    d = np.zeros_like(p)
    d[:, 1:] = p[:, 1:] - p[:, :-1]
    ok = np.zeros((n, t), dtype=bool)
    ok[:, 1:] = v[:, 1:] & v[:, :-1] & (np.linalg.norm(d[:, 1:], axis=-1) >= MIN_MOVE_M)
    raw = np.arctan2(d[..., 1], d[..., 0])
    yaw = np.zeros((n, t))
    for i in range(n):  # T <= 20: a short loop per agent, at data-loading time only
        idx = np.flatnonzero(ok[i])
        if idx.size == 0:
            continue
        last = raw[i, idx[0]]
        for s in range(t):
            if ok[i, s]:
                last = raw[i, s]
            yaw[i, s] = last
    return (yaw * v).astype(np.float32)


def finite_velocity(xy: npt.ArrayLike, valid: npt.ArrayLike, dt_s: float) -> F32:
    """[N, T, 2] backward-difference velocities; a step without predecessor copies the next one."""
    p = np.asarray(xy, dtype=np.float64)
    v = np.asarray(valid, dtype=bool)
    vel = np.zeros_like(p)
    ok = np.zeros(v.shape, dtype=bool)
    ok[:, 1:] = v[:, 1:] & v[:, :-1]
    vel[:, 1:] = (p[:, 1:] - p[:, :-1]) / dt_s
    vel[~ok] = 0.0
    for s in range(v.shape[1] - 2, -1, -1):  # fill from the next step where it had a velocity
        fill = v[:, s] & ~ok[:, s] & ok[:, s + 1]
        vel[fill, s] = vel[fill, s + 1]
        ok[fill, s] = True
    return vel.astype(np.float32)


def window_scene(
    *,
    track_ids: npt.ArrayLike,
    agent_class: npt.ArrayLike,
    hist_xy_map: npt.ArrayLike,
    hist_valid: npt.ArrayLike,
    fut_xy_map: npt.ArrayLike,
    fut_valid: npt.ArrayLike,
    size_m: npt.ArrayLike,
    scored: npt.ArrayLike,
    dt_s: float,
    t_ns: int,
    hist_yaw_map: npt.ArrayLike | None = None,
) -> SceneArrays:
    """A scene (no ego: centroid reference) with derived keypoints.

    Headings: ``hist_yaw_map`` [N, T] (rad, map) where the data has box headings,
    else from motion.
    """
    hv = np.asarray(hist_valid, dtype=bool)
    hxy = np.where(hv[..., None], np.asarray(hist_xy_map, dtype=np.float64), 0.0)
    fv = np.asarray(fut_valid, dtype=bool)
    fxy = np.where(fv[..., None], np.asarray(fut_xy_map, dtype=np.float64), 0.0)
    origin, yaw_ref = scene_reference(hxy[:, -1], hv[:, -1], None)
    xy = map_to_scene_xy(hxy, origin, yaw_ref) * hv[..., None]
    if hist_yaw_map is None:
        yaw = motion_heading(xy, hv)
    else:  # map -> scene: rotate by -yaw_ref, wrapped to [-pi, pi)
        rel = np.asarray(hist_yaw_map, dtype=np.float64) - yaw_ref
        yaw = (((rel + np.pi) % (2 * np.pi) - np.pi) * hv).astype(np.float32)
    cls = np.asarray(agent_class, dtype=np.int64)
    kp = derived_keypoint_arrays(cls, xy, yaw, size_m)
    conf = np.where(hv[..., None], 0.5, 0.0) * np.ones((1, 1, NUM_KEYPOINTS))
    return SceneArrays(
        track_ids=np.asarray(track_ids, dtype=np.int64),
        agent_class=cls,
        xy=xy.astype(np.float32),
        vel=finite_velocity(xy, hv, dt_s),
        yaw=yaw,
        valid=hv,
        kp_xyz=kp * hv[..., None, None],
        kp_conf=conf.astype(np.float32),
        fut_xy=(map_to_scene_xy(fxy, origin, yaw_ref) * fv[..., None]).astype(np.float32),
        fut_valid=fv,
        scored=np.asarray(scored, dtype=bool),
        origin_xy=origin,
        yaw_ref=yaw_ref,
        t_ns=int(t_ns),
    )
