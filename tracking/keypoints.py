"""The 9 category-specific keypoints of each agent class, and their geometry.

Frame: keypoints are 3D points in the same frame as the position of the
detection they belong to (``base_link`` for a raw detection, ``map`` once
tracked). Heights are absolute in that frame (the box centre is at ``z_m``,
its ground contact at ``z_m - height_m / 2``).

Layouts (index: point):

* pedestrian (body points): 0 nose (a point 0.1 m in front of the head centre,
  so it shows where the face points), 1 left shoulder, 2 right shoulder,
  3 left hip, 4 right hip, 5 left knee, 6 right knee, 7 left ankle,
  8 right ankle.
* vehicle (geometric points): 0 box centre, 1 front-left, 2 front-right,
  3 rear-right, 4 rear-left corner (at mid height), 5 front-left,
  6 front-right, 7 rear-right, 8 rear-left wheel. A wheel point is the front of
  its tyre at axle height (wheel centre + wheel radius along the wheel's
  rolling direction), so a steered front wheel moves its point sideways.
* cyclist: 0 left, 1 right handlebar end, 2 seat, 3 left, 4 right pedal (or
  footrest), 5 front, 6 rear wheel centre, 7 rider's head (0.1 m in front of
  its centre, like the pedestrian nose), 8 front of the front tyre (steered
  like a vehicle's front wheel).

The unknown class uses the vehicle layout (a box). ``geometric_keypoints``
builds any of them from a box and heading plus optional intent angles; with
the angles at zero it gives the documented proxies used where a dataset has
no keypoints (flagged ``derived``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from tracking.types import NUM_KEYPOINTS, AgentClass, FloatArray, Keypoints

KEYPOINT_NAMES: dict[AgentClass, tuple[str, ...]] = {
    AgentClass.PEDESTRIAN: (
        "nose",
        "left_shoulder",
        "right_shoulder",
        "left_hip",
        "right_hip",
        "left_knee",
        "right_knee",
        "left_ankle",
        "right_ankle",
    ),
    AgentClass.VEHICLE: (
        "centre",
        "front_left",
        "front_right",
        "rear_right",
        "rear_left",
        "wheel_front_left",
        "wheel_front_right",
        "wheel_rear_right",
        "wheel_rear_left",
    ),
    AgentClass.CYCLIST: (
        "handlebar_left",
        "handlebar_right",
        "seat",
        "pedal_left",
        "pedal_right",
        "wheel_front",
        "wheel_rear",
        "head",
        "tyre_front",
    ),
}
KEYPOINT_NAMES[AgentClass.UNKNOWN] = KEYPOINT_NAMES[AgentClass.VEHICLE]

# Pedestrian skeleton edges (for viewers): pairs of keypoint indices.
SKELETONS: dict[AgentClass, tuple[tuple[int, int], ...]] = {
    AgentClass.PEDESTRIAN: (
        (1, 2),
        (1, 3),
        (2, 4),
        (3, 4),
        (3, 5),
        (4, 6),
        (5, 7),
        (6, 8),
        (0, 1),
        (0, 2),
    ),
    AgentClass.VEHICLE: ((1, 2), (2, 3), (3, 4), (4, 1), (5, 6), (7, 8)),
    AgentClass.CYCLIST: ((0, 1), (2, 5), (2, 6), (2, 7), (3, 4), (5, 8)),
}
SKELETONS[AgentClass.UNKNOWN] = SKELETONS[AgentClass.VEHICLE]


def _rigid(src: FloatArray, x_m: float, y_m: float, z_m: float, yaw_rad: float) -> FloatArray:
    """[P, 3] points rotated by yaw about z, then translated by (x, y, z)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    out = np.empty_like(src)
    out[:, 0] = x_m + c * src[:, 0] - s * src[:, 1]
    out[:, 1] = y_m + s * src[:, 0] + c * src[:, 1]
    out[:, 2] = z_m + src[:, 2]
    return out


def _vehicle(l: float, w: float, h: float, steer: float) -> FloatArray:
    # Body frame: x forward, y left, z up from the box centre.
    half_l, half_w = l / 2, w / 2
    r_wheel = min(0.35, 0.18 * h + 0.05)
    axle = 0.35 * l  # front and rear axles at +-35 % of the length
    z_axle = -h / 2 + r_wheel
    pts = [
        (0.0, 0.0, 0.0),
        (half_l, half_w, 0.0),
        (half_l, -half_w, 0.0),
        (-half_l, -half_w, 0.0),
        (-half_l, half_w, 0.0),
    ]
    c, s = math.cos(steer), math.sin(steer)
    for x_c, y_c, steered in (
        (axle, half_w, True),
        (axle, -half_w, True),
        (-axle, -half_w, False),
        (-axle, half_w, False),
    ):
        dx, dy = (c, s) if steered else (1.0, 0.0)
        pts.append((x_c + r_wheel * dx, y_c + r_wheel * dy, z_axle))
    return np.array(pts)


def _pedestrian(h: float, head_yaw: float, torso_yaw: float, gait: float) -> FloatArray:
    ground = -h / 2
    stride = 0.25 * math.sin(gait)
    ch, sh = math.cos(head_yaw), math.sin(head_yaw)
    ct, st = math.cos(torso_yaw), math.sin(torso_yaw)
    head_z, shoulder_z, hip_z = ground + 0.93 * h, ground + 0.82 * h, ground + 0.53 * h
    knee_z, ankle_z = ground + 0.28 * h, ground + 0.05 * h
    return np.array(
        [
            (0.1 * ch, 0.1 * sh, head_z),
            (-0.2 * st, 0.2 * ct, shoulder_z),
            (0.2 * st, -0.2 * ct, shoulder_z),
            (0.0, 0.12, hip_z),
            (0.0, -0.12, hip_z),
            (0.5 * stride, 0.11, knee_z),
            (-0.5 * stride, -0.11, knee_z),
            (stride, 0.1, ankle_z),
            (-stride, -0.1, ankle_z),
        ]
    )


