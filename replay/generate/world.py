"""The urban intersection: roads, lanes, crosswalks, signals and the routes through it.

Frame ``map``: the intersection centre is the origin, x east, y north (m).
Two two-way roads cross at the origin, two lanes each way (right-hand
traffic), each arm ``ARM_LENGTH_M`` long. Arms are numbered
0 south, 1 east, 2 north, 3 west (arm k is arm 0 turned by k × 90°
counter-clockwise). Each arm has a stop line ``STOP_R_M`` from the centre, a
crosswalk centred ``CROSSWALK_R_M`` from it, and a sidewalk on each side
``SIDEWALK_OFFSET_M`` from the road centre line.

Signals cycle through four phases (through+right traffic of the
north–south road, its left turns, then the same for east–west), each
followed by an all-red gap; pedestrians may start crossing an arm while the
through traffic parallel to their walk has green.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from replay.generate.paths import Path, PathBuilder, polyline

ARM_LENGTH_M = 120.0
PED_ARM_LENGTH_M = 55.0
LANE_WIDTH_M = 3.5
LANE_OFFSETS_M = (1.75, 5.25)  # left, right lane centre from the road centre line
ROAD_HALF_WIDTH_M = 7.0
STOP_R_M = 14.0
CROSSWALK_R_M = 10.5
CROSSWALK_HALF_WIDTH_M = 2.0
SIDEWALK_OFFSET_M = 10.5
UTURN_RADIUS_M = 5.25

Maneuver = Literal["straight_left", "straight_right", "left", "right"]
Group = Literal["NS", "EW"]
Kind = Literal["through", "left"]

# (group, kind) of each green phase, its green time, then an all-red gap.
PHASES: tuple[tuple[Group, Kind, float], ...] = (
    ("NS", "through", 12.0),
    ("NS", "left", 6.0),
    ("EW", "through", 12.0),
    ("EW", "left", 6.0),
)
ALL_RED_S = 2.0
CYCLE_S = sum(p[2] + ALL_RED_S for p in PHASES)
PED_START_CUTOFF_S = 4.0  # no new crossing in the last seconds of the walk phase


def _rot(k: int) -> tuple[float, float]:
    a = k * math.pi / 2
    return math.cos(a), math.sin(a)


def arm_direction(k: int) -> tuple[float, float]:
    """Unit vector from the centre out along arm k."""
    c, s = _rot(k)
    return (s, -c)  # arm 0 points to -y (south); rotate (0, -1) by k * 90 deg


def _to_arm(k: int, x: float, y: float) -> tuple[float, float]:
    # canonical (arm 0) coordinates -> arm k: rotate by k * 90 deg about the centre
    c, s = _rot(k)
    return c * x - s * y, s * x + c * y


def group_of(k: int) -> Group:
    """Signal group of the traffic entering from arm k."""
    return "NS" if k % 2 == 0 else "EW"


def phase_at(t_s: float) -> tuple[Group, Kind, float] | None:
    """The green phase at ``t_s`` and the seconds left in it; None in an all-red gap."""
    t = t_s % CYCLE_S
    for group, kind, green in PHASES:
        if t < green:
            return group, kind, green - t
        t -= green
        if t < ALL_RED_S:
            return None
        t -= ALL_RED_S
    return None


def vehicle_green(t_s: float, group: Group, kind: Kind) -> bool:
    ph = phase_at(t_s)
    return ph is not None and ph[0] == group and ph[1] == kind


def crosswalk_walk(t_s: float, arm: int) -> bool:
    """May a pedestrian start crossing arm ``arm`` now?"""
    ph = phase_at(t_s)
    parallel: Group = "EW" if arm % 2 == 0 else "NS"  # crossing arm 0 walks along x
    return (
        ph is not None and ph[0] == parallel and ph[1] == "through" and (ph[2] > PED_START_CUTOFF_S)
    )


@dataclass(frozen=True, eq=False)
class SignalStop:
    """A stop line on a route: the arc length where the vehicle front must halt."""

    s_m: float
    group: Group
    kind: Kind


@dataclass(frozen=True, eq=False)
class Route:
    """A path plus the signal stops along it."""

    path: Path
    stops: tuple[SignalStop, ...]


def _canonical_vehicle(maneuver: Maneuver, start_r: float) -> tuple[Path, Kind]:
    # Entering from arm 0 (south) heading north, x = lane offset.
    left, right = LANE_OFFSETS_M
    if maneuver in ("straight_left", "straight_right"):
        x = left if maneuver == "straight_left" else right
        return PathBuilder(x, -start_r, math.pi / 2).line(start_r + ARM_LENGTH_M).build(), "through"
    if maneuver == "right":
        b = PathBuilder(right, -start_r, math.pi / 2).line(start_r - STOP_R_M)
        b.arc(STOP_R_M - right, -math.pi / 2).line(ARM_LENGTH_M - STOP_R_M)
        return b.build(), "through"
    b = PathBuilder(left, -start_r, math.pi / 2).line(start_r - STOP_R_M)
    b.arc(STOP_R_M + left, math.pi / 2).line(ARM_LENGTH_M - STOP_R_M)
    return b.build(), "left"


def _rotate_path(path: Path, k: int) -> Path:
    c, s = _rot(k)
    xy = path.xy_m @ np.array([[c, s], [-s, c]])
    return Path(
        xy_m=xy,
        s_m=path.s_m,
        heading_rad=path.heading_rad + k * math.pi / 2,
        curvature_1pm=path.curvature_1pm,
    )


def vehicle_route(arm: int, maneuver: Maneuver, lateral_m: float = 0.0) -> Route:
    """The route entering from ``arm`` at the arm's end and leaving on another arm's end.

    ``lateral_m`` shifts it sideways (negative = towards the right kerb, for cyclists).
    """
    path, kind = _canonical_vehicle(maneuver, ARM_LENGTH_M)
    if lateral_m:
        path = path.offset(lateral_m)
    stop = SignalStop(s_m=ARM_LENGTH_M - STOP_R_M, group=group_of(arm), kind=kind)
    return Route(path=_rotate_path(path, arm), stops=(stop,))


def ego_route(laps: int, start_r: float = 60.0) -> Route:
    """The ego's loop: north through the intersection, U-turn, back south, U-turn, repeat."""
    right = LANE_OFFSETS_M[1]
    b = PathBuilder(right, -start_r, math.pi / 2).line(start_r + ARM_LENGTH_M)
    stops = [SignalStop(s_m=start_r - STOP_R_M, group="NS", kind="through")]
    for _ in range(laps):
        b.arc(UTURN_RADIUS_M, math.pi)
        s0 = b.s_m
        b.line(2 * ARM_LENGTH_M)
        stops.append(SignalStop(s_m=s0 + ARM_LENGTH_M - STOP_R_M, group="NS", kind="through"))
        b.arc(UTURN_RADIUS_M, math.pi)
        s0 = b.s_m
        b.line(2 * ARM_LENGTH_M)
        stops.append(SignalStop(s_m=s0 + ARM_LENGTH_M - STOP_R_M, group="NS", kind="through"))
    return Route(path=b.build(), stops=tuple(stops))


