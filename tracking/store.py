"""Compact per-track storage of filtered states (numpy rows, amortised growth).

A track's states (a finished track, or a standalone one) live in a
:class:`TrackBuffer`; the live tracks of a tracker share a
:class:`tracking.framestore.FrameStore` of the same rows. ``Track`` and
``TrackState`` values are built only when a caller asks for them. Keypoints
are stored as arrays too (``[n, 9, 3]`` points, ``[n, 9]`` confidences and a
per-state flag), not as one ``Keypoints`` object per state: a long-lived track
holds thousands of states.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from tracking.keypoints import frozen_keypoints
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

# Wide row (:class:`FrameStore`): the row above, then the keypoints in map (m), [9, 3]
# row-major, their confidences [9] and the ``KP_*`` flag (as a float).
KP_XYZ = NCOL
KP_CONF = KP_XYZ + 3 * NUM_KEYPOINTS
KP_FLAG = KP_CONF + NUM_KEYPOINTS
WIDE = KP_FLAG + 1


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

    @classmethod
    def of_wide(cls, t_ns: IntArray, wide: FloatArray) -> TrackBuffer:
        """A buffer of copies of stamps [n] and wide rows [n, WIDE] (:class:`FrameStore`)."""
        n = len(t_ns)
        buf = cls(capacity=max(n, 1))
        buf.t_ns[:n] = t_ns
        buf.rows[:n] = wide[:, :NCOL]
        buf.kp_xyz[:n] = wide[:, KP_XYZ:KP_CONF].reshape(n, NUM_KEYPOINTS, 3)
        buf.kp_conf[:n] = wide[:, KP_CONF:KP_FLAG]
        buf.kp_flag[:n] = wide[:, KP_FLAG]
        buf.n = n
        return buf

    def append_wide(self, t_ns: int, wide: FloatArray) -> None:
        """Add one state given as a wide row [WIDE] (:class:`FrameStore` layout)."""
        n = self.n
        if n == self.t_ns.shape[0]:
            self._grow()
        self.t_ns[n] = t_ns
        self.rows[n] = wide[:NCOL]
        self.kp_xyz[n] = wide[KP_XYZ:KP_CONF].reshape(NUM_KEYPOINTS, 3)
        self.kp_conf[n] = wide[KP_CONF:KP_FLAG]
        self.kp_flag[n] = wide[KP_FLAG]
        self.n = n + 1

    def copy(self, since_ns: int | None = None) -> TrackBuffer:
        """A copy holding the states (at or after ``since_ns`` if given)."""
        n = self.n
        i = 0 if since_ns is None else int(np.searchsorted(self.t_ns[:n], since_ns))
        out = TrackBuffer(capacity=max(n - i, 1))
        for name in ("t_ns", "rows", "kp_xyz", "kp_conf", "kp_flag"):
            getattr(out, name)[: n - i] = getattr(self, name)[i:n]
        out.n = n - i
        return out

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
        """The states (those at or after ``since_ns`` if given) as ``TrackState`` values.

        Their keypoints are read-only rows of one copy (what :meth:`keypoints` gives each).
        """
        n = self.n
        i = 0 if since_ns is None else int(np.searchsorted(self.t_ns[:n], since_ns))
        flags = self.kp_flag[i:n].tolist()
        kps: list[Keypoints | None] = [None] * (n - i)
        if any(flags):
            xyz, conf = self.kp_xyz[i:n].copy(), self.kp_conf[i:n].copy()
            xyz.setflags(write=False)
            conf.setflags(write=False)
            for k, flag in enumerate(flags):
                if flag != KP_NONE:
                    kps[k] = frozen_keypoints(xyz[k], conf[k], flag == KP_DERIVED)
        return tuple(map(_row_state, self.t_ns[i:n].tolist(), self.rows[i:n].tolist(), kps))


def _row_state(t_ns: int, r: list[float], kp: Keypoints | None) -> TrackState:
    return new_state(
        t_ns,
        r[X],
        r[Y],
        r[VX],
        r[VY],
        r[YAW],
        r[LENGTH],
        r[WIDTH],
        r[HEIGHT],
        r[Z],
        r[YAW_RATE],
        kp,
        (r[COV0], r[COV0 + 1], r[COV0 + 5]),
        r[UPDATED] != 0.0,
        tuple(r[COV0:]),
    )


def new_state(
    t_ns: int,
    x_m: float,
    y_m: float,
    vx_mps: float,
    vy_mps: float,
    yaw_rad: float,
    length_m: float,
    width_m: float,
    height_m: float,
    z_m: float,
    yaw_rate_rps: float,
    keypoints: Keypoints | None,
    position_cov_m2: tuple[float, float, float],
    updated: bool,
    state_cov: tuple[float, ...],
) -> TrackState:
    """``TrackState(...)`` (every field, in order), for hot paths.

    The fields are set through their slots' descriptors, as the frozen class's
    ``__init__`` does (it has no checks), without its keyword handling.
    """
    s = _new(TrackState)
    _SET_T(s, t_ns)
    _SET_X(s, x_m)
    _SET_Y(s, y_m)
    _SET_VX(s, vx_mps)
    _SET_VY(s, vy_mps)
    _SET_YAW(s, yaw_rad)
    _SET_L(s, length_m)
    _SET_W(s, width_m)
    _SET_H(s, height_m)
    _SET_Z(s, z_m)
    _SET_YAW_RATE(s, yaw_rate_rps)
    _SET_KP(s, keypoints)
    _SET_POS_COV(s, position_cov_m2)
    _SET_UPDATED(s, updated)
    _SET_COV(s, state_cov)
    return s


def _setter(name: str) -> Callable[[TrackState, object], None]:
    return TrackState.__dict__[name].__set__


_new = object.__new__
_SET_T, _SET_X, _SET_Y, _SET_VX, _SET_VY = map(_setter, ("t_ns", "x_m", "y_m", "vx_mps", "vy_mps"))
_SET_YAW, _SET_L, _SET_W, _SET_H = map(_setter, ("yaw_rad", "length_m", "width_m", "height_m"))
_SET_Z, _SET_YAW_RATE, _SET_KP = map(_setter, ("z_m", "yaw_rate_rps", "keypoints"))
_SET_POS_COV, _SET_UPDATED, _SET_COV = map(_setter, ("position_cov_m2", "updated", "state_cov"))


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
    if not n:
        return t, rows, []
    rows[:, :COV0] = [
        (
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
        for s in states
    ]
    covs = [s.state_cov for s in states]
    if all(len(c) == 16 for c in covs):
        rows[:, COV0:] = covs
    else:
        for i, s in enumerate(states):
            if len(s.state_cov) == 16:
                rows[i, COV0:] = s.state_cov
            else:
                xx, xy, yy = s.position_cov_m2
                rows[i, COV0], rows[i, COV0 + 1] = xx, xy
                rows[i, COV0 + 4], rows[i, COV0 + 5] = xy, yy
    return t, rows, [s.keypoints for s in states]
