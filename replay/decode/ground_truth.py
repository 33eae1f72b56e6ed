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
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from replay.decode.objects import (
    AUTOWARE_TO_CLASS,
    DecodeContext,
    _autoware_class,
    _hyp,
    _vision_class,
    stamp_ns,
)
from tracking.types import AgentClass

__all__ = ["AUTOWARE_TO_CLASS", "GT_DECODERS", "GtColumns", "GtFrame", "GtObject"]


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


class GtColumns(NamedTuple):
    """All ground-truth objects of one message as columns (no per-object values)."""

    t_ns: int
    frame_id: str
    keys: list[bytes]  # [n] object keys, in message order (a key may repeat)
    classes: list[AgentClass]  # [n]
    xy: npt.NDArray[np.float64]  # [n, 2] position in frame_id (m)

    @classmethod
    def of(cls, frame: GtFrame) -> GtColumns:
        """The columns of a frame of objects."""
        objs = frame.objects
        xy = np.array([(o.x_m, o.y_m) for o in objs], dtype=np.float64).reshape(-1, 2)
        return cls(
            frame.t_ns, frame.frame_id, [o.key for o in objs], [o.agent_class for o in objs], xy
        )


def gt_tracked_objects(msg: Any, ctx: DecodeContext) -> GtFrame:
    """autoware ``TrackedObjects`` → ground truth keyed by UUID bytes."""
    objs = tuple(
        GtObject(
            bytes(bytearray(o.object_id.uuid)),
            _autoware_class(o.classification)[0],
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
        cls = _vision_class(_hyp(d.results[0])[0], ctx)[0] if len(d.results) else AgentClass.UNKNOWN
        p = d.bbox.center.position
        objs.append(GtObject(str(ident).encode(), cls, p.x, p.y))
    return GtFrame(stamp_ns(msg.header.stamp), msg.header.frame_id, tuple(objs))


GT_DECODERS: dict[str, Callable[[Any, DecodeContext], GtFrame]] = {
    "autoware_perception_msgs/msg/TrackedObjects": gt_tracked_objects,
    "autoware_auto_perception_msgs/msg/TrackedObjects": gt_tracked_objects,
    "vision_msgs/msg/Detection3DArray": gt_detection3d_array,
}
"""Ground-truth message type → decoder."""