def corner(q: int) -> tuple[float, float]:
    """Sidewalk corner q, between arm q and arm q + 1."""
    (ax, ay), (bx, by) = arm_direction(q), arm_direction(q + 1)
    return SIDEWALK_OFFSET_M * (ax + bx), SIDEWALK_OFFSET_M * (ay + by)


def sidewalk_end(q: int, along_next: bool) -> tuple[float, float]:
    """Far end of the sidewalk that leaves corner q along arm q (or arm q + 1)."""
    arm, side = (q + 1, q) if along_next else (q, q + 1)
    (ax, ay), (sx, sy) = arm_direction(arm), arm_direction(side)
    return (
        PED_ARM_LENGTH_M * ax + SIDEWALK_OFFSET_M * sx,
        PED_ARM_LENGTH_M * ay + SIDEWALK_OFFSET_M * sy,
    )


@dataclass(frozen=True, eq=False)
class WalkRoute:
    """A pedestrian route with the places it must wait for the walk signal.

    ``crossings`` holds (arc length where the walker waits, just before the kerb
    corner where the path turns onto the crosswalk, crossed arm) in order.
    """

    path: Path
    crossings: tuple[tuple[float, int], ...]


def walk_route(rng: np.random.Generator) -> WalkRoute:
    """A random walk: along a sidewalk to a corner, 0–2 crossings, out along a sidewalk."""
    q = int(rng.integers(4))
    pts = [sidewalk_end(q, bool(rng.integers(2))), corner(q)]
    radii: list[float] = []
    crossed: list[int] = []
    n_cross = int(rng.choice([0, 1, 1, 1, 2, 2]))
    for _ in range(n_cross):
        forward = bool(rng.integers(2))  # cross arm q + 1 to corner q + 1, else arm q
        arm, q_next = (q + 1, q + 1) if forward else (q, q - 1)
        if crossed and crossed[-1] == arm % 4:
            break  # never straight back over the same arm
        q = q_next
        radii.append(0.0)  # stop and turn at the kerb
        crossed.append(arm % 4)
        pts.append(corner(q % 4))
    q %= 4
    exits = [
        e
        for e in (sidewalk_end(q, True), sidewalk_end(q, False))
        if not _on_segment(e, pts[-2], pts[-1])
    ]
    pts.append(exits[int(rng.integers(len(exits)))])
    radii.append(1.2)  # round the last corner
    path = polyline(pts, radii)
    crossings = []
    for i, arm in enumerate(crossed):
        cx, cy = pts[1 + i]
        j = int(np.argmin(np.hypot(path.xy_m[:, 0] - cx, path.xy_m[:, 1] - cy)))
        crossings.append((float(path.s_m[j]) - 0.05, arm))  # just before the kerb corner
    return WalkRoute(path=path, crossings=tuple(crossings))


def _on_segment(p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> bool:
    # is p in the direction we just came from (a U-turn back along the same sidewalk)?
    (px, py), (ax, ay), (bx, by) = p, a, b
    return (px - bx) * (ax - bx) + (py - by) * (ay - by) > 0 and abs(
        (px - bx) * (ay - by) - (py - by) * (ax - bx)
    ) < 1e-6


def in_crosswalk(xy_m: np.ndarray, arm: int) -> np.ndarray:
    """Mask of points [.., 2] inside arm ``arm``'s crosswalk (road part only)."""
    ux, uy = arm_direction(arm)
    along = xy_m[..., 0] * ux + xy_m[..., 1] * uy
    across = -xy_m[..., 0] * uy + xy_m[..., 1] * ux
    return (np.abs(along - CROSSWALK_R_M) < CROSSWALK_HALF_WIDTH_M) & (
        np.abs(across) < ROAD_HALF_WIDTH_M + 0.5
    )
