"""Checking detections and moving them into ``map`` (``base_link -> map``).

Every detection that cannot be used is counted in the stats by its first
fault (class, non-finite value, size, frame, ego pose, position bound) and
left out; the rest come back as arrays in ``map``. The columns read and given back are
:mod:`tracking.detection_columns`'s.
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
import numpy.typing as npt

from tracking.config import TrackerConfig
from tracking.detection_columns import (
    DetectionColumns,
    KeypointBlock,
    MapDetections,
    _keypoint_rows,
)
from tracking.egopose import PoseBuffer, PoseLookup
from tracking.stats import TrackerStats
from tracking.store import KP_CONF, KP_FLAG, KP_NONE, KP_XYZ
from tracking.types import NUM_KEYPOINTS, AgentClass, DetectionFrame, FloatArray

__all__ = [  # the column types re-exported (their home: tracking.detection_columns)
    "KP_REACH_M",
    "DetectionColumns",
    "KeypointBlock",
    "MapDetections",
    "ingest",
]


def ingest(
    frame: DetectionFrame | DetectionColumns,
    config: TrackerConfig,
    poses: PoseBuffer,
    stats: TrackerStats,
) -> MapDetections:
    """Check the detections of ``frame`` and move them into ``map``."""
    cols = frame if isinstance(frame, DetectionColumns) else DetectionColumns.of(frame)
    vals = cols.vals  # [M, 7] x, y, z, yaw, l, w, h in the detection's frame
    m = len(cols)
    finite = np.count_nonzero(np.isfinite(vals)) == vals.size
    all_known, ok, body = _usable(cols, finite, config, stats)
    if config.min_score > 0.0 and cols.scores is not None:
        low = ok & (cols.scores < config.min_score)  # [M] (a NaN score is not below)
        n_low = int(np.count_nonzero(low))
        if n_low:
            stats.below_score_detections += n_low
            ok, body = ok & ~low, body & ~low
    kp = _keypoint_rows(cols.keypoints, m)  # [M + 1, WIDE - KP_XYZ], changed in place
    if np.count_nonzero(body):
        ok = _to_map(cols.t_ns, vals, kp, body, ok, finite, config, poses, stats)
    with np.errstate(invalid="ignore") if not finite else contextlib.nullcontext():
        in_bounds = np.abs(vals[:, :2]) <= config.max_abs_position_m
    if np.count_nonzero(in_bounds) < 2 * m:
        row_in = np.asarray(in_bounds.all(axis=1), dtype=bool)
        stats.out_of_bounds_detections += int((ok & ~row_in).sum())
        ok &= row_in
    if np.count_nonzero(ok) > config.max_detections_per_frame:
        ok = _cap(ok, cols.scores, config.max_detections_per_frame, stats)
    has_kp = ok & (kp[:-1, KP_FLAG - KP_XYZ] != KP_NONE)
    if np.count_nonzero(has_kp):
        _drop_absurd_keypoints(vals, kp, has_kp, stats)
    every = np.count_nonzero(ok) == m
    keep = ok.nonzero()[0]
    v = vals.copy() if every else vals[keep]  # a copy: the arrays below are views of it
    if all_known:
        cls = np.fromiter(map(int, cols.classes), dtype=np.int64, count=m)
        cls = cls if every else cls[keep]
    else:
        cls = np.array([int(cols.classes[i]) for i in keep.tolist()], dtype=np.int64)
    ids = cols.track_ids
    sc = cols.scores
    score = np.ones(len(keep)) if sc is None else np.asarray(sc if every else sc[keep], dtype=float)
    if sc is not None and np.count_nonzero((score >= 0.0) & (score <= 1.0)) != len(score):
        score = np.where(np.isnan(score), 1.0, np.clip(score, 0.0, 1.0))  # NaN: unscored
    return MapDetections(
        label=_labels(cols.labels, cls, keep, every),
        xy=v[:, :2],
        z=v[:, 2],
        yaw=(v[:, 3] + np.pi) % (2.0 * np.pi) - np.pi,
        size=v[:, 4:],
        cls=cls,
        kp=kp if every else kp[np.append(keep, m)],
        source_ids=list(ids) if every else [ids[i] for i in keep.tolist()],
        score=score,
    )


KP_REACH_M = 50.0
"""A keypoint may lie this far (m, any axis) from its box centre, or a box diagonal if that
is more; one beyond it (or NaN) is a damaged value, not a body point or a wheel."""


def _drop_absurd_keypoints(
    vals: FloatArray, kp: FloatArray, rows_with: npt.NDArray[np.bool_], stats: TrackerStats
) -> None:
    """Clear (in place, to "no keypoints") the keypoints of ``rows_with`` that are NaN or lie
    beyond :data:`KP_REACH_M` of their box; counted in ``stats.bad_keypoint_detections``."""
    rows = rows_with.nonzero()[0]
    pts = kp[rows, : KP_CONF - KP_XYZ].reshape(len(rows), NUM_KEYPOINTS, 3)
    reach = np.maximum(KP_REACH_M, np.hypot(vals[rows, 4], vals[rows, 5]))  # [n]
    with np.errstate(invalid="ignore"):
        off = np.abs(pts - vals[rows, None, :3]).max(axis=(1, 2))  # [n] (NaN stays NaN)
        bad = rows[~(off <= reach)]
    if len(bad):
        kp[bad] = 0.0  # KP_NONE, no points, no confidences
        stats.bad_keypoint_detections += len(bad)


def _cap(
    ok: npt.NDArray[np.bool_], scores: FloatArray | None, cap: int, stats: TrackerStats
) -> npt.NDArray[np.bool_]:
    """[M] ``ok`` with only the ``cap`` highest-scored usable detections left (counted)."""
    rows = ok.nonzero()[0]
    if scores is None:
        kept = rows[:cap]
    else:  # NaN scores (unscored) rank as 1; a stable sort keeps ties in message order
        s = np.nan_to_num(np.asarray(scores, dtype=float)[rows], nan=1.0)
        kept = rows[np.argsort(-s, kind="stable")[:cap]]
    out = np.zeros_like(ok)
    out[kept] = True
    stats.capped_frames += 1
    stats.capped_detections += len(rows) - len(kept)
    return out


# ObjectLabel value -> its AgentClass value; AgentClass value -> its default ObjectLabel value
_LABEL_CLASS = np.array([0, 1, 1, 1, 1, 3, 3, 2], dtype=np.int64)
_DEFAULT_LABEL = np.array([0, 1, 7, 6], dtype=np.int64)


def _labels(
    labels: list[int | None] | None,
    cls: npt.NDArray[np.int64],
    keep: npt.NDArray[np.intp],
    every: bool,
) -> npt.NDArray[np.int64]:
    """[M'] fine labels of the kept detections (``cls``: their classes, all known)."""
    default = _DEFAULT_LABEL[cls]
    if labels is None:
        return default
    try:
        raw = np.fromiter(labels, dtype=np.int64, count=len(labels))
    except TypeError:  # some None: the class's
        raw = np.array([-1 if v is None else int(v) for v in labels], dtype=np.int64)
    raw = raw if every else raw[keep]
    fits = (raw >= 0) & (raw < len(_LABEL_CLASS))
    fits[fits] = _LABEL_CLASS[raw[fits]] == cls[fits]
    return np.where(fits, raw, default)


def _usable(
    cols: DetectionColumns, finite: bool, config: TrackerConfig, stats: TrackerStats
) -> tuple[bool, npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """(every class known, usable rows, rows in a body frame); faults counted (:func:`_check`)."""
    vals, m = cols.vals, len(cols)
    classes = set(config.noise)
    if not config.track_unknown:
        classes.discard(AgentClass.UNKNOWN)
    frame_ids = set(cols.frame_ids)
    with np.errstate(invalid="ignore") if not finite else contextlib.nullcontext():
        size_ok = (vals[:, 4:] > 0.0) & (vals[:, 4:] <= config.max_size_m)
    all_known = _all_known(cols.classes, classes)
    if all_known and finite and np.count_nonzero(size_ok) == size_ok.size:
        if frame_ids <= {config.map_frame}:  # the common cases: nothing to count
            return True, np.ones(m, dtype=bool), np.zeros(m, dtype=bool)
        if len(frame_ids) == 1 and frame_ids <= set(config.body_frames):
            return True, np.ones(m, dtype=bool), np.ones(m, dtype=bool)
    cls_ok = np.array([_known(c, classes) for c in cols.classes], dtype=bool)
    good_size = np.asarray(size_ok.all(axis=1), dtype=bool)
    ok, body = _check(cols.frame_ids, vals, cls_ok, good_size, config, stats)
    return all_known, ok, body


def _all_known(agent_classes: list[AgentClass], classes: set[AgentClass]) -> bool:
    try:
        return classes.issuperset(agent_classes)
    except TypeError:  # unhashable junk
        return False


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
    kp: FloatArray,
    body: npt.NDArray[np.bool_],
    ok: npt.NDArray[np.bool_],
    finite: bool,
    config: TrackerConfig,
    poses: PoseBuffer,
    stats: TrackerStats,
) -> npt.NDArray[np.bool_]:
    """Move the ``body`` rows of ``vals`` and of the keypoint rows ``kp`` into map, in place.

    ``finite``: every value of ``vals`` is finite (no NaN warning to silence).
    """
    m = len(body)
    with np.errstate(invalid="ignore") if not finite else contextlib.nullcontext():
        near = np.hypot(vals[:, 0], vals[:, 1]) <= config.max_range_m
    n_body = int(np.count_nonzero(body))
    if np.count_nonzero(near & body) < n_body:
        stats.out_of_bounds_detections += int((body & ~near).sum())
        ok = ok & ~(body & ~near)
        body = body & near
        n_body = int(np.count_nonzero(body))
    pose, how = poses.lookup(t_ns)
    if pose is None or how is PoseLookup.MISSING:
        stats.no_pose_frames += 1
        stats.no_pose_detections += n_body
        return ok & ~body
    if how is PoseLookup.NEAREST:
        stats.nearest_pose_frames += 1
    c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    sel: npt.NDArray[np.bool_] | slice = slice(None) if n_body == m else body
    x, y = vals[sel, 0], vals[sel, 1]
    # base_link -> map: rotate by the ego yaw, translate by the ego position
    x_map, y_map = pose.x_m + c * x - s * y, pose.y_m + s * x + c * y
    vals[sel, 0], vals[sel, 1] = x_map, y_map
    vals[sel, 2] += pose.z_m
    vals[sel, 3] += pose.yaw_rad
    # the keypoints too (the numbers of ``transform_keypoints_all``)
    moved = body & (kp[:-1, KP_FLAG - KP_XYZ] != KP_NONE)
    n_moved = np.count_nonzero(moved)
    if n_moved:
        rows: npt.NDArray[np.intp] | slice = slice(0, m) if n_moved == m else moved.nonzero()[0]
        src = kp[rows, : KP_CONF - KP_XYZ].reshape(n_moved, NUM_KEYPOINTS, 3)
        out = np.empty((n_moved, NUM_KEYPOINTS, 3))
        out[..., 0] = pose.x_m + c * src[..., 0] - s * src[..., 1]
        out[..., 1] = pose.y_m + s * src[..., 0] + c * src[..., 1]
        out[..., 2] = pose.z_m + src[..., 2]
        kp[rows, : KP_CONF - KP_XYZ] = out.reshape(n_moved, -1)
    return ok
