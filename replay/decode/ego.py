"""Ego pose from ``nav_msgs/Odometry`` → :class:`EgoPose` (TF: :mod:`replay.decode.tf`)."""

from __future__ import annotations

import math
from typing import Any

from replay.decode.objects import stamp_ns, yaw_of
from tracking.types import EgoPose

EGO_FRAME = "base_link"


def ego_from_odometry(msg: Any) -> EgoPose:
    """``nav_msgs/Odometry`` (pose of child_frame_id in header.frame_id) → EgoPose.

    The twist of an Odometry is in ``child_frame_id`` (base_link); it is
    rotated into the pose frame here.
    """
    p = msg.pose.pose
    yaw = yaw_of(p.orientation)
    lin = msg.twist.twist.linear
    c, s = math.cos(yaw), math.sin(yaw)
    return EgoPose(
        t_ns=stamp_ns(msg.header.stamp),
        x_m=p.position.x,
        y_m=p.position.y,
        z_m=p.position.z,
        yaw_rad=yaw,
        frame_id=msg.header.frame_id or "map",
        child_frame_id=msg.child_frame_id or EGO_FRAME,
        vx_mps=c * lin.x - s * lin.y,  # base_link -> frame_id
        vy_mps=s * lin.x + c * lin.y,
    )
