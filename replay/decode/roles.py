"""Input roles of a log (detections, ego, keypoints, ground truth), found by message type.

Each role can be forced by topic name. When several channels fit a role, the
choice and its reason are recorded so that ``run``/``info`` can say it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from replay import ReplayError
from replay.decode.ground_truth import GT_DECODERS
from replay.decode.keypoints import KEYPOINTS_TYPE
from replay.decode.objects import DETECTION_DECODERS
from replay.sources.base import ChannelInfo

ODOMETRY_TYPE = "nav_msgs/msg/Odometry"
TF_TYPE = "tf2_msgs/msg/TFMessage"
_GT_WORDS = ("ground_truth", "groundtruth", "/gt", "gt/")
# Detection types in order of preference: raw detections first.
_DET_RANK = {
    "autoware_perception_msgs/msg/DetectedObjects": 0,
    "autoware_auto_perception_msgs/msg/DetectedObjects": 0,
    "vision_msgs/msg/Detection3DArray": 1,
    "autoware_perception_msgs/msg/TrackedObjects": 2,
    "autoware_auto_perception_msgs/msg/TrackedObjects": 2,
}


class TopicNotFoundError(ReplayError):
    """A topic named on the command line is not in the log."""


class MissingRoleError(ReplayError):
    """The log has no channel for a required role (detections, ego pose)."""


@dataclass(frozen=True)
class RoleOverrides:
    """Topics forced by the user (``None`` = find by type)."""

    detections: str | None = None
    ego: str | None = None
    keypoints: str | None = None
    ground_truth: str | None = None


@dataclass
class Roles:
    """The channels ``run`` reads, and why.

    Attributes:
        detections: detections channel (required by ``run``).
        ego: odometry channel, or a TF channel (``/tf``).
        tf_static: ``/tf_static`` channels (static TF), read first.
        tf: dynamic TF channels (the ego's, if it comes from TF, and any other): they
            place detections of other frames (:mod:`replay.decode.placement`).
        keypoints: keypoints channel, if any.
        ground_truth: ground-truth channel, if any.
        notes: one line per role that had several candidates (the choice and reason).
    """

    detections: ChannelInfo | None = None
    ego: ChannelInfo | None = None
    tf_static: list[ChannelInfo] = field(default_factory=list)
    tf: list[ChannelInfo] = field(default_factory=list)
    keypoints: ChannelInfo | None = None
    ground_truth: ChannelInfo | None = None
    notes: list[str] = field(default_factory=list)

    def describe(self) -> dict[str, str | None]:
        """Role → ``topic (type)`` or None."""

        def d(c: ChannelInfo | None) -> str | None:
            return f"{c.topic} ({c.msgtype})" if c is not None else None

        return {
            "detections": d(self.detections),
            "ego": d(self.ego),
            "keypoints": d(self.keypoints),
            "ground_truth": d(self.ground_truth),
        }


def _is_gt(topic: str) -> bool:
    t = topic.lower()
    return any(w in t for w in _GT_WORDS)


def _pick(
    role: str,
    cands: list[ChannelInfo],
    key: Callable[[ChannelInfo], Any],
    why: str,
    notes: list[str],
) -> ChannelInfo:
    best = sorted(cands, key=key)[0]
    if len(cands) > 1:
        others = ", ".join(c.topic for c in cands if c is not best)
        notes.append(f"{role}: chose {best.topic} over {others} ({why})")
    return best


def _forced(topic: str, role: str, channels: Sequence[ChannelInfo], path: str) -> ChannelInfo:
    for c in channels:
        if c.topic == topic:
            return c
    listing = "\n  ".join(f"{c.topic} ({c.msgtype})" for c in channels) or "(none)"
    raise TopicNotFoundError(
        f"{path}: --{role}-topic {topic} is not in the log; topics:\n  {listing}"
    )


def find_roles(
    channels: Sequence[ChannelInfo], overrides: RoleOverrides = RoleOverrides(), path: str = "log"
) -> Roles:
    """Assign channels to roles by type (or by the forced topics).

    Raises:
        TopicNotFoundError: a forced topic does not exist.
    """
    roles = Roles()
    notes = roles.notes
    count = {c.id: c.message_count for c in channels}
    if overrides.detections:
        roles.detections = _forced(overrides.detections, "detections", channels, path)
    else:
        cands = [
            c
            for c in channels
            if c.msgtype in DETECTION_DECODERS
            and not _is_gt(c.topic)
            and not c.topic.startswith("/silm/")
        ]  # not a replay output
        if cands:
            roles.detections = _pick(
                "detections",
                cands,
                lambda c: (_DET_RANK.get(c.msgtype, 9), "detect" not in c.topic, -count[c.id]),
                "raw detections before tracked objects, then topic name, then message count",
                notes,
            )
    if overrides.ego:
        roles.ego = _forced(overrides.ego, "ego", channels, path)
    else:
        odo = [c for c in channels if c.msgtype == ODOMETRY_TYPE]
        tf = [c for c in channels if c.msgtype == TF_TYPE and "static" not in c.topic]
        if odo:
            roles.ego = _pick(
                "ego",
                odo,
                lambda c: ("kinematic" not in c.topic and "odom" not in c.topic, -count[c.id]),
                "odometry preferred over TF, then topic name, then message count",
                notes,
            )
            if tf:
                notes.append(f"ego: using odometry {roles.ego.topic}, not TF {tf[0].topic}")
        elif tf:
            roles.ego = _pick(
                "ego", tf, lambda c: (c.topic != "/tf", -count[c.id]), "/tf first", notes
            )
    roles.tf_static = [c for c in channels if c.msgtype == TF_TYPE and "static" in c.topic]
    roles.tf = [c for c in channels if c.msgtype == TF_TYPE and "static" not in c.topic]
    if overrides.keypoints:
        roles.keypoints = _forced(overrides.keypoints, "keypoints", channels, path)
    else:
        kp = [c for c in channels if c.msgtype == KEYPOINTS_TYPE]
        if kp:
            roles.keypoints = _pick("keypoints", kp, lambda c: -count[c.id], "most messages", notes)
    if overrides.ground_truth:
        roles.ground_truth = _forced(overrides.ground_truth, "ground-truth", channels, path)
    else:
        gt = [
            c
            for c in channels
            if c.msgtype in GT_DECODERS and _is_gt(c.topic) and c is not roles.detections
        ]
        if gt:
            roles.ground_truth = _pick(
                "ground_truth", gt, lambda c: -count[c.id], "most messages", notes
            )
    return roles


def require_roles(roles: Roles, channels: Sequence[ChannelInfo], path: str) -> None:
    """Raise a clear error when ``run`` cannot go on (no detections or no ego pose).

    Raises:
        MissingRoleError: naming the file, what is missing and the topics there are.
    """
    listing = "\n  ".join(f"{c.topic} ({c.msgtype}, {c.message_count} msgs)" for c in channels)
    listing = listing or "(the log has no topics)"
    if roles.detections is None:
        types = ", ".join(sorted(DETECTION_DECODERS))
        raise MissingRoleError(
            f"{path}: no detections channel (types {types}); topics:\n  {listing}"
        )
    if roles.detections.msgtype not in DETECTION_DECODERS:
        raise MissingRoleError(
            f"{path}: {roles.detections.topic} has type {roles.detections.msgtype}, "
            f"not a detections type ({', '.join(sorted(DETECTION_DECODERS))})"
        )
    if roles.detections.message_count == 0:
        raise MissingRoleError(
            f"{path}: detections channel {roles.detections.topic} has no messages"
        )
    if roles.ego is None:
        raise MissingRoleError(
            f"{path}: no ego pose (nav_msgs/Odometry or tf2_msgs/TFMessage); topics:\n  {listing}"
        )
    if roles.ego.message_count == 0:
        raise MissingRoleError(f"{path}: ego channel {roles.ego.topic} has no messages")
