"""Perception messages → :class:`tracking.types.DetectionFrame`, one small function a type.

Supported (ROS 2 names; ROS 1 and legacy ``autoware_auto_perception_msgs``
spell the same fields):

* ``autoware_perception_msgs/msg/DetectedObjects`` and ``TrackedObjects``
  (the class is the most probable ``classification`` label; a TrackedObjects
  UUID becomes an integer ``track_id``).
* ``vision_msgs/msg/Detection3DArray``: ROS 2 string ``class_id`` or ROS 1
  integer ``id`` (through a class map).

Autoware object twists are in the object's own frame (x forward); they are
rotated into the message frame here.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from replay import ReplayError
from tracking.types import (
    AUTOWARE_TO_CLASS,
    CLASS_TO_AUTOWARE,
    VISION_MSGS_TO_CLASS,
    VISION_MSGS_TO_LABEL,
    AgentClass,
    Detection,
    DetectionFrame,
)


class UnknownClassError(ReplayError):
    """A detection's class id is not in the class map (fatal: the user must say what it is)."""


def stamp_ns(stamp: Any) -> int:
    """``builtin_interfaces/Time`` (or ROS 1 ``time``) → integer ns.

    Raises:
        ValueError: ``nanosec`` is not below 1e9 (no valid stamp).
    """
    nanosec = int(stamp.nanosec)
    if not 0 <= nanosec < 1_000_000_000:
        raise ValueError(f"stamp nanosec {nanosec} is not below 1e9")
    return int(stamp.sec) * 1_000_000_000 + nanosec


QUAT_NORM_TOLERANCE = 0.01
"""A quaternion whose squared norm is further than this from 1 is no rotation (tf2 refuses
such a transform the same way); the all-zero quaternion is taken as "no orientation"."""


def quat_yaw(qx: float, qy: float, qz: float, qw: float) -> float:
    """Heading (rad, about z) of a quaternion; NaN for one that is not a rotation (a garbled
    value, say), so that what uses it is counted as a non-finite input and skipped."""
    n2 = qx * qx + qy * qy + qz * qz + qw * qw
    if abs(n2 - 1.0) > QUAT_NORM_TOLERANCE and n2 != 0.0:
        return math.nan
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def yaw_of(q: Any) -> float:
    """Heading (rad, about z) of a quaternion message (NaN: not a rotation, see
    :func:`quat_yaw`)."""
    return quat_yaw(q.x, q.y, q.z, q.w)


@dataclass
class ObjectIds:
    """Stable small integers for UUIDs (TrackedObjects ``object_id``), in order of first sight."""

    ids: dict[bytes, int] = field(default_factory=dict)

    def of(self, uuid: Any) -> int:
        key = bytes(bytearray(uuid.uuid))
        if key not in self.ids:
            self.ids[key] = len(self.ids) + 1
        return self.ids[key]


@dataclass(frozen=True)
class DecodeContext:
    """What a decoder needs besides the message.

    Attributes:
        topic: Topic name (for messages).
        class_map: Integer class id → class (ROS 1 vision_msgs, numeric strings).
        uuids: UUID → integer id table shared over the log.
        labels: Integer class id → fine ``ObjectLabel`` value (``tracking.class_labels`` of
            the class map: ``2=truck`` a TRUCK); an id not in it gets its class's.
    """

    topic: str
    class_map: dict[int, AgentClass] = field(default_factory=dict)
    uuids: ObjectIds = field(default_factory=ObjectIds)
    labels: Mapping[int, int] = field(default_factory=dict)


def _autoware_class(classification: Any) -> tuple[AgentClass, int]:
    """(class, label) of the most probable entry (an unknown label: UNKNOWN, 0)."""
    if not len(classification):
        return AgentClass.UNKNOWN, 0
    best = max(classification, key=lambda c: c.probability)
    cls = AUTOWARE_TO_CLASS.get(int(best.label), AgentClass.UNKNOWN)
    return cls, int(best.label) if cls is not AgentClass.UNKNOWN else 0


def _autoware_objects(msg: Any, ctx: DecodeContext, tracked: bool) -> DetectionFrame:
    t_ns = stamp_ns(msg.header.stamp)
    frame = msg.header.frame_id
    dets = []
    for obj in msg.objects:
        kin = obj.kinematics
        pose = kin.pose_with_covariance.pose
        yaw = yaw_of(pose.orientation)
        has_twist = bool(getattr(kin, "has_twist", True))
        vx = vy = None
        if has_twist:
            lin = kin.twist_with_covariance.twist.linear
            c, s = math.cos(yaw), math.sin(yaw)
            vx, vy = c * lin.x - s * lin.y, s * lin.x + c * lin.y  # object -> frame_id
        length, width, height = _shape_lwh(obj.shape)
        cls, label = _autoware_class(obj.classification)
        dets.append(
            Detection(
                t_ns=t_ns,
                frame_id=frame,
                x_m=pose.position.x,
                y_m=pose.position.y,
                z_m=pose.position.z,
                length_m=length,
                width_m=width,
                height_m=height,
                yaw_rad=yaw,
                agent_class=cls,
                score=float(obj.existence_probability) or 1.0,
                vx_mps=vx,
                vy_mps=vy,
                track_id=ctx.uuids.of(obj.object_id) if tracked else None,
                label=label,
            )
        )
    return DetectionFrame(t_ns=t_ns, frame_id=frame, detections=tuple(dets))


