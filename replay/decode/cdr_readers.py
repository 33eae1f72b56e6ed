"""Direct CDR readers for the hot message types, straight to project values.

Deserialising a 50-object ``DetectedObjects`` into rosbags objects (two
36-element covariance arrays per object …) costs milliseconds; these readers
take only the fields the pipeline uses and skip the rest by offset. They are
used only for ROS 2 CDR channels whose definition equals the project's
(:func:`same_layout`); anything else goes the generic rosbags way. Tests check
both ways give equal values.

A run of objects of one layout (:mod:`replay.decode.cdr`) is read at once: the
readers check every object of the run (its lengths, read through strided numpy
views, and the message length), then take each field of all objects together;
otherwise they walk object by object. An object's classification, shape and layout are
read by :mod:`replay.decode.cdr_objects`; the keypoints reader is in
:mod:`replay.decode.cdr_keypoints`.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import Any, NamedTuple, cast

import numpy as np

from replay.decode.cdr import Fields, header, records, seq_len, walk_or_run
from replay.decode.cdr_keypoints import keypoints_array
from replay.decode.cdr_objects import COV, F32, best_class, dimensions, object_layout
from replay.decode.ground_truth import GtColumns
from replay.decode.objects import DecodeContext, quat_yaw
from replay.msgs import Typestore
from tracking.ingest import DetectionColumns
from tracking.types import AUTOWARE_TO_CLASS, AgentClass, Detection, DetectionFrame

_POSE = struct.Struct("<7d")
_LIN = struct.Struct("<2d")

# Offsets: see :mod:`replay.decode.cdr`.


_Obj = tuple[
    float,
    AgentClass,
    float,
    float,
    float,
    float,
    float,
    float,
    bool,
    float,
    float,
    float,
    int | None,
    int,
]
"""score, class, x, y, z, yaw, vx, vy (object frame), has twist, length, width, height, id,
label."""


def _walk_object(b: memoryview, p: int, ids: dict[bytes, int], tracked: bool) -> tuple[_Obj, int]:
    """The fields of the object at ``p`` and the offset after it (new UUIDs get the next id)."""
    tid = None
    if tracked:
        key = bytes(b[p : p + 16])
        p += 16
        tid = ids.get(key)
        if tid is None:
            tid = ids[key] = len(ids) + 1
    p += -p % 4
    (score,) = F32.unpack_from(b, p)
    cls, label, p = best_class(b, p + 4)
    p += -p % 8
    px, py, pz, qx, qy, qz, qw = _POSE.unpack_from(b, p)
    p += 56 + COV
    if not tracked:
        p += 2  # has_position_covariance, orientation_availability
    p += -p % 8
    vx_o, vy_o = _LIN.unpack_from(b, p)
    p += 16 + 4 * 8 + COV  # rest of twist + covariance
    if tracked:
        # acceleration_with_covariance, orientation_availability, is_stationary
        p += -p % 8 + 6 * 8 + COV + 2
        has_twist = True
    else:
        has_twist = bool(b[p])
        p += 2  # has_twist, has_twist_covariance
    length, width, height, p = dimensions(b, p)
    return (
        score,
        cls,
        px,
        py,
        pz,
        quat_yaw(qx, qy, qz, qw),
        vx_o,
        vy_o,
        has_twist,
        length,
        width,
        height,
        tid,
        label,
    ), p


def _walk_objects(data: bytes, ctx: DecodeContext, tracked: bool) -> tuple[int, str, list[_Obj]]:
    """Stamp, frame and the fields of every object of an autoware objects message."""
    b = memoryview(data)[4:]
    t_ns, frame, p = header(b)
    count, p = seq_len(b, p)
    objs: list[_Obj] = []
    ids = ctx.uuids.ids
    for _ in range(count):
        obj, p = _walk_object(b, p, ids, tracked)
        objs.append(obj)
    return t_ns, frame, objs


class _ObjectRun(NamedTuple):
    """The fields of a run of ``m`` equal objects, all at once."""

    classes: list[AgentClass]
    labels: list[int]  # ObjectLabel values (0 where the class is unknown)
    scores: np.ndarray  # [m] existence probability (0: not set, read as 1)
    pose: np.ndarray  # [m, 7] x, y, z, qx, qy, qz, qw
    dims: np.ndarray  # [m, 3] length, width, height
    uuids: bytes  # m * 16 bytes (tracked objects), else empty


def _object_run(data: bytes, b: memoryview, s: int, m: int, tracked: bool) -> _ObjectRun | None:
    """The ``m`` objects from offset ``s`` of ``b`` (``data`` minus its 4-byte encapsulation
    header) when every one has the layout of the first (checked: its sequence lengths and the
    message length), else None."""
    try:
        lay = object_layout(b, s, tracked)
    except struct.error:  # truncated: the walker raises where it used to
        return None
    if lay is None or s + m * lay.size > len(b):
        return None
    c = lay.classes
    fields: Fields = (
        ("score", "<f4", c - 4),
        ("ncls", "<u4", c),
        ("label", "u1", c + 4),
        ("prob", "<f4", c + 8),
        ("pose", ("<f8", (7,)), lay.pose),
        ("nfoot", "<u4", lay.footprint),
        ("dims", ("<f8", (3,)), lay.dims),
    )
    if tracked:
        fields += (("uuid", ("u1", (16,)), 0),)
    rec = records(data, 4 + s, m, fields, lay.size)
    if rec["ncls"].tolist().count(1) != m or rec["nfoot"].tolist().count(lay.footprint_len) != m:
        return None
    get, unknown = AUTOWARE_TO_CLASS.get, AgentClass.UNKNOWN
    labels, probs = rec["label"].tolist(), rec["prob"].tolist()
    classes = [get(k, unknown) if q >= 0 else unknown for k, q in zip(labels, probs, strict=True)]
    if unknown in classes:
        labels = [k if c is not unknown else 0 for k, c in zip(labels, classes, strict=True)]
    uuids = rec["uuid"].tobytes() if tracked else b""
    scores = rec["score"].astype(np.float64)
    scores[scores == 0.0] = 1.0  # not set (as ``Detection.score``)
    return _ObjectRun(classes, labels, scores, rec["pose"], rec["dims"], uuids)


def _yaws(pose: np.ndarray) -> list[float]:
    """[m] yaw of each [m, 7] pose: :func:`quat_yaw` on the same floats (numpy's arctan2 is
    not math's in the last bit)."""
    return [quat_yaw(qx, qy, qz, qw) for qx, qy, qz, qw in pose[:, 3:].tolist()]


def _objects(data: bytes, ctx: DecodeContext, tracked: bool) -> DetectionFrame:
    t_ns, frame, objs = _walk_objects(data, ctx, tracked)
    dets = []
    for score, cls, px, py, pz, yaw, vx_o, vy_o, has_twist, length, width, height, tid, lab in objs:
        vx = vy = None
        if has_twist:
            c, s = math.cos(yaw), math.sin(yaw)
            vx, vy = c * vx_o - s * vy_o, s * vx_o + c * vy_o  # object -> frame_id
        dets.append(
            Detection(
                t_ns,
                frame,
                px,
                py,
                pz,
                length,
                width,
                height,
                yaw,
                cls,
                float(score) or 1.0,
                vx,
                vy,
                None,
                tid,
                lab,
            )
        )
    return DetectionFrame(t_ns=t_ns, frame_id=frame, detections=tuple(dets))


def _columns(data: bytes, ctx: DecodeContext, tracked: bool) -> DetectionColumns:
    """The objects as the tracker reads them (no ``Detection`` objects; their velocity and
    score, which the tracker does not use, are not computed)."""
    b = memoryview(data)[4:]
    t_ns, frame, p = header(b)
    count, p = seq_len(b, p)
    ids = ctx.uuids.ids
    objs, run = walk_or_run(
        p,
        count,
        lambda s, m: _object_run(data, b, s, m, tracked),
        lambda s: _walk_object(b, s, ids, tracked),
    )
    rows = [(o[2], o[3], o[4], o[5], o[9], o[10], o[11]) for o in objs]
    classes, tids = [o[1] for o in objs], [o[12] for o in objs]
    labels: list[int | None] = [o[13] for o in objs]
    scores = np.array([float(o[0]) or 1.0 for o in objs], dtype=np.float64)  # 0: not set
    if run is None:
        vals = np.array(rows, dtype=np.float64).reshape(len(objs), 7)
    else:
        vals = np.empty((count, 7))  # [M, 7] x, y, z, yaw, l, w, h
        for i, row in enumerate(rows):
            vals[i] = row
        h = len(rows)
        vals[h:, :3] = run.pose[:, :3]
        vals[h:, 3] = _yaws(run.pose)
        vals[h:, 4:] = run.dims
        classes += run.classes
        labels += run.labels
        scores = np.concatenate([scores, run.scores])
        tids += _track_ids(run.uuids, ids) if tracked else [None] * (count - h)
    return DetectionColumns(
        t_ns, [frame] * count, vals, classes, [None] * count, tids, labels, scores
    )


def _track_ids(uuids: bytes, ids: dict[bytes, int]) -> list[int | None]:
    """The id of each 16-byte UUID of ``uuids``, new ones numbered on in order of sight."""
    out: list[int | None] = []
    for i in range(0, len(uuids), 16):
        key = uuids[i : i + 16]
        tid = ids.get(key)
        if tid is None:
            tid = ids[key] = len(ids) + 1
        out.append(tid)
    return out


def detected_objects(data: bytes, ctx: DecodeContext) -> DetectionFrame:
    """CDR ``autoware_perception_msgs/DetectedObjects`` → frame."""
    return _objects(data, ctx, tracked=False)


def tracked_objects(data: bytes, ctx: DecodeContext) -> DetectionFrame:
    """CDR ``autoware_perception_msgs/TrackedObjects`` → frame with track ids."""
    return _objects(data, ctx, tracked=True)


def detected_objects_columns(data: bytes, ctx: DecodeContext) -> DetectionColumns:
    """CDR ``DetectedObjects`` → the tracker's columns (equal to ``DetectionColumns.of`` of
    :func:`detected_objects`)."""
    return _columns(data, ctx, tracked=False)


def tracked_objects_columns(data: bytes, ctx: DecodeContext) -> DetectionColumns:
    """CDR ``TrackedObjects`` → the tracker's columns, with track ids."""
    return _columns(data, ctx, tracked=True)


_GtRow = tuple[bytes, AgentClass, float, float]
"""key, class, x, y."""


def _gt_object(b: memoryview, p: int) -> tuple[_GtRow, int]:
    """The ground-truth object at ``p`` of a ``TrackedObjects`` and the offset after it."""
    key = bytes(b[p : p + 16])
    p += 16
    p += -p % 4
    cls, _, p = best_class(b, p + 4)  # after existence_probability
    p += -p % 8
    px, py = _LIN.unpack_from(b, p)
    p += 56 + COV  # pose, covariance
    p += -p % 8 + 6 * 8 + COV  # twist
    p += -p % 8 + 6 * 8 + COV + 2  # acceleration, orientation_availability, is_stationary
    _, _, _, p = dimensions(b, p)
    return (key, cls, float(px), float(py)), p


def gt_tracked_objects(data: bytes, ctx: DecodeContext) -> GtColumns:
    """CDR ``TrackedObjects`` → ground-truth columns keyed by UUID bytes (equal to
    ``GtColumns.of`` of the generic decoding)."""
    b = memoryview(data)[4:]
    t_ns, frame, p = header(b)
    count, p = seq_len(b, p)
    objs, run = walk_or_run(
        p, count, lambda s, m: _object_run(data, b, s, m, True), lambda s: _gt_object(b, s)
    )
    keys, classes = [o[0] for o in objs], [o[1] for o in objs]
    xy = np.empty((count, 2))  # [n, 2] map
    h = len(objs)
    if h:
        xy[:h] = [(o[2], o[3]) for o in objs]
    if run is not None:
        u = run.uuids
        keys += [u[i : i + 16] for i in range(0, len(u), 16)]
        classes += run.classes
        xy[h:] = run.pose[:, :2]
    return GtColumns(t_ns, frame, keys, classes, xy)


FAST_DECODERS: dict[tuple[str, str], Callable[[bytes, DecodeContext], Any]] = {
    ("detections", "autoware_perception_msgs/msg/DetectedObjects"): detected_objects_columns,
    ("detections", "autoware_perception_msgs/msg/TrackedObjects"): tracked_objects_columns,
    ("ground_truth", "autoware_perception_msgs/msg/TrackedObjects"): gt_tracked_objects,
    ("keypoints", "silm_msgs/msg/KeypointsArray"): keypoints_array,
}
"""(role, ROS 2 type) → direct CDR reader (detections: straight to the tracker's columns)."""


def same_layout(store: Typestore, ref: Typestore, typename: str) -> bool:
    """True when ``typename`` and all it contains have the same fields in both stores."""
    seen: set[str] = set()
    todo = [typename]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        a, b = store.fielddefs.get(name), ref.fielddefs.get(name)
        if a is None or b is None or [(f[0], f[1]) for f in a[1]] != [(f[0], f[1]) for f in b[1]]:
            return False
        for _, desc in a[1]:
            kind, detail = desc[0], cast(Any, desc[1])
            if kind == 2:  # NAME
                todo.append(str(detail))
            elif kind in (3, 4) and detail[0][0] == 2:  # ARRAY/SEQUENCE of messages
                todo.append(str(detail[0][1]))
    return True
