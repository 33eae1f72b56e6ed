"""Ego poses in ``map`` over time, and the ``base_link -> map`` move of detections.

The pose at a detection stamp is interpolated between the two poses around
it (linear in position, shortest way in yaw). With poses on one side only,
the nearest one is used if it lies within the tolerance; nothing is
extrapolated beyond it.
"""

from __future__ import annotations

import bisect
import enum
import math
from dataclasses import dataclass

from tracking.types import EgoPose


class PoseLookup(enum.Enum):
    """How a pose at a stamp was found."""

    INTERPOLATED = "interpolated"
    NEAREST = "nearest"  # poses on one side only, the nearest within tolerance
    MISSING = "missing"  # no pose within tolerance


@dataclass(frozen=True, slots=True)
class Pose2D:
    """A planar pose of ``base_link`` in ``map`` (m, rad)."""

    x_m: float
    y_m: float
    z_m: float
    yaw_rad: float


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class PoseBuffer:
    """Time-ordered ego poses with interpolated lookup and bounded memory.

    Args:
        tolerance_s: largest distance in time from a stamp to a usable pose.
        keep_s: poses older than this behind the newest pose are dropped
            (at least the two newest are always kept).
    """

    def __init__(self, tolerance_s: float, keep_s: float) -> None:
        self._tol_ns = round(tolerance_s * 1e9)
        self._keep_ns = round(keep_s * 1e9)
        self._t: list[int] = []
        self._poses: list[Pose2D] = []

    def __len__(self) -> int:
        return len(self._t)

    def add(self, pose: EgoPose) -> str | None:
        """Store a pose; returns why it was refused or noted (a stats key) or None. A pose
        older than the newest is put in its place (``late_poses``: used all the same)."""
        vals = (pose.x_m, pose.y_m, pose.z_m, pose.yaw_rad)
        if not all(math.isfinite(v) for v in vals):
            return "nonfinite_poses"
        if self._t and pose.t_ns == self._t[-1]:
            return "duplicate_poses"
        p = Pose2D(pose.x_m, pose.y_m, pose.z_m, pose.yaw_rad)
        if self._t and pose.t_ns < self._t[-1]:  # arrived late (its log time out of place)
            i = bisect.bisect_left(self._t, pose.t_ns)
            if self._t[i] == pose.t_ns:
                return "duplicate_poses"
            self._t.insert(i, pose.t_ns)
            self._poses.insert(i, p)
            return "late_poses"
        self._t.append(pose.t_ns)
        self._poses.append(p)
        self._prune(pose.t_ns - self._keep_ns)
        return None

    def _prune(self, oldest_ns: int) -> None:
        cut = bisect.bisect_left(self._t, oldest_ns)
        cut = min(cut, len(self._t) - 2)
        if cut > 64:  # amortise the list shift
            del self._t[:cut]
            del self._poses[:cut]

    def lookup(self, t_ns: int) -> tuple[Pose2D | None, PoseLookup]:
        """The pose of ``base_link`` in ``map`` at ``t_ns``, and how it was found."""
        i = bisect.bisect_left(self._t, t_ns)
        n = len(self._t)
        if i < n and self._t[i] == t_ns:
            return self._poses[i], PoseLookup.INTERPOLATED
        if 0 < i < n:
            t0, t1 = self._t[i - 1], self._t[i]
            if min(t_ns - t0, t1 - t_ns) > self._tol_ns:
                return None, PoseLookup.MISSING
            a = (t_ns - t0) / (t1 - t0)
            p0, p1 = self._poses[i - 1], self._poses[i]
            return (
                Pose2D(
                    p0.x_m + a * (p1.x_m - p0.x_m),
                    p0.y_m + a * (p1.y_m - p0.y_m),
                    p0.z_m + a * (p1.z_m - p0.z_m),
                    _wrap(p0.yaw_rad + a * _wrap(p1.yaw_rad - p0.yaw_rad)),
                ),
                PoseLookup.INTERPOLATED,
            )
        j = i - 1 if i == n else i  # the only neighbour side
        if n == 0 or abs(self._t[j] - t_ns) > self._tol_ns:
            return None, PoseLookup.MISSING
        return self._poses[j], PoseLookup.NEAREST
