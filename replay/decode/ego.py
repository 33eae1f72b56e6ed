"""Ego pose: ``nav_msgs/Odometry`` or TF (``map``/``odom`` → ``base_link``) → :class:`EgoPose`.

TF is resolved by a small buffer holding the latest transform of every
parent → child edge (static ones from ``/tf_static`` read first); a pose is
produced whenever a dynamic transform completes the chain from the world
frame to the ego frame (at most three edges, e.g. map → odom → base_link).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from replay.decode.objects import stamp_ns, yaw_of
from tracking.types import EgoPose

WORLD_FRAMES = ("map", "odom", "world")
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


@dataclass(frozen=True, slots=True)
class Pose2:
    """A planar transform: x, y, z (m), yaw (rad)."""

    x: float
    y: float
    z: float
    yaw: float

    def compose(self, other: Pose2) -> Pose2:
        """self ∘ other: ``other`` is expressed in self's child frame."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return Pose2(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            self.z + other.z,
            math.atan2(math.sin(self.yaw + other.yaw), math.cos(self.yaw + other.yaw)),
        )


@dataclass
class TfEgo:
    """TF buffer that turns ``tf2_msgs/TFMessage`` into ego poses.

    Attributes:
        ego_frame: the child frame to locate (``base_link``).
        world_frames: acceptable roots, in order of preference.
    """

    ego_frame: str = EGO_FRAME
    world_frames: tuple[str, ...] = WORLD_FRAMES
    edges: dict[str, tuple[str, Pose2]] = field(default_factory=dict)  # child -> (parent, T)

    def add(self, msg: Any, static: bool = False) -> list[EgoPose]:
        """Add one TFMessage; returns the ego poses it completes (none for static)."""
        out: list[EgoPose] = []
        for tf in msg.transforms:
            t = tf.transform
            child = tf.child_frame_id.lstrip("/")
            parent = tf.header.frame_id.lstrip("/")
            self.edges[child] = (
                parent,
                Pose2(t.translation.x, t.translation.y, t.translation.z, yaw_of(t.rotation)),
            )
            if static:
                continue
            if child == self.ego_frame or self._reaches(child):
                pose = self._resolve(stamp_ns(tf.header.stamp))
                if pose is not None:
                    out.append(pose)
        return out

    def _reaches(self, frame: str) -> bool:
        f, hops = self.ego_frame, 0
        while f in self.edges and hops < 4:
            f, hops = self.edges[f][0], hops + 1
            if f == frame:
                return True
        return False

    def _resolve(self, t_ns: int) -> EgoPose | None:
        chain: list[Pose2] = []
        f = self.ego_frame
        for _ in range(4):
            if f not in self.edges:
                break
            parent, pose = self.edges[f]
            chain.append(pose)
            f = parent
            if f in self.world_frames and not (f == "odom" and "odom" in self.edges):
                total = Pose2(0.0, 0.0, 0.0, 0.0)
                for p in reversed(chain):
                    total = total.compose(p)
                return EgoPose(
                    t_ns=t_ns,
                    x_m=total.x,
                    y_m=total.y,
                    z_m=total.z,
                    yaw_rad=total.yaw,
                    frame_id=f,
                    child_frame_id=self.ego_frame,
                )
        return None