def _shape_lwh(shape: Any) -> tuple[float, float, float]:
    dim = getattr(shape, "dimensions", None)
    if dim is not None:
        return float(dim.x), float(dim.y), float(dim.z)
    # Older autoware_auto Shape: a footprint polygon (object frame) and a height.
    poly: Any = getattr(shape, "footprint", None) or getattr(shape, "polygon", None)
    pts = list(poly.points) if poly is not None else []
    if not pts:
        return 0.0, 0.0, float(getattr(shape, "height", 0.0))
    xs, ys = [p.x for p in pts], [p.y for p in pts]
    return max(xs) - min(xs), max(ys) - min(ys), float(getattr(shape, "height", 0.0))


def detected_objects(msg: Any, ctx: DecodeContext) -> DetectionFrame:
    """autoware ``DetectedObjects`` → frame (no track ids)."""
    return _autoware_objects(msg, ctx, tracked=False)


def tracked_objects(msg: Any, ctx: DecodeContext) -> DetectionFrame:
    """autoware ``TrackedObjects`` → frame with ``track_id`` from the UUIDs."""
    return _autoware_objects(msg, ctx, tracked=True)


def _vision_class(hyp_id: Any, ctx: DecodeContext) -> tuple[AgentClass, int]:
    """(class, fine label) of a class id: a known name, or an integer through the class map."""
    if isinstance(hyp_id, str):
        name = hyp_id.strip().lower()
        cls = VISION_MSGS_TO_CLASS.get(name)
        if cls is not None:
            return cls, int(VISION_MSGS_TO_LABEL[name])
        if hyp_id.strip().lstrip("-").isdigit():
            hyp_id = int(hyp_id)
        else:
            known = ", ".join(sorted(VISION_MSGS_TO_CLASS))
            raise UnknownClassError(
                f"{ctx.topic}: unknown class id {hyp_id!r} (known names: {known})"
            )
    if int(hyp_id) in ctx.class_map:
        cls = ctx.class_map[int(hyp_id)]
        return cls, int(ctx.labels.get(int(hyp_id), CLASS_TO_AUTOWARE[cls]))
    mapped = ",".join(f"{k}={v.name.lower()}" for k, v in sorted(ctx.class_map.items()))
    hint = f"--class-map is {mapped}" if mapped else "pass --class-map, e.g. 1=car,2=pedestrian"
    raise UnknownClassError(f"{ctx.topic}: integer class id {int(hyp_id)} is not mapped ({hint})")


def detection3d_array(msg: Any, ctx: DecodeContext) -> DetectionFrame:
    """vision_msgs ``Detection3DArray`` (ROS 2 string ids or ROS 1 integer ids) → frame."""
    t_ns = stamp_ns(msg.header.stamp)
    frame = msg.header.frame_id
    dets = []
    for d in msg.detections:
        if len(d.results):
            best = max(d.results, key=lambda r: _hyp(r)[1])
            cls, label = _vision_class(_hyp(best)[0], ctx)
            score = float(_hyp(best)[1])
        else:
            cls, label, score = AgentClass.UNKNOWN, 0, 1.0
        c = d.bbox.center
        sz = d.bbox.size
        dets.append(
            Detection(
                t_ns=t_ns,
                frame_id=frame,
                x_m=c.position.x,
                y_m=c.position.y,
                z_m=c.position.z,
                length_m=sz.x,
                width_m=sz.y,
                height_m=sz.z,
                yaw_rad=yaw_of(c.orientation),
                agent_class=cls,
                score=score,
                label=label,
            )
        )
    return DetectionFrame(t_ns=t_ns, frame_id=frame, detections=tuple(dets))


def _hyp(result: Any) -> tuple[Any, float]:
    """(class id, score) of an ObjectHypothesisWithPose, ROS 2 or ROS 1 layout."""
    hyp = getattr(result, "hypothesis", None)
    if hyp is not None:
        return hyp.class_id, float(hyp.score)
    return int(result.id), float(result.score)


DetectionDecoder = Callable[[Any, DecodeContext], DetectionFrame]

DETECTION_DECODERS: dict[str, DetectionDecoder] = {
    "autoware_perception_msgs/msg/DetectedObjects": detected_objects,
    "autoware_perception_msgs/msg/TrackedObjects": tracked_objects,
    "autoware_auto_perception_msgs/msg/DetectedObjects": detected_objects,
    "autoware_auto_perception_msgs/msg/TrackedObjects": tracked_objects,
    "vision_msgs/msg/Detection3DArray": detection3d_array,
}
"""Detection message type → decoder (the types ``run`` accepts as detections)."""
