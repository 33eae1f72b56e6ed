"""Traffic simulation: vehicles, cyclists and the ego follow routes with a car-following
model (IDM), stop at red lights and yield to pedestrians; pedestrians walk, wait at the
kerb for the walk signal, cross, pause and turn.

Time advances in fixed steps of ``dt_s``; the result is each agent's arc length
and speed along its route at every step of its life (frame ``map``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from replay.generate.agents import AgentInfo, Kind, Life, draw_info, draw_pauses, draw_route
from replay.generate.world import (
    Route,
    WalkRoute,
    crosswalk_walk,
    ego_route,
    in_crosswalk,
    vehicle_green,
)

LOOKAHEAD_M = np.arange(0.0, 50.0, 1.0)  # corridor samples ahead of the front bumper
IDM_GAP_M, IDM_HEADWAY_S, IDM_COMFORT_DECEL = 2.0, 1.2, 2.0
MAX_DECEL_MPS2 = 6.0
LAT_ACCEL_MAX = 2.0  # comfortable lateral acceleration in curves (m/s²)
PED_DECEL = 1.5
EGO_ID = 0


@dataclass(eq=False)
class _State:
    life: Life
    slot: int
    s: float
    v: float
    holds: list[tuple[float, str, float]] = field(default_factory=list)  # (s, kind, arg)
    arrived_t: float | None = None
    xy: np.ndarray = field(default_factory=lambda: np.zeros(2))
    heading: float = 0.0

    def place(self) -> None:
        x, y, h, _ = self.life.route.path.at_scalar(self.s)
        self.xy, self.heading = np.array([x, y]), h


@dataclass(frozen=True)
class SimResult:
    """Every life of every slot (in start order) and the ego's life."""

    lives: tuple[Life, ...]
    slot_of: tuple[int, ...]  # slot of each life
    ego: Life


def _obstacles(states: list[_State], t_s: float) -> tuple[np.ndarray, ...]:
    xy, rad, speed, head, owner = [], [], [], [], []
    for st in states:
        info = st.life.info
        xy.append(st.xy)
        rad.append(0.5 * info.width_m if info.kind != Kind.PEDESTRIAN else 0.35)
        speed.append(st.v)
        head.append(st.heading)
        owner.append(st.slot)
        if info.kind != Kind.PEDESTRIAN:
            continue
        ahead = None
        if st.v > 0.2:
            ahead = st.s + 1.5 * st.v
        elif st.holds and st.holds[0][1] == "cross" and crosswalk_walk(t_s, int(st.holds[0][2])):
            ahead = st.s + 1.0  # about to step off the kerb
        if ahead is not None:
            x, y, _, _ = st.life.route.path.at_scalar(ahead)
            xy.append(np.array([x, y]))
            rad.append(0.35)
            speed.append(0.0)
            head.append(st.heading)
            owner.append(st.slot)
    return (
        np.array(xy).reshape(-1, 2),
        np.array(rad),
        np.array(speed),
        np.array(head),
        np.array(owner),
    )


def _drive(st: _State, obs: tuple[np.ndarray, ...], t_s: float, dt_s: float) -> None:
    info, route = st.life.info, st.life.route
    assert isinstance(route, Route)
    front = st.s + 0.5 * info.length_m
    pts, heads, kappa = route.path.at(front + LOOKAHEAD_M)
    # desired speed: the curves ahead limit it (brake to each in time)
    v_curve = np.sqrt(LAT_ACCEL_MAX / np.maximum(np.abs(kappa), 1e-4))
    v0 = float(
        min(
            info.desired_speed_mps,
            np.min(np.sqrt(v_curve**2 + 2 * IDM_COMFORT_DECEL * LOOKAHEAD_M)),
        )
    )
    gap, lead_v = math.inf, 0.0
    oxy, orad, ospeed, ohead, owner = obs
    near = (
        (np.abs(oxy[:, 0] - st.xy[0]) < 60.0)
        & (np.abs(oxy[:, 1] - st.xy[1]) < 60.0)
        & (owner != st.slot)
    )
    oxy, orad, ospeed, ohead = oxy[near], orad[near], ospeed[near], ohead[near]
    if len(oxy):
        d = np.hypot(pts[:, None, 0] - oxy[None, :, 0], pts[:, None, 1] - oxy[None, :, 1])
        hit = d < 0.5 * info.width_m + orad[None, :] + 0.3
        if hit.any():
            j = int(np.argmax(hit.any(axis=1)))
            o = int(np.argmax(hit[j]))
            gap = max(0.1, LOOKAHEAD_M[j] - orad[o])
            lead_v = max(0.0, float(ospeed[o] * math.cos(ohead[o] - heads[j])))
    for stop in route.stops:
        d_stop = stop.s_m - front
        if d_stop < -0.5 or d_stop > 60.0:
            continue
        can_stop = st.v < 1.0 or st.v**2 / (2 * max(d_stop, 0.1)) < 3.5
        red = not vehicle_green(t_s, stop.group, stop.kind)
        if red and can_stop and d_stop + IDM_GAP_M < gap:  # halt the front at the line
            gap, lead_v = max(0.1, d_stop + IDM_GAP_M - 0.5), 0.0
        break
    # IDM: a = a_max [1 - (v/v0)^4 - (s*/gap)^2],  s* = s0 + vT + v dv / (2 sqrt(a b))
    a_max = info.max_accel_mps2
    s_star = (
        IDM_GAP_M
        + st.v * IDM_HEADWAY_S
        + st.v * (st.v - lead_v) / (2 * math.sqrt(a_max * IDM_COMFORT_DECEL))
    )
    acc = a_max * (1 - (st.v / max(v0, 0.1)) ** 4 - (max(s_star, 0.0) / gap) ** 2)
    acc = min(max(acc, -MAX_DECEL_MPS2), a_max)
    st.v = max(0.0, st.v + acc * dt_s)
    st.s += st.v * dt_s


