"""Planar paths (polylines sampled by arc length) that the scenario's agents follow.

Frame: ``map`` (x east, y north), metres; headings in radians from +x,
counter-clockwise, stored unwrapped along the path so they interpolate.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from tracking.types import FloatArray

DS_M = 0.25  # sampling step along a path (m)


@dataclass(frozen=True, eq=False)
class Path:
    """A path sampled every ~``DS_M`` metres.

    Attributes:
        xy_m: [P, 2] points in map.
        s_m: [P] arc length at each point (non-decreasing; equal at a sharp corner).
        heading_rad: [P] unwrapped tangent heading.
        curvature_1pm: [P] signed curvature (1/m, positive = turning left).
    """

    xy_m: FloatArray
    s_m: FloatArray
    heading_rad: FloatArray
    curvature_1pm: FloatArray

    @property
    def length_m(self) -> float:
        return float(self.s_m[-1])

    @cached_property
    def _table(self) -> FloatArray:
        # [P, 4] x, y, heading, curvature: interpolated together
        return np.stack(
            [self.xy_m[:, 0], self.xy_m[:, 1], self.heading_rad, self.curvature_1pm], axis=-1
        )

    def at(self, s_m: FloatArray | float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Position [.., 2], heading and curvature at arc length(s) (clamped to the path).

        At a sharp corner (two samples with the same arc length) the value after
        the corner is returned.
        """
        s = np.minimum(np.maximum(np.asarray(s_m, dtype=np.float64), 0.0), self.length_m)
        hi = np.minimum(
            np.maximum(np.searchsorted(self.s_m, s, side="right"), 1), len(self.s_m) - 1
        )
        lo = hi - 1
        span = self.s_m[hi] - self.s_m[lo]
        w = np.where(span > 0, (s - self.s_m[lo]) / np.where(span > 0, span, 1.0), 1.0)
        tab = self._table
        out = tab[lo] + w[..., None] * (tab[hi] - tab[lo])
        return out[..., :2], out[..., 2], out[..., 3]

    @cached_property
    def _s_list(self) -> list[float]:
        return self.s_m.tolist()

    def at_scalar(self, s_m: float) -> tuple[float, float, float, float]:
        """x, y, heading, curvature at one arc length (as :meth:`at`, without arrays)."""
        s_list = self._s_list
        s = min(max(s_m, 0.0), s_list[-1])
        hi = min(max(bisect.bisect_right(s_list, s), 1), len(s_list) - 1)
        lo = hi - 1
        span = s_list[hi] - s_list[lo]
        w = (s - s_list[lo]) / span if span > 0 else 1.0
        a, b = self._table[lo], self._table[hi]
        return (
            float(a[0] + w * (b[0] - a[0])),
            float(a[1] + w * (b[1] - a[1])),
            float(a[2] + w * (b[2] - a[2])),
            float(a[3] + w * (b[3] - a[3])),
        )

    def offset(self, lateral_m: float) -> Path:
        """The same path shifted sideways (positive = to the left)."""
        nx, ny = -np.sin(self.heading_rad), np.cos(self.heading_rad)
        xy = self.xy_m + lateral_m * np.stack([nx, ny], axis=-1)
        seg = np.hypot(*np.diff(xy, axis=0).T)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        kappa = self.curvature_1pm / np.maximum(1e-3, 1.0 - lateral_m * self.curvature_1pm)
        return Path(xy_m=xy, s_m=s, heading_rad=self.heading_rad.copy(), curvature_1pm=kappa)


class PathBuilder:
    """Builds a :class:`Path` from straight lines and circular arcs, in order."""

    def __init__(self, x_m: float, y_m: float, heading_rad: float) -> None:
        self._pts: list[tuple[float, float, float, float, float]] = [
            (x_m, y_m, heading_rad, 0.0, 0.0)
        ]

    @property
    def s_m(self) -> float:
        """Arc length built so far."""
        return self._pts[-1][3]

    @property
    def pose(self) -> tuple[float, float, float]:
        x, y, h, _, _ = self._pts[-1]
        return x, y, h

    def line(self, length_m: float) -> PathBuilder:
        """Go straight on for ``length_m``."""
        x0, y0, h, s0, _ = self._pts[-1]
        n = max(1, math.ceil(length_m / DS_M))
        for i in range(1, n + 1):
            d = length_m * i / n
            self._pts.append((x0 + d * math.cos(h), y0 + d * math.sin(h), h, s0 + d, 0.0))
        return self

    def line_to(self, x_m: float, y_m: float) -> PathBuilder:
        """Turn on the spot (a sharp corner) towards a point, then go straight to it."""
        x0, y0, h, s0, _ = self._pts[-1]
        target = math.atan2(y_m - y0, x_m - x0)
        h_new = h + math.remainder(target - h, math.tau)
        if abs(h_new - h) > 1e-9:
            self._pts.append((x0, y0, h_new, s0, 0.0))
        return self.line(math.hypot(x_m - x0, y_m - y0))

    def arc(self, radius_m: float, angle_rad: float) -> PathBuilder:
        """Follow a circle of ``radius_m`` through ``angle_rad`` (positive = left turn)."""
        x0, y0, h0, s0, _ = self._pts[-1]
        side = 1.0 if angle_rad > 0 else -1.0
        cx, cy = x0 - side * radius_m * math.sin(h0), y0 + side * radius_m * math.cos(h0)
        length = radius_m * abs(angle_rad)
        n = max(2, math.ceil(length / DS_M))
        kappa = side / radius_m
        for i in range(1, n + 1):
            h = h0 + angle_rad * i / n
            x = cx + side * radius_m * math.sin(h)
            y = cy - side * radius_m * math.cos(h)
            self._pts.append((x, y, h, s0 + length * i / n, kappa))
        return self

    def build(self) -> Path:
        arr = np.array(self._pts, dtype=np.float64)
        kappa = arr[:, 4].copy()
        kappa[:-1] = np.where(arr[1:, 4] != 0.0, arr[1:, 4], kappa[:-1])  # arc starts curved
        return Path(xy_m=arr[:, :2], s_m=arr[:, 3], heading_rad=arr[:, 2], curvature_1pm=kappa)


def polyline(points: list[tuple[float, float]], radii_m: list[float]) -> Path:
    """A walking path through ``points`` with each interior corner rounded.

    Args:
        points: waypoints in map (m).
        radii_m: one rounding radius per interior corner; 0 gives a sharp corner
            (the walker turns on the spot there).
    """
    if len(radii_m) != len(points) - 2:
        raise ValueError("need one radius per interior corner")
    (x0, y0), (x1, y1) = points[0], points[1]
    b = PathBuilder(x0, y0, math.atan2(y1 - y0, x1 - x0))
    for i in range(1, len(points) - 1):
        (xa, ya), (xb, yb), (xc, yc) = points[i - 1], points[i], points[i + 1]
        h_in = math.atan2(yb - ya, xb - xa)
        turn = math.remainder(math.atan2(yc - yb, xc - xb) - h_in, math.tau)
        r = radii_m[i - 1]
        cut = r * math.tan(abs(turn) / 2) if r > 0 and abs(turn) > 1e-6 else 0.0
        b.line_to(xb - cut * math.cos(h_in), yb - cut * math.sin(h_in))
        if cut > 0:
            b.arc(r, turn)
    b.line_to(*points[-1])
    return b.build()
