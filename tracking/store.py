"""Compact per-track storage of filtered states (numpy rows, amortised growth).

A live track appends one row a frame; ``Track``/``TrackState`` values are
built only when a caller asks for them. Keypoints are stored as arrays too
(``[n, 9, 3]`` points, ``[n, 9]`` confidences and a per-state flag), not as one
``Keypoints`` object per state: a long-lived track holds thousands of states.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from tracking.types import NUM_KEYPOINTS, FloatArray, Keypoints, TrackState

# Row layout (all in map): position (m), velocity (m/s), heading (rad, rad/s),
# size (m), height of the box centre (m), 1.0 if updated else 0.0, then the
# 4x4 covariance of (x, y, vx, vy) row-major.
X, Y, VX, VY, YAW, YAW_RATE, LENGTH, WIDTH, HEIGHT, Z, UPDATED = range(11)
COV0 = 11
NCOL = COV0 + 16

IntArray = npt.NDArray[np.int64]
Int8Array = npt.NDArray[np.int8]

# Per-state keypoint flag: none stored, observed, derived (geometric proxies).
KP_NONE, KP_OBSERVED, KP_DERIVED = 0, 1, 2


class TrackBuffer:
    """Growing arrays of one track's states, oldest first.

    Attributes:
        t_ns: [capacity] stamps (first ``n`` used).
        rows: [capacity, NCOL] states laid out as the module's columns.
        kp_xyz: [capacity, 9, 3] keypoints in map (m), zeros where none.
        kp_conf: [capacity, 9] keypoint confidences, zeros where none.
        kp_flag: [capacity] ``KP_NONE`` / ``KP_OBSERVED`` / ``KP_DERIVED``.
        n: number of stored states.
    """

    __slots__ = ("kp_conf", "kp_flag", "kp_xyz", "n", "rows", "t_ns")

    def __init__(self, capacity: int = 16) -> None:
        self.t_ns: IntArray = np.empty(capacity, dtype=np.int64)
        self.rows: FloatArray = np.empty((capacity, NCOL))
        self.kp_xyz: FloatArray = np.zeros((capacity, NUM_KEYPOINTS, 3))
        self.kp_conf: FloatArray = np.zeros((capacity, NUM_KEYPOINTS))
        self.kp_flag: Int8Array = np.zeros(capacity, dtype=np.int8)
        self.n = 0

    def _grow(self) -> None:
        n, cap = self.n, 2 * max(self.n, 1)
        for name in ("t_ns", "rows", "kp_xyz", "kp_conf", "kp_flag"):
            old = getattr(self, name)
            new = np.zeros((cap, *old.shape[1:]), dtype=old.dtype)
            new[:n] = old[:n]
            setattr(self, name, new)

    def append(self, t_ns: int, row: FloatArray, kp: Keypoints | None) -> None:
        """Add one state (``row`` laid out as the module's columns)."""
        n = self.n
        if n == self.t_ns.shape[0]:
            self._grow()
        self.t_ns[n] = t_ns
        self.rows[n] = row
        if kp is not None:
            self.kp_xyz[n] = kp.xyz_m
            self.kp_conf[n] = kp.confidence
            self.kp_flag[n] = KP_DERIVED if kp.derived else KP_OBSERVED
        else:  # a slot may hold a dropped state's keypoints (after a trim)
            self.kp_xyz[n] = 0.0
            self.kp_conf[n] = 0.0
            self.kp_flag[n] = KP_NONE
        self.n = n + 1

    def trim_coasted_tail(self) -> None:
        """Drop the trailing predicted-only states (a track that ends was not seen there)."""
        n = self.n
        while n > 1 and self.rows[n - 1, UPDATED] == 0.0:
            n -= 1
        self.n = n

    def drop_before(self, t_ns: int, slack: int = 32) -> None:
        """Drop the states older than ``t_ns``, keeping the newest one at least.

        Compacts only once ``slack`` states are due (amortised), so a few old
        states may stay a while.
        """
        n, slack = self.n, max(slack, 1)
        if n <= slack or self.t_ns[slack - 1] >= t_ns:
            return  # fewer than ``slack`` states are due
        k = min(int(np.searchsorted(self.t_ns[:n], t_ns)), n - 1)
        for a in (self.t_ns, self.rows, self.kp_xyz, self.kp_conf, self.kp_flag):
            a[: n - k] = a[k:n]
        self.n = n - k

    def view(self) -> tuple[IntArray, FloatArray]:
        """The stored stamps [n] and rows [n, NCOL] (views, do not modify)."""
        return self.t_ns[: self.n], self.rows[: self.n]

    def keypoints_view(self) -> tuple[FloatArray, FloatArray, Int8Array]:
        """The stored keypoints [n, 9, 3], confidences [n, 9] and flags [n] (views)."""
        n = self.n
        return self.kp_xyz[:n], self.kp_conf[:n], self.kp_flag[:n]

    def keypoints(self, i: int) -> Keypoints | None:
        """Keypoints of state ``i`` (a new ``Keypoints`` value), or None."""
        flag = int(self.kp_flag[i])
        if flag == KP_NONE:
            return None
        return Keypoints(self.kp_xyz[i], self.kp_conf[i], flag == KP_DERIVED)

    def state(self, i: int) -> TrackState:
        """State ``i`` as a ``TrackState``."""
        return _row_state(int(self.t_ns[i]), self.rows[i].tolist(), self.keypoints(i))

    def to_states(self, since_ns: int | None = None) -> tuple[TrackState, ...]:
        """The states (those at or after ``since_ns`` if given) as ``TrackState`` values."""
        i = 0 if since_ns is None else int(np.searchsorted(self.t_ns[: self.n], since_ns))
        return tuple(
            _row_state(t, row, self.keypoints(k))
            for k, t, row in zip(
                range(i, self.n),
                self.t_ns[i : self.n].tolist(),
                self.rows[i : self.n].tolist(),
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
