"""Protocol E, dense variant: the generator's log with parked cars and standing people added.

A dense urban frame (issue #19: "150 objects a frame of which 60 % are parked or static,
plus the 50 moving agents and the point cloud"). By default the bench makes Protocol E's
log (10 Hz, 50 agent slots, the 20,000-point cloud) and adds 90 static objects (60 % of
150); the bench reports the detections a frame it measured (about 130: the generator
keeps about 48 of the 50 slots filled and drops 5 % of the detections, and adds clutter).
:func:`dense_scenario` runs the project's generator (``replay.generate``) for the moving
agents, then appends static slots to its ground truth before anything is written, so
every channel stays consistent: each static object is detected (with the generator's
noise and drop rate), has keypoints, hits of the point cloud and a ground-truth
``TrackedObjects`` entry (speed 0, ``is_stationary``).

Static objects (``map`` frame, the intersection of ``replay.generate.world``):

* parked cars (and one truck in ten) along the kerbs of all four arms, in a parking
  lane ``PARK_OFFSET_M`` from the road centre line (between the right lane, whose
  outer edge is 7 m out, and the sidewalk at 10.5 m), from ``PARK_FROM_M`` out (clear
  of the stop lines and crosswalks), parallel to the road;
* people standing still (one static object in ten) ``STAND_OFFSET_M`` from the road
  centre line, just behind the sidewalk.

The sensor range is widened to the whole map (``SENSOR_RANGE_M``): the ego drives the
north–south road from 60 m south to 125 m north, so with the generator's 80 m most of
the objects would be out of range for much of the log, and "150 objects a frame" would
be that many objects on the map, far fewer in a frame. (So the moving agents are all in
range too: about 46 detections a frame of the 50 slots, against about 30 in the 80 m
Protocol E log.)
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from replay.generate.agents import AgentInfo, Kind, draw_info
from replay.generate.scenario import Scenario, ScenarioConfig, generate
from replay.generate.world import ARM_LENGTH_M, arm_direction
from replay.generate.writers import write_mcap
from tracking.keypoints import geometric_keypoints

PARK_OFFSET_M = 8.2  # parking lane centre from the road centre line (m)
STAND_OFFSET_M = 12.5  # standing people from the road centre line (m)
PARK_FROM_M = 18.0  # first parking spot this far from the intersection centre (m)
PARK_GAP_M = (0.8, 2.5)  # gap between parked vehicles (m)
SENSOR_RANGE_M = 260.0  # > the largest ego-object distance on the map (about 245 m)
STATIC_ID_BASE = 1_000_000  # agent ids of static objects (the generator's count from 1)


class StaticObject(NamedTuple):
    info: AgentInfo
    x_m: float  # map (m)
    y_m: float  # map (m)
    yaw_rad: float  # map


class DenseLog(NamedTuple):
    """What :func:`write_dense_log` wrote."""

    path: Path
    moving_agents: int  # agent slots of the generator
    static_objects: int
    objects_per_frame: float  # mean detections per detections message (clutter included)
    static_per_frame: float  # of which static (mean)


def _kerb_spots(rng: np.random.Generator, next_id: int) -> list[StaticObject]:
    """Every parking spot of the map, filled with a car (or a truck), in kerb order."""
    out: list[StaticObject] = []
    for arm in range(4):
        dx, dy = arm_direction(arm)  # outward along the arm
        nx, ny = -dy, dx  # left of outward
        for side in (-1.0, 1.0):  # -1: right of outward (outbound traffic), +1: inbound
            yaw = math.atan2(dy, dx) + (0.0 if side < 0 else math.pi)
            r = PARK_FROM_M
            while True:
                kind = Kind.TRUCK if rng.random() < 0.1 else Kind.CAR
                info = draw_info(kind, next_id + len(out), rng)
                if r + info.length_m > ARM_LENGTH_M - 2.0:
                    break
                c = r + 0.5 * info.length_m
                out.append(
                    StaticObject(
                        info,
                        c * dx + side * PARK_OFFSET_M * nx,
                        c * dy + side * PARK_OFFSET_M * ny,
                        math.remainder(yaw, math.tau),
                    )
                )
                r += info.length_m + float(rng.uniform(*PARK_GAP_M))
    return out


def static_objects(n: int, rng: np.random.Generator) -> list[StaticObject]:
    """``n`` static objects: 90 % parked vehicles (a random subset of the spots), 10 % people."""
    n_people = n // 10
    spots = _kerb_spots(rng, STATIC_ID_BASE)
    if n - n_people > len(spots):
        raise ValueError(
            f"{n - n_people} parked vehicles asked for; the map has {len(spots)} parking spots"
        )
    pick = sorted(rng.choice(len(spots), size=n - n_people, replace=False))
    out = [spots[int(i)] for i in pick]
    for j in range(n_people):
        arm, side = int(rng.integers(4)), float(rng.choice([-1.0, 1.0]))
        dx, dy = arm_direction(arm)
        r = float(rng.uniform(PARK_FROM_M, 60.0))
        info = draw_info(Kind.PEDESTRIAN, STATIC_ID_BASE + len(spots) + j, rng)
        out.append(
            StaticObject(
                info,
                r * dx - side * STAND_OFFSET_M * dy,
                r * dy + side * STAND_OFFSET_M * dx,
                float(rng.uniform(-math.pi, math.pi)),
            )
        )
    return out


def with_static(sc: Scenario, objs: list[StaticObject]) -> Scenario:
    """``sc`` with one more slot per static object, present (and still) at every step."""
    n, s = len(objs), sc.steps
    xy = np.array([[o.x_m, o.y_m] for o in objs]).reshape(n, 1, 2).repeat(s, axis=1)  # [n, S, 2]
    yaw = np.array([o.yaw_rad for o in objs])[:, None].repeat(s, axis=1)  # [n, S]
    kps = np.stack(
        [
            geometric_keypoints(
                o.info.agent_class,
                o.x_m,
                o.y_m,
                0.5 * o.info.height_m,
                o.yaw_rad,
                o.info.length_m,
                o.info.width_m,
                o.info.height_m,
            )
            for o in objs
        ]
    )  # [n, 9, 3]
    zeros = np.zeros((n, s))
    ids = np.array([o.info.agent_id for o in objs], dtype=np.int64)[:, None].repeat(s, axis=1)

    def cat(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.concatenate([a, b], axis=0)

    return dataclasses.replace(
        sc,
        slot_agent=cat(sc.slot_agent, ids),
        xy_m=cat(sc.xy_m, xy),
        yaw_rad=cat(sc.yaw_rad, yaw),
        speed_mps=cat(sc.speed_mps, zeros),
        yaw_rate_rps=cat(sc.yaw_rate_rps, zeros),
        vel_xy_mps=cat(sc.vel_xy_mps, np.zeros((n, s, 2))),
        steer_rad=cat(sc.steer_rad, zeros),
        head_yaw_rad=cat(sc.head_yaw_rad, zeros),
        keypoints_xyz_m=cat(sc.keypoints_xyz_m, kps[:, None].repeat(s, axis=1)),
        agents={**sc.agents, **{o.info.agent_id: o.info for o in objs}},
    )


def dense_scenario(duration_s: float, moving: int, static: int, seed: int = 0) -> Scenario:
    """The generator's 10 Hz scenario with the point cloud, ``moving`` agent slots and
    ``static`` parked or standing objects, all in range of every frame."""
    cfg = ScenarioConfig(
        duration_s=duration_s,
        agents=moving,
        rate_hz=10.0,
        pointcloud=True,
        sensor_range_m=SENSOR_RANGE_M,
        seed=seed,
    )
    sc = generate(cfg)
    return with_static(sc, static_objects(static, np.random.default_rng([seed, 19])))


def write_dense_log(
    path: Path, duration_s: float, moving: int, static: int, seed: int = 0
) -> DenseLog:
    """Write the dense log as MCAP (the generator's writer); returns its per-frame counts."""
    sc = dense_scenario(duration_s, moving, static, seed)
    write_mcap(sc, path)
    per_frame, static_frame = [], []
    for p in sc.perception():  # the same (seeded) steps the writer wrote
        per_frame.append(len(p.agent_ids))
        static_frame.append(sum(a >= STATIC_ID_BASE for a in p.agent_ids))
    return DenseLog(path, moving, static, float(np.mean(per_frame)), float(np.mean(static_frame)))