def _walk(st: _State, states: list[_State], t_s: float, dt_s: float) -> None:
    info = st.life.info
    target = info.desired_speed_mps
    if st.holds:
        s_hold, what, arg = st.holds[0]
        d = s_hold - st.s
        if d <= 0.02:
            st.s, st.v = s_hold, 0.0
            if st.arrived_t is None:
                st.arrived_t = t_s
            waited = t_s - st.arrived_t
            if what == "pause":
                go = waited >= arg
            else:
                go = (
                    waited >= st.life.reaction_s
                    and crosswalk_walk(t_s, int(arg))
                    and not any(
                        o.life.info.kind != Kind.PEDESTRIAN
                        and o.v > 2.0
                        and bool(in_crosswalk(o.xy, int(arg)))
                        for o in states
                    )
                )
            if not go:
                return
            st.holds.pop(0)
            st.arrived_t = None
        else:
            target = min(target, math.sqrt(2 * PED_DECEL * d))
    # accelerate at most 1 m/s², slow at most PED_DECEL
    st.v = min(max(target, st.v - PED_DECEL * dt_s), st.v + info.max_accel_mps2 * dt_s)
    st.s += st.v * dt_s
    if st.holds and st.s > st.holds[0][0]:
        st.s = st.holds[0][0]


def _holds(life: Life) -> list[tuple[float, str, float]]:
    if not isinstance(life.route, WalkRoute):
        return []
    holds = [(s, "cross", float(arm)) for s, arm in life.route.crossings]
    holds += [(s, "pause", dur) for s, dur in life.pauses]
    return sorted(holds)


class _Spawner:
    def __init__(self, kinds: list[Kind], rng: np.random.Generator) -> None:
        self.kinds, self.rng = kinds, rng
        self.next_id = EGO_ID + 1
        self.lives: list[Life] = []
        self.slot_of: list[int] = []

    def new(self, slot: int, step: int, states: list[_State], initial: bool) -> _State | None:
        kind = self.kinds[slot]
        route = draw_route(kind, self.rng)
        info = draw_info(kind, self.next_id, self.rng)
        life = Life(
            info=info, route=route, start_step=step, reaction_s=float(self.rng.uniform(0.5, 2.0))
        )
        if isinstance(route, WalkRoute):
            life.pauses = draw_pauses(route, self.rng)
        s0 = float(self.rng.uniform(0.0, 0.75 * route.path.length_m)) if initial else 0.0
        st = _State(life=life, slot=slot, s=s0, v=0.6 * info.desired_speed_mps)
        st.holds = [h for h in _holds(life) if h[0] > s0 + 0.5]
        st.place()
        clear = 1.5 if kind == Kind.PEDESTRIAN else 12.0
        if any(np.hypot(*(o.xy - st.xy)) < clear for o in states):
            return None  # occupied: try again later
        self.next_id += 1
        self.lives.append(life)
        self.slot_of.append(slot)
        return st


def simulate(kinds: list[Kind], steps: int, dt_s: float, rng: np.random.Generator) -> SimResult:
    """Run the traffic for ``steps`` steps of ``dt_s`` with one slot per entry of ``kinds``."""
    laps = 1 + int(steps * dt_s / 60.0)
    ego_info = AgentInfo(EGO_ID, Kind.CAR, 4.8, 1.9, 1.5, 1.0, 10.0, 1.5, 2.9)
    ego = _State(
        life=Life(info=ego_info, route=ego_route(laps), start_step=0), slot=-1, s=0.0, v=6.0
    )
    ego.place()
    spawner = _Spawner(kinds, rng)
    active: dict[int, _State] = {}
    respawn_at = {slot: 0 for slot in range(len(kinds))}
    for step in range(steps):
        t_s = step * dt_s
        for slot in sorted(respawn_at):
            if respawn_at[slot] <= step:
                st = spawner.new(slot, step, [*active.values(), ego], initial=step == 0)
                if st is None:
                    respawn_at[slot] = step + max(1, round(float(rng.uniform(0.5, 2.0)) / dt_s))
                else:
                    active[slot] = st
                    del respawn_at[slot]
        states = [*active.values(), ego]
        for st in states:  # record the state at this step, then advance
            st.life.s_m.append(st.s)
            st.life.v_mps.append(st.v)
        obs = _obstacles(states, t_s)
        for st in states:
            if st.life.info.kind == Kind.PEDESTRIAN:
                _walk(st, states, t_s, dt_s)
            else:
                _drive(st, obs, t_s, dt_s)
        for slot, st in list(active.items()):
            st.place()
            if st.s >= st.life.route.path.length_m - 0.5:
                del active[slot]
                respawn_at[slot] = step + 1 + round(float(rng.uniform(0.5, 4.0)) / dt_s)
        ego.place()
    return SimResult(lives=tuple(spawner.lives), slot_of=tuple(spawner.slot_of), ego=ego.life)
