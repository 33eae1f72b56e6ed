"""Compact per-track storage of filtered states (numpy rows, amortised growth).

A live track appends one row a frame; ``Track``/``TrackState`` values are
built only when a caller asks for them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from tracking.types import FloatArray, Keypoints, TrackState

# Row layout (all in map): position (m), velocity (m/s), heading (rad, rad/s),
# size (m), height of the box centre (m), 1.0 if updated else 0.0, then the
# 4x4 covariance of (x, y, vx, vy) row-major.
X, Y, VX, VY, YAW, YAW_RATE, LENGTH, WIDTH, HEIGHT, Z, UPDATED = range(11)
COV0 = 11
NCOL = COV0 + 16

IntArray = npt.NDArray[np.int64]


class TrackBuffer:
    """Growing arrays of one track's states, oldest first."""

    __slots__ = ("kps", "n", "rows", "t_ns")

    def __init__(self, capacity: int = 16) -> None:
        self.t_ns: IntArray = np.empty(capacity, dtype=np.int64)
        self.rows: FloatArray = np.empty((capacity, NCOL))
        self.kps: list[Keypoints | None] = []
        self.n = 0

    def append(self, t_ns: int, row: FloatArray, kp: Keypoints | None) -> None:
        """Add one state (``row`` laid out as the module's columns)."""
        if self.n == self.t_ns.shape[0]:
            cap = 2 * self.n
            t = np.empty(cap, dtype=np.int64)
            t[: self.n] = self.t_ns
            rows = np.empty((cap, NCOL))
            rows[: self.n] = self.rows
            self.t_ns, self.rows = t, rows
        self.t_ns[self.n] = t_ns
        self.rows[self.n] = row
        self.kps.append(kp)
        self.n += 1

    def trim_coasted_tail(self) -> None:
        """Drop the trailing predicted-only states (a track that ends was not seen there)."""
        n = self.n
        while n > 1 and self.rows[n - 1, UPDATED] == 0.0:
            n -= 1
        self.n = n
        del self.kps[n:]

    def view(self) -> tuple[IntArray, FloatArray]:
        """The stored stamps [n] and rows [n, NCOL] (views, do not modify)."""
        return self.t_ns[: self.n], self.rows[: self.n]

    def state(self, i: int) -> TrackState:
        """State ``i`` as a ``TrackState``."""
        return _row_state(int(self.t_ns[i]), self.rows[i].tolist(), self.kps[i])

    def to_states(self, since_ns: int | None = None) -> tuple[TrackState, ...]:
        """The states (those at or after ``since_ns`` if given) as ``TrackState`` values."""
        i = 0 if since_ns is None else int(np.searchsorted(self.t_ns[: self.n], since_ns))
        return tuple(
            _row_state(t, row, kp)
            for t, row, kp in zip(
                self.t_ns[i : self.n].tolist(),
                self.rows[i : self.n].tolist(),
                self.kps[i:],
                strict=True,
            )
        )


def _row_state(t_ns: int, r: list[float], kp: Keypoints | None) -> TrackState:
    return TrackState(
        t_ns=t_ns,
        x_m=r[X],
        y_m=r[Y],
        vx_mps=r[VX],
        vy_mps=r[VY],
        yaw_rad=r[YAW],
        length_m=r[LENGTH],
        width_m=r[WIDTH],
        height_m=r[HEIGHT],
        z_m=r[Z],
        yaw_rate_rps=r[YAW_RATE],
        keypoints=kp,
        position_cov_m2=(r[COV0], r[COV0 + 1], r[COV0 + 5]),
        updated=r[UPDATED] != 0.0,
        state_cov=tuple(r[COV0:]),
    )


def states_to_arrays(
    states: Sequence[TrackState],
) -> tuple[IntArray, FloatArray, list[Keypoints | None]]:
    """Stamps [n], rows [n, NCOL] and keypoints of ``TrackState`` values.

    A state without ``state_cov`` gets its position covariance and zero
    velocity covariance.
    """
    n = len(states)
    t = np.fromiter((s.t_ns for s in states), dtype=np.int64, count=n)
    rows = np.zeros((n, NCOL))
    for i, s in enumerate(states):
        rows[i, :COV0] = (
            s.x_m,
            s.y_m,
            s.vx_mps,
            s.vy_mps,
            s.yaw_rad,
            s.yaw_rate_rps,
            s.length_m,
            s.width_m,
            s.height_m,
            s.z_m,
            1.0 if s.updated else 0.0,
        )
        if len(s.state_cov) == 16:
            rows[i, COV0:] = s.state_cov
        else:
            xx, xy, yy = s.position_cov_m2
            rows[i, COV0], rows[i, COV0 + 1], rows[i, COV0 + 4], rows[i, COV0 + 5] = xx, xy, xy, yy
    return t, rows, [s.keypoints for s in states]
