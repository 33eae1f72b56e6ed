"""One decoded ``/silm/`` or ground-truth message → the compact records the view reader keeps."""

from __future__ import annotations

from typing import Any

import numpy as np

from replay.decode.ground_truth import GT_DECODERS
from replay.decode.objects import DecodeContext, stamp_ns, yaw_of
from tracking.types import AUTOWARE_TO_CLASS, AgentClass


def uuid_bytes(object_id: Any) -> bytes:
    """A ``unique_identifier_msgs/UUID`` or (ROS 1 silm_msgs) a bare ``uint8[16]`` → bytes."""
    return bytes(bytearray(getattr(object_id, "uuid", object_id)))


def object_records(
    msg: Any,
) -> list[tuple[bytes, int, float, float, float, float, float, float, float]]:
    """TrackedObjects → (uuid, class, x, y, z, yaw, length, width, height) per object."""
    out = []
    for o in msg.objects:
        pose = o.kinematics.pose_with_covariance.pose
        d = o.shape.dimensions
        p = pose.position
        out.append(
            (
                uuid_bytes(o.object_id),
                _class_of(o.classification),
                p.x,
                p.y,
                p.z,
                yaw_of(pose.orientation),
                d.x,
                d.y,
                d.z,
            )
        )
    return out


def prediction_records(msg: Any) -> list[tuple[bytes, int, np.ndarray, np.ndarray, float]]:
    """PredictedObjects → (uuid, class, paths [M, F+1, 3], confidences [M], dt_s) per object."""
    out = []
    for o in msg.objects:
        modes = [p for p in o.kinematics.predicted_paths if len(p.path)]
        if not modes:
            continue
        steps = min(len(p.path) for p in modes)
        paths = np.array(
            [[(q.position.x, q.position.y, q.position.z) for q in p.path[:steps]] for p in modes],
            dtype=np.float64,
        )
        out.append(
            (
                uuid_bytes(o.object_id),
                _class_of(o.classification),
                paths,
                np.array([p.confidence for p in modes], dtype=np.float64),
                stamp_ns(modes[0].time_step) / 1e9,
            )
        )
    return out


class _AnyClass(dict[int, AgentClass]):
    """Class map that takes every integer id (ground truth is used for positions only)."""

    def __contains__(self, key: object) -> bool:
        return True

    def __missing__(self, key: int) -> AgentClass:
        return AgentClass.UNKNOWN


_GT_CONTEXT = DecodeContext(topic="ground truth", class_map=_AnyClass())


def ground_truth_records(
    msgtype: str, msg: Any
) -> list[tuple[bytes, int, float, float, float, float, float, float, float]]:
    """Ground truth (autoware TrackedObjects or vision_msgs Detection3DArray) → object rows."""
    frame = GT_DECODERS[msgtype](msg, _GT_CONTEXT)
    return [
        (o.key, int(o.agent_class), o.x_m, o.y_m, 0.0, 0.0, 0.0, 0.0, 0.0) for o in frame.objects
    ]


def _class_of(classification: Any) -> int:
    """The project class of the most probable autoware classification."""
    if not len(classification):
        return int(AgentClass.UNKNOWN)
    best = max(classification, key=lambda c: c.probability)
    return int(AUTOWARE_TO_CLASS.get(int(best.label), AgentClass.UNKNOWN))