def _cyclist(l: float, h: float, steer: float, head_yaw: float, gait: float) -> FloatArray:
    ground = -h / 2
    r_wheel = 0.33
    front, rear = 0.38 * l, -0.38 * l
    c, s = math.cos(steer), math.sin(steer)
    bar_z = ground + 1.05
    bar_x = front - 0.1
    crank = 0.17
    ch, sh = math.cos(head_yaw), math.sin(head_yaw)
    return np.array(
        [
            (bar_x - 0.3 * s, 0.3 * c, bar_z),
            (bar_x + 0.3 * s, -0.3 * c, bar_z),
            (rear + 0.25 * l, 0.0, ground + 0.95),
            (crank * math.cos(gait), 0.12, ground + r_wheel + crank * math.sin(gait)),
            (-crank * math.cos(gait), -0.12, ground + r_wheel - crank * math.sin(gait)),
            (front, 0.0, ground + r_wheel),
            (rear, 0.0, ground + r_wheel),
            (0.1 * ch, 0.1 * sh, ground + min(h, 1.75)),
            (front + r_wheel * c, r_wheel * s, ground + r_wheel),
        ]
    )


def geometric_keypoints(
    agent_class: AgentClass,
    x_m: float,
    y_m: float,
    z_m: float,
    yaw_rad: float,
    length_m: float,
    width_m: float,
    height_m: float,
    *,
    steer_rad: float = 0.0,
    head_yaw_rad: float = 0.0,
    torso_yaw_rad: float | None = None,
    gait_phase_rad: float = 0.0,
) -> FloatArray:
    """[9, 3] keypoints of a box at (x, y, z, yaw) in the box's frame.

    ``steer_rad`` turns a vehicle's front wheels or a cyclist's handlebar and
    front wheel; ``head_yaw_rad`` turns a pedestrian's or rider's head
    relative to the heading (``torso_yaw_rad``, default half of it, turns the
    shoulders); ``gait_phase_rad`` swings legs or pedals. All zero gives the
    plain geometric proxy.
    """
    if agent_class == AgentClass.PEDESTRIAN:
        torso = 0.5 * head_yaw_rad if torso_yaw_rad is None else torso_yaw_rad
        body = _pedestrian(height_m, head_yaw_rad, torso, gait_phase_rad)
    elif agent_class == AgentClass.CYCLIST:
        body = _cyclist(length_m, height_m, steer_rad, head_yaw_rad, gait_phase_rad)
    else:
        body = _vehicle(length_m, width_m, height_m, steer_rad)
    return _rigid(body, x_m, y_m, z_m, yaw_rad)  # body -> box frame


def derived_keypoints(
    agent_class: AgentClass,
    x_m: float,
    y_m: float,
    z_m: float,
    yaw_rad: float,
    length_m: float,
    width_m: float,
    height_m: float,
    confidence: float = 0.5,
) -> Keypoints:
    """Geometric proxy keypoints from a box and heading, flagged ``derived``."""
    xyz = geometric_keypoints(agent_class, x_m, y_m, z_m, yaw_rad, length_m, width_m, height_m)
    return Keypoints(xyz_m=xyz, confidence=np.full(NUM_KEYPOINTS, confidence), derived=True)


def transform_keypoints(
    kp: Keypoints, x_m: float, y_m: float, z_m: float, yaw_rad: float
) -> Keypoints:
    """Move keypoints by a planar rigid transform (rotate by yaw, then translate)."""
    xyz = _rigid(kp.xyz_m, x_m, y_m, z_m, yaw_rad)
    return Keypoints(xyz_m=xyz, confidence=kp.confidence, derived=kp.derived)


def transform_keypoints_all(
    kps: Sequence[Keypoints], x_m: float, y_m: float, z_m: float, yaw_rad: float
) -> list[Keypoints]:
    """:func:`transform_keypoints` of each of ``kps`` (one array operation for all)."""
    if not kps:
        return []
    src = np.stack([kp.xyz_m for kp in kps])  # [K, 9, 3]
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    out = np.empty_like(src)
    out[..., 0] = x_m + c * src[..., 0] - s * src[..., 1]
    out[..., 1] = y_m + s * src[..., 0] + c * src[..., 1]
    out[..., 2] = z_m + src[..., 2]
    out.setflags(write=False)
    return [frozen_keypoints(out[k], kp.confidence, kp.derived) for k, kp in enumerate(kps)]


def frozen_keypoints(xyz_m: FloatArray, confidence: FloatArray, derived: bool) -> Keypoints:
    """A ``Keypoints`` of arrays taken as they are (no copy, no check): for hot paths.

    Args:
        xyz_m: [9, 3] float64, read-only, owned by no one else.
        confidence: [9] float64, read-only, owned by no one else.
        derived: as ``Keypoints.derived``.
    """
    kp = object.__new__(Keypoints)
    object.__setattr__(kp, "xyz_m", xyz_m)
    object.__setattr__(kp, "confidence", confidence)
    object.__setattr__(kp, "derived", derived)
    return kp
