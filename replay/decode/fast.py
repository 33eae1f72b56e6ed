"""Direct CDR readers for the hot message types, straight to project values.

Deserialising a 50-object ``DetectedObjects`` into rosbags objects (two
36-element covariance arrays per object …) costs milliseconds; these readers
take only the fields the pipeline uses and skip the rest by offset. They are
used only for ROS 2 CDR channels whose definition equals the project's
(:func:`same_layout`); anything else goes the generic rosbags way. Tests check
both ways give equal values.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import Any, cast

import numpy as np

from replay.decode.ground_truth import GtFrame, GtObject
from replay.decode.keypoints import KeypointsSet
from replay.decode.objects import DecodeContext
from replay.msgs import Typestore
from tracking.ingest import DetectionColumns
from tracking.keypoints import frozen_keypoints
from tracking.types import (
    AUTOWARE_TO_CLASS,
    NUM_KEYPOINTS,
    AgentClass,
    Detection,
    DetectionFrame,
    Keypoints,
)

_U32 = struct.Struct("<I")
_HDR = struct.Struct("<iII")  # stamp sec, nanosec, frame_id length
_F32 = struct.Struct("<f")
_POSE = struct.Struct("<7d")
_V3 = struct.Struct("<3d")
_LIN = struct.Struct("<2d")
_COV = 36 * 8
_KP_HEAD = struct.Struct("<IB3xI")  # detection_index, category, (pad), points length
_ONE_CLASS = struct.Struct("<IB3xf")  # sequence length, then its first (label, probability)

# Offsets below are relative to the end of the 4-byte CDR encapsulation header; each
# reader walks one message with a local offset ``p`` (no per-field method calls) and
# aligns a primitive to its size with ``p += -p % n``.


def _header(b: memoryview) -> tuple[int, str, int]:
    """``std_msgs/Header`` at offset 0: (stamp ns, frame_id, offset after it)."""
    sec, nsec, n = _HDR.unpack_from(b, 0)
    frame = bytes(b[12 : 12 + max(n - 1, 0)]).decode()
    return int(sec) * 1_000_000_000 + int(nsec), frame, 12 + n


def _seq_len(b: memoryview, p: int) -> tuple[int, int]:
    """A CDR sequence/string length at ``p`` (4-aligned first): (length, offset after it)."""
    p += -p % 4
    (n,) = _U32.unpack_from(b, p)
    return n, p + 4


def _string(b: memoryview, p: int) -> tuple[str, int]:
    n, p = _seq_len(b, p)
    return bytes(b[p : p + max(n - 1, 0)]).decode(), p + n


def _yaw(qx: float, qy: float, qz: float, qw: float) -> float:
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def _best_class(b: memoryview, p: int) -> tuple[AgentClass, int]:
    """Most probable class of the classification sequence at ``p`` (4-aligned); offset after."""
    n, label, prob = _ONE_CLASS.unpack_from(b, p)  # the common case: one entry
    if n == 1:
        cls = AUTOWARE_TO_CLASS.get(label, AgentClass.UNKNOWN) if prob >= 0 else AgentClass.UNKNOWN
        return cls, p + 12
    p += 4
    best, best_p = 0, -1.0
    for _ in range(n):
        label = b[p]
        p += 4  # u8 label, then the f32 probability, 4-aligned
        (prob,) = _F32.unpack_from(b, p)
        p += 4
        if prob > best_p:
            best, best_p = label, prob
    cls = AUTOWARE_TO_CLASS.get(best, AgentClass.UNKNOWN) if best_p >= 0 else AgentClass.UNKNOWN
    return cls, p


def _dimensions(b: memoryview, p: int) -> tuple[float, float, float, int]:
    """``Shape`` at ``p``: the (x, y, z) of its dimensions and the offset after it."""
    p += 1  # type
    p += -p % 4
    (n,) = _U32.unpack_from(b, p)
    p += 4 + 12 * n  # footprint Point32s
    p += -p % 8
    x, y, z = _V3.unpack_from(b, p)
    return float(x), float(y), float(z), p + 24


_Obj = tuple[float, AgentClass, float, float, float, float, float, float, bool, float, float,
             float, int | None]
"""score, class, x, y, z, yaw, vx, vy (object frame), has twist, length, width, height, id."""


def _walk_objects(data: bytes, ctx: DecodeContext, tracked: bool) -> tuple[int, str, list[_Obj]]:
    """Stamp, frame and the fields of every object of an autoware objects message."""
    b = memoryview(data)[4:]
    t_ns, frame, p = _header(b)
    count, p = _seq_len(b, p)
    objs: list[_Obj] = []
    ids = ctx.uuids.ids
    for _ in range(count):
        tid = None
        if tracked:
            key = bytes(b[p : p + 16])
            p += 16
            tid = ids.get(key)
            if tid is None:
                tid = ids[key] = len(ids) + 1
        p += -p % 4
        (score,) = _F32.unpack_from(b, p)
        cls, p = _best_class(b, p + 4)
        p += -p % 8
        px, py, pz, qx, qy, qz, qw = _POSE.unpack_from(b, p)
        p += 56 + _COV
        p += 1 if tracked else 2  # (has_position_covariance), orientation_availability
        p += -p % 8
        vx_o, vy_o = _LIN.unpack_from(b, p)
        p += 16 + 4 * 8 + _COV  # rest of twist + covariance
        if tracked:
            p += -p % 8 + 6 * 8 + _COV + 1  # acceleration_with_covariance, is_stationary
            has_twist = True
        else:
            has_twist = bool(b[p])
            p += 2  # has_twist, has_twist_covariance
        length, width, height, p = _dimensions(b, p)
        objs.append((score, cls, px, py, pz, _yaw(qx, qy, qz, qw), vx_o, vy_o, has_twist, length,
                     width, height, tid))  # fmt: skip
    return t_ns, frame, objs


def _objects(data: bytes, ctx: DecodeContext, tracked: bool) -> DetectionFrame:
    t_ns, frame, objs = _walk_objects(data, ctx, tracked)
    dets = []
    for score, cls, px, py, pz, yaw, vx_o, vy_o, has_twist, length, width, height, tid in objs:
        vx = vy = None
        if has_twist:
            c, s = math.cos(yaw), math.sin(yaw)
            vx, vy = c * vx_o - s * vy_o, s * vx_o + c * vy_o  # object -> frame_id
        dets.append(Detection(t_ns, frame, px, py, pz, length, width, height, yaw, cls,
                              float(score) or 1.0, vx, vy, None, tid))  # fmt: skip
    return DetectionFrame(t_ns=t_ns, frame_id=frame, detections=tuple(dets))


def _columns(data: bytes, ctx: DecodeContext, tracked: bool) -> DetectionColumns:
    """The objects as the tracker reads them (no ``Detection`` objects; their velocity and
    score, which the tracker does not use, are not computed)."""
    t_ns, frame, objs = _walk_objects(data, ctx, tracked)
    vals = np.array([(o[2], o[3], o[4], o[5], o[9], o[10], o[11]) for o in objs],
                    dtype=np.float64).reshape(len(objs), 7)  # fmt: skip
    return DetectionColumns(t_ns, [frame] * len(objs), vals, [o[1] for o in objs],
                            [None] * len(objs), [o[12] for o in objs])  # fmt: skip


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


def gt_tracked_objects(data: bytes, ctx: DecodeContext) -> GtFrame:
    """CDR ``TrackedObjects`` → ground truth keyed by UUID bytes."""
    b = memoryview(data)[4:]
    t_ns, frame, p = _header(b)
    count, p = _seq_len(b, p)
    objs = []
    for _ in range(count):
        key = bytes(b[p : p + 16])
        p += 16
        p += -p % 4
        cls, p = _best_class(b, p + 4)  # after existence_probability
        p += -p % 8
        px, py = _LIN.unpack_from(b, p)
        p += 56 + _COV + 1  # pose, covariance, orientation_availability
        p += -p % 8 + 6 * 8 + _COV  # twist
        p += -p % 8 + 6 * 8 + _COV + 1  # acceleration, is_stationary
        _, _, _, p = _dimensions(b, p)
        objs.append(GtObject(key, cls, float(px), float(py)))
    return GtFrame(t_ns, frame, tuple(objs))


def keypoints_array(data: bytes, ctx: DecodeContext) -> KeypointsSet:
    """CDR ``silm_msgs/KeypointsArray`` → keypoints by detection index."""
    b = memoryview(data)[4:]
    t_ns, frame, p = _header(b)
    topic, p = _string(b, p)
    count, p = _seq_len(b, p)
    out: dict[int, Keypoints] = {}
    for _ in range(count):
        p += -p % 4
        index, _, n = _KP_HEAD.unpack_from(b, p)
        p += 12
        p += -p % 8
        xyz = np.frombuffer(b, "<f8", 3 * n, p)
        p += 24 * n
        p += -p % 4
        (m,) = _U32.unpack_from(b, p)
        p += 4
        conf = np.frombuffer(b, "<f4", m, p)
        p += 4 * m
        derived = bool(b[p])
        p += 1
        if n == NUM_KEYPOINTS and m == NUM_KEYPOINTS:  # copies: the message buffer is not kept
            pts, cf = xyz.reshape(n, 3).astype(np.float64), conf.astype(np.float64)
            pts.setflags(write=False)
            cf.setflags(write=False)
            out[index] = frozen_keypoints(pts, cf, derived)
    return KeypointsSet(t_ns, frame, topic, out)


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
