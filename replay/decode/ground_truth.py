"""Ground-truth channel → object positions per stamp (for scoring predictions).

Accepted: autoware ``TrackedObjects`` (object identity = UUID) and
vision_msgs ``Detection3DArray`` (identity = ROS 2 ``Detection3D.id``; Noetic's
``Detection3D`` has no id field, so — as the project's generator writes it —
each detection's own ``header.seq`` carries the object id).
Positions are in the message frame (the generator writes ``map``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from replay.decode.objects import (
    AUTOWARE_TO_CLASS,
    DecodeContext,
    _autoware_class,
    _hyp,
    _vision_class,
    stamp_ns,
)
from tracking.types import AgentClass

__all__ = ["AUTOWARE_TO_CLASS", "GT_DECODERS", "GtFrame", "GtObject"]


@dataclass(frozen=True, slots=True)
class GtObject:
    """One ground-truth object at one stamp."""

    key: bytes
    agent_class: AgentClass
    x_m: float
    y_m: float


@dataclass(frozen=True, slots=True)
class GtFrame:
    """All ground-truth objects of one message."""

    t_ns: int
    frame_id: str
    objects: tuple[GtObject, ...]


def gt_tracked_objects(msg: Any, ctx: DecodeContext) -> GtFrame:
    """autoware ``TrackedObjects`` → ground truth keyed by UUID bytes."""
    objs = tuple(
        GtObject(
            bytes(bytearray(o.object_id.uuid)),
            _autoware_class(o.classification),
            o.kinematics.pose_with_covariance.pose.position.x,
            o.kinematics.pose_with_covariance.pose.position.y,
        )
        for o in msg.objects
    )
    return GtFrame(stamp_ns(msg.header.stamp), msg.header.frame_id, objs)


def gt_detection3d_array(msg: Any, ctx: DecodeContext) -> GtFrame:
    """vision_msgs ``Detection3DArray`` → ground truth keyed by the detection id."""
    objs = []
    for i, d in enumerate(msg.detections):
        ident = getattr(d, "id", None)
        if ident is None:  # ROS 1 Noetic layout: no id field; the id is in header.seq
            ident = str(getattr(d.header, "seq", i))
        cls = _vision_class(_hyp(d.results[0])[0], ctx) if len(d.results) else AgentClass.UNKNOWN
        p = d.bbox.center.position
        objs.append(GtObject(str(ident).encode(), cls, p.x, p.y))
    return GtFrame(stamp_ns(msg.header.stamp), msg.header.frame_id, tuple(objs))


GT_DECODERS: dict[str, Callable[[Any, DecodeContext], GtFrame]] = {
    "autoware_perception_msgs/msg/TrackedObjects": gt_tracked_objects,
    "autoware_auto_perception_msgs/msg/TrackedObjects": gt_tracked_objects,
    "vision_msgs/msg/Detection3DArray": gt_detection3d_array,
}
"""Ground-truth message type → decoder."""
