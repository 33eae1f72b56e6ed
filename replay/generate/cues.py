"""Ground-truth motion and intent cues of one simulated life, and its keypoints.

The cues lead the motion by the agent's ``lead_s``: a vehicle's front wheels
(and a cyclist's handlebar) show the path curvature it will drive ``lead_s``
later; a pedestrian's (or rider's) head, and with it the shoulders, turn
towards the heading it will have ``lead_s`` later. The box pose itself carries
no cue, so only the keypoints do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from replay.generate.agents import Kind, Life
from tracking.keypoints import geometric_keypoints
from tracking.types import FloatArray

PED_TURN_RATE_RPS = 4.0  # a pedestrian's body turns at most this fast
MAX_STEER_RAD = {Kind.CAR: 0.6, Kind.TRUCK: 0.6, Kind.CYCLIST: 0.7}
MAX_HEAD_YAW_RAD = {Kind.PEDESTRIAN: 1.3, Kind.CYCLIST: 1.0}
HEAD_SWAY_RAD = 0.05  # idle head motion, so the cue is not noise free
STRIDE_M = 1.4  # one gait cycle (two steps) of a walker
PEDAL_M = 5.0  # distance per crank turn of a cyclist


@dataclass(frozen=True, eq=False)
class Motion:
    """A life sampled at the simulation steps (index 0 = its start step), in map.

    Attributes:
        xy_m: [n, 2] box centre. heading_rad: [n] body heading (unwrapped). speed_mps: [n].
        vel_xy_mps: [n, 2] velocity (along the path). yaw_rate_rps: [n].
        steer_rad: [n] front wheel / handlebar angle.
        head_yaw_rad: [n] head relative to the body heading. gait_rad: [n] gait/pedal phase.
    """

    xy_m: FloatArray
    heading_rad: FloatArray
    speed_mps: FloatArray
    vel_xy_mps: FloatArray
    yaw_rate_rps: FloatArray
    steer_rad: FloatArray
    head_yaw_rad: FloatArray
    gait_rad: FloatArray


def motion(life: Life, dt_s: float) -> Motion:
    """Poses, speeds and intent cues of ``life`` at each of its simulation steps."""
    info = life.info
    s = np.asarray(life.s_m)
    v = np.asarray(life.v_mps)
    xy, heading, kappa = life.route.path.at(s)
    vel = v[:, None] * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    n = len(s)
    if info.kind == Kind.PEDESTRIAN:  # the body turns at a bounded rate
        target = heading
        heading = np.empty(n)
        heading[0] = target[0]
        step = PED_TURN_RATE_RPS * dt_s
        for k in range(1, n):
            heading[k] = heading[k - 1] + min(max(target[k] - heading[k - 1], -step), step)
    lead = max(1, round(info.lead_s / dt_s))
    future = np.minimum(np.arange(n) + lead, n - 1)
    steer = np.zeros(n)
    head = np.zeros(n)
    if info.kind in MAX_STEER_RAD:
        steer = np.clip(
            np.arctan(info.wheelbase_m * kappa[future]),
            -MAX_STEER_RAD[info.kind],
            MAX_STEER_RAD[info.kind],
        )
    if info.kind in MAX_HEAD_YAW_RAD:
        lim = MAX_HEAD_YAW_RAD[info.kind]
        t = np.arange(n) * dt_s
        sway = HEAD_SWAY_RAD * np.sin(2 * math.pi * 0.3 * t + 0.7 * info.agent_id)
        head = np.clip(heading[future] - heading, -lim, lim) + sway
    cycle = STRIDE_M if info.kind == Kind.PEDESTRIAN else PEDAL_M
    gait = 2 * math.pi * np.cumsum(v) * dt_s / cycle
    yaw_rate = np.gradient(heading, dt_s) if n > 1 else np.zeros(n)
    return Motion(
        xy_m=xy,
        heading_rad=heading,
        speed_mps=v,
        vel_xy_mps=vel,
        yaw_rate_rps=yaw_rate,
        steer_rad=steer,
        head_yaw_rad=head,
        gait_rad=gait,
    )


def keypoints(life: Life, m: Motion, k: int) -> FloatArray:
    """[9, 3] ground-truth keypoints of ``life`` at its simulation step ``k`` (map)."""
    info = life.info
    return geometric_keypoints(
        info.agent_class,
        float(m.xy_m[k, 0]),
        float(m.xy_m[k, 1]),
        0.5 * info.height_m,
        float(m.heading_rad[k]),
        info.length_m,
        info.width_m,
        info.height_m,
        steer_rad=float(m.steer_rad[k]),
        head_yaw_rad=float(m.head_yaw_rad[k]),
        gait_phase_rad=float(m.gait_rad[k]),
    )
