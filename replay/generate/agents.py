"""Agent kinds of the scenario and how a new agent of each kind is drawn.

Sizes are length, width, height (m); speeds m/s; accelerations m/s².
``lead_s`` is the time by which the agent's intent cue (front-wheel steer,
handlebar, head and shoulders) leads the motion it announces.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from replay.generate.world import Maneuver, Route, WalkRoute, vehicle_route, walk_route
from tracking.types import AgentClass

CUE_LEAD_RANGE_S = (0.5, 1.5)
PED_SPEED_RANGE_MPS = (0.8, 1.8)  # walking speeds the generator keeps to
CYCLIST_LATERAL_M = -1.2  # cyclists ride this far right of the right lane's centre


class Kind(enum.IntEnum):
    """What an agent is; its Autoware label is ``LABEL[kind]``."""

    CAR = 0
    TRUCK = 1
    PEDESTRIAN = 2
    CYCLIST = 3


LABEL: dict[Kind, int] = {Kind.CAR: 1, Kind.TRUCK: 2, Kind.PEDESTRIAN: 7, Kind.CYCLIST: 6}
CLASS: dict[Kind, AgentClass] = {
    Kind.CAR: AgentClass.VEHICLE,
    Kind.TRUCK: AgentClass.VEHICLE,
    Kind.PEDESTRIAN: AgentClass.PEDESTRIAN,
    Kind.CYCLIST: AgentClass.CYCLIST,
}


@dataclass(frozen=True)
class AgentInfo:
    """The fixed attributes of one agent (one life of a slot)."""

    agent_id: int
    kind: Kind
    length_m: float
    width_m: float
    height_m: float
    lead_s: float  # cue lead time
    desired_speed_mps: float
    max_accel_mps2: float
    wheelbase_m: float  # 0 for pedestrians

    @property
    def agent_class(self) -> AgentClass:
        return CLASS[self.kind]

    @property
    def label(self) -> int:
        """Autoware ``ObjectClassification`` label."""
        return LABEL[self.kind]


@dataclass(eq=False)
class Life:
    """An agent's route and its simulated motion (filled by the simulator)."""

    info: AgentInfo
    route: Route | WalkRoute
    start_step: int
    s_m: list[float] = field(default_factory=list)
    v_mps: list[float] = field(default_factory=list)
    pauses: list[tuple[float, float]] = field(default_factory=list)  # (s where, seconds)
    reaction_s: float = 1.0  # pedestrian's delay at a kerb before stepping off


def slot_kinds(n: int) -> list[Kind]:
    """Kinds of ``n`` agent slots: ~40 % cars, 8 % trucks, 37 % pedestrians, 15 % cyclists."""
    shares = ((Kind.CAR, 0.40), (Kind.TRUCK, 0.08), (Kind.PEDESTRIAN, 0.37), (Kind.CYCLIST, 0.15))
    out: list[Kind] = []
    acc = 0.0
    for kind, share in shares:
        acc += share
        out.extend([kind] * (round(acc * n) - len(out)))
    return out[:n] + [Kind.CAR] * max(0, n - len(out))


def draw_info(kind: Kind, agent_id: int, rng: np.random.Generator) -> AgentInfo:
    """A new agent of ``kind`` with sizes, speeds and cue lead drawn from ``rng``."""
    lead = float(rng.uniform(*CUE_LEAD_RANGE_S))
    if kind == Kind.CAR:
        l, w, h = rng.uniform(4.2, 4.9), rng.uniform(1.75, 1.95), rng.uniform(1.4, 1.7)
        return AgentInfo(
            agent_id,
            kind,
            l,
            w,
            h,
            lead,
            float(rng.uniform(9.0, 13.0)),
            float(rng.uniform(1.2, 2.0)),
            0.6 * l,
        )
    if kind == Kind.TRUCK:
        l, w, h = rng.uniform(7.5, 10.5), rng.uniform(2.4, 2.55), rng.uniform(3.0, 3.6)
        return AgentInfo(
            agent_id,
            kind,
            l,
            w,
            h,
            lead,
            float(rng.uniform(7.0, 10.0)),
            float(rng.uniform(0.7, 1.1)),
            0.6 * l,
        )
    if kind == Kind.CYCLIST:
        l, w, h = rng.uniform(1.7, 1.9), rng.uniform(0.55, 0.7), rng.uniform(1.6, 1.85)
        return AgentInfo(
            agent_id,
            kind,
            l,
            w,
            h,
            lead,
            float(rng.uniform(4.0, 6.5)),
            float(rng.uniform(0.8, 1.2)),
            1.1,
        )
    l, w, h = rng.uniform(0.45, 0.6), rng.uniform(0.55, 0.7), rng.uniform(1.55, 1.9)
    speed = float(rng.uniform(PED_SPEED_RANGE_MPS[0] + 0.1, PED_SPEED_RANGE_MPS[1] - 0.1))
    return AgentInfo(agent_id, kind, l, w, h, lead, speed, 1.0, 0.0)


def draw_route(kind: Kind, rng: np.random.Generator) -> Route | WalkRoute:
    """A random route for ``kind``: a road route for vehicles, a walk for pedestrians."""
    if kind == Kind.PEDESTRIAN:
        return walk_route(rng)
    arm = int(rng.integers(4))
    if kind == Kind.CYCLIST:
        return vehicle_route(
            arm, "straight_right" if rng.random() < 0.6 else "right", CYCLIST_LATERAL_M
        )
    maneuvers: tuple[Maneuver, ...] = ("straight_left", "straight_right", "left", "right")
    return vehicle_route(arm, maneuvers[int(rng.integers(4))])


def draw_pauses(route: WalkRoute, rng: np.random.Generator) -> list[tuple[float, float]]:
    """Stops on the sidewalk (looking at a phone, waiting for someone): 0 or 1 per walk."""
    if rng.random() > 0.3:
        return []
    s = float(
        rng.uniform(
            3.0,
            max(4.0, route.crossings[0][0] - 5.0 if route.crossings else route.path.length_m - 5.0),
        )
    )
    return [(s, float(rng.uniform(2.0, 6.0)))]
