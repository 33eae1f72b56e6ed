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
from replay.decode.objects import DecodeContext, ObjectIds
from replay.msgs import Typestore
from tracking.types import AUTOWARE_TO_CLASS, AgentClass, Detection, DetectionFrame, Keypoints

_U32 = struct.Struct("<I")
_HDR = struct.Struct("<iI")
_F32 = struct.Struct("<f")
_POSE = struct.Struct("<7d")
_V3 = struct.Struct("<3d")
_LIN = struct.Struct("<2d")
_COV = 36 * 8


class _R:
    """Cursor over a CDR payload (offsets relative to the end of the 4-byte header)."""

    __slots__ = ("b", "p")

    def __init__(self, data: bytes) -> None:
        self.b = memoryview(data)[4:]
        self.p = 0

    def al(self, n: int) -> None:
        self.p += -self.p % n

    def u8(self) -> int:
        v = self.b[self.p]
        self.p += 1
        return v

    def u32(self) -> int:
        self.p += -self.p % 4
        (v,) = _U32.unpack_from(self.b, self.p)
        self.p += 4
        return int(v)

    def f32(self) -> float:
        self.p += -self.p % 4
        (v,) = _F32.unpack_from(self.b, self.p)
        self.p += 4
        return float(v)

    def unpack8(self, st: struct.Struct) -> tuple[Any, ...]:
        self.p += -self.p % 8
        v = st.unpack_from(self.b, self.p)
        self.p += st.size
        return v

    def string(self) -> str:
        n = self.u32()
        s = bytes(self.b[self.p : self.p + max(n - 1, 0)]).decode()
        self.p += n
        return s

    def header(self) -> tuple[int, str]:
        self.al(4)
        sec, nsec = _HDR.unpack_from(self.b, self.p)
        self.p += 8
        return int(sec) * 1_000_000_000 + int(nsec), self.string()

    def skip8(self, n: int) -> None:
        self.p += -self.p % 8 + n


def _yaw(qx: float, qy: float, qz: float, qw: float) -> float:
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def _classes(r: _R) -> AgentClass:
    best, best_p = 0, -1.0
    for _ in range(r.u32()):
        label = r.u8()
        prob = r.f32()
        if prob > best_p:
            best, best_p = label, prob
    return AUTOWARE_TO_CLASS.get(best, AgentClass.UNKNOWN) if best_p >= 0 else AgentClass.UNKNOWN


def _shape(r: _R) -> tuple[float, float, float]:
    r.u8()  # type
    n = r.u32()
    r.p += 12 * n  # footprint Point32s (4-aligned already)
    x, y, z = r.unpack8(_V3)
    return float(x), float(y), float(z)


def _objects(data: bytes, ctx: DecodeContext, tracked: bool) -> DetectionFrame:
    r = _R(data)
    t_ns, frame = r.header()
    dets = []
    for _ in range(r.u32()):
        tid = None
        if tracked:
            key = bytes(r.b[r.p : r.p + 16])
            r.p += 16
            tid = _uuid_id(ctx.uuids, key)
        score = r.f32()
        cls = _classes(r)
        px, py, pz, qx, qy, qz, qw = r.unpack8(_POSE)
        r.p += _COV
        if not tracked:
            r.u8()  # has_position_covariance
        r.u8()  # orientation_availability
        vx_o, vy_o = r.unpack8(_LIN)
        r.p += 4 * 8 + _COV  # rest of twist + covariance
        if tracked:
            r.skip8(6 * 8 + _COV)  # acceleration_with_covariance
            r.u8()  # is_stationary
            has_twist = True
        else:
            has_twist = bool(r.u8())
            r.u8()  # has_twist_covariance
        length, width, height = _shape(r)
        yaw = _yaw(qx, qy, qz, qw)
        vx = vy = None
        if has_twist:
            c, s = math.cos(yaw), math.sin(yaw)
            vx, vy = c * vx_o - s * vy_o, s * vx_o + c * vy_o  # object -> frame_id
        dets.append(Detection(t_ns, frame, px, py, pz, length, width, height, yaw, cls,
                              score or 1.0, vx, vy, None, tid))  # fmt: skip
    return DetectionFrame(t_ns=t_ns, frame_id=frame, detections=tuple(dets))


def _uuid_id(ids: ObjectIds, key: bytes) -> int:
    if key not in ids.ids:
        ids.ids[key] = len(ids.ids) + 1
    return ids.ids[key]


def detected_objects(data: bytes, ctx: DecodeContext) -> DetectionFrame:
    """CDR ``autoware_perception_msgs/DetectedObjects`` → frame."""
    return _objects(data, ctx, tracked=False)


def tracked_objects(data: bytes, ctx: DecodeContext) -> DetectionFrame:
    """CDR ``autoware_perception_msgs/TrackedObjects`` → frame with track ids."""
    return _objects(data, ctx, tracked=True)


def gt_tracked_objects(data: bytes, ctx: DecodeContext) -> GtFrame:
    """CDR ``TrackedObjects`` → ground truth keyed by UUID bytes."""
    r = _R(data)
    t_ns, frame = r.header()
    objs = []
    for _ in range(r.u32()):
        key = bytes(r.b[r.p : r.p + 16])
        r.p += 16
        r.f32()
        cls = _classes(r)
        px, py, *_ = r.unpack8(_POSE)
        r.p += _COV
        r.u8()
        r.skip8(6 * 8 + _COV)  # twist
        r.skip8(6 * 8 + _COV)  # acceleration
        r.u8()
        _shape(r)
        objs.append(GtObject(key, cls, float(px), float(py)))
    return GtFrame(t_ns, frame, tuple(objs))


def keypoints_array(data: bytes, ctx: DecodeContext) -> KeypointsSet:
    """CDR ``silm_msgs/KeypointsArray`` → keypoints by detection index."""
    r = _R(data)
    t_ns, frame = r.header()
    topic = r.string()
    out: dict[int, Keypoints] = {}
    for _ in range(r.u32()):
        index = r.u32()
        r.u8()  # category
        n = r.u32()
        r.al(8)
        xyz = np.frombuffer(r.b, "<f8", 3 * n, r.p).reshape(n, 3)
        r.p += 24 * n
        m = r.u32()
        conf = np.frombuffer(r.b, "<f4", m, r.p)
        r.p += 4 * m
        derived = bool(r.u8())
        if n == 9 and m == 9:
            out[index] = Keypoints(xyz_m=xyz, confidence=conf, derived=derived)
    return KeypointsSet(t_ns, frame, topic, out)


FAST_DECODERS: dict[tuple[str, str], Callable[[bytes, DecodeContext], Any]] = {
    ("detections", "autoware_perception_msgs/msg/DetectedObjects"): detected_objects,
    ("detections", "autoware_perception_msgs/msg/TrackedObjects"): tracked_objects,
    ("ground_truth", "autoware_perception_msgs/msg/TrackedObjects"): gt_tracked_objects,
    ("keypoints", "silm_msgs/msg/KeypointsArray"): keypoints_array,
}
"""(role, ROS 2 type) → direct CDR reader."""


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
