"""The filter states of every live track, stacked by row, and their per-class noise.

Row ``i`` holds one track: constant-velocity position filter ``x`` [N, 4]
(x, y in map (m), vx, vy (m/s)) with ``P`` [N, 4, 4]; heading filter ``h``
[N, 2] (yaw (rad), yaw rate (rad/s)) with ``Ph``; size filter ``s`` [N, 3]
(length, width, height (m)) with variances ``Ps`` [N, 3] (independent random
walks: the covariance stays diagonal); ``z`` [N] height of the box centre
(m, exponentially smoothed); ``cls`` [N] class. The equations are those of
:mod:`tracking.kalman`, one batched call per frame.

All float state of a row (and its class's noise) is packed into one row of
``FilterBank.packed`` (columns below), so that gathering, scattering, adding
and dropping rows is one numpy operation; ``x``, ``P``, ... are views of it.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import numpy.typing as npt

from tracking import kalman, ukf
from tracking.config import TrackerConfig
from tracking.store import COV0, NCOL, UPDATED, YAW, Z
from tracking.types import AgentClass, FloatArray

IntArray = npt.NDArray[np.int64]
Z_SMOOTHING = 0.3  # weight of a new measurement of the box centre height

# noise tables, one entry per AgentClass value (NaN where not configured)
_FIELDS = (
    "accel_std_mps2",
    "yaw_accel_std_rps2",
    "size_std_mps",
    "meas_pos_std_m",
    "meas_yaw_std_rad",
    "meas_size_std_m",
    "init_speed_std_mps",
    "init_yaw_rate_std_rps",
)

# columns of a packed row: the states and covariances (matrices row-major) ...
_X, _P, _H, _PH = slice(0, 4), slice(4, 20), slice(20, 22), slice(22, 26)
_S, _PS, _Z, _R = slice(26, 29), slice(29, 32), 32, slice(33, 37)
_XC, _PC = slice(37, 42), slice(42, 67)  # CTRV [x, y, v, yaw, yaw_rate] and its covariance
# ... and the row's class noise (variances)
_Q_ACC, _Q_YAW, _Q_SIZE, _R_YAW, _R_SIZE = 67, 68, 69, 70, 71
_WIDTH = 72


def _square(a: FloatArray, d: int) -> FloatArray:
    """[N, d, d] view of [N, d * d] row-major matrices."""
    return a.reshape(a.shape[0], d, d)


class Filters(Protocol):
    """What the tracker and its association use of a filter bank: :class:`FilterBank`
    (batched, the default) or :class:`tracking.filterpy_bank.FilterpyBank`."""

    cls: IntArray  # [N] class of each row

    # [N, 4] position filter states, [N, 4, 4] their covariances, [N, 2, 2] noise of xy
    @property
    def x(self) -> FloatArray: ...

    @property
    def P(self) -> FloatArray: ...  # noqa: N802 (textbook symbol)

    @property
    def R_pos(self) -> FloatArray: ...  # noqa: N802 (textbook symbol)

    def __len__(self) -> int: ...

    def add(
        self, cls: IntArray, xy: FloatArray, yaw: FloatArray, size: FloatArray, z: FloatArray
    ) -> None: ...

    def keep(self, mask: npt.NDArray[np.bool_]) -> None: ...

    def predict(self, dt_s: float) -> None: ...

    def update(
        self,
        rows: npt.NDArray[np.intp],
        xy: FloatArray,
        yaw: FloatArray,
        size: FloatArray,
        z: FloatArray,
    ) -> int: ...

    def rows(self, updated: npt.NDArray[np.bool_], out: FloatArray | None = None) -> FloatArray: ...


class FilterBank:
    """Stacked filter states of the live tracks (see the module doc)."""

    def __init__(self, config: TrackerConfig) -> None:
        n_cls = max(int(c) for c in AgentClass) + 1
        self._var = {f: np.full(n_cls, np.nan) for f in _FIELDS}  # variances
        for cls, noise in config.noise.items():
            for f in _FIELDS:
                self._var[f][int(cls)] = getattr(noise, f) ** 2
        self._heading_speed = config.heading_speed_mps
        self._models: dict[float, tuple[FloatArray, FloatArray, FloatArray, FloatArray]] = {}
        self._new_row = self._initial_rows(n_cls)  # [n_cls, _WIDTH]
        self.packed: FloatArray = np.zeros((0, _WIDTH))
        self.cls: IntArray = np.zeros(0, dtype=np.int64)
        # CTRV rows (config.ctrv_classes): [x, y, v, yaw, yaw_rate] and its covariance;
        # x, P, h, Ph of those rows are kept in step with them by _sync
        self._ctrv_cls = np.zeros(n_cls, dtype=bool)
        self._ctrv_cls[[int(c) for c in config.ctrv_classes]] = True
        self._any_ctrv = bool(config.ctrv_classes)
        self._sigma = ukf.merwe_weights()
        self.ctrv: npt.NDArray[np.bool_] = np.zeros(0, dtype=bool)

    def _initial_rows(self, n_cls: int) -> FloatArray:
        """The packed row of a new track of each class, before its first detection is in."""
        v = self._var
        b = np.zeros((n_cls, _WIDTH))
        P, Ph = _square(b[:, _P], 4), _square(b[:, _PH], 2)
        P[:, 0, 0] = P[:, 1, 1] = v["meas_pos_std_m"]
        P[:, 2, 2] = P[:, 3, 3] = v["init_speed_std_mps"]
        Ph[:, 0, 0] = v["meas_yaw_std_rad"]
        Ph[:, 1, 1] = v["init_yaw_rate_std_rps"]
        b[:, _PS] = v["meas_size_std_m"][:, None]
        _square(b[:, _R], 2)[:] = v["meas_pos_std_m"][:, None, None] * np.eye(2)
        Pc = _square(b[:, _PC], 5)
        Pc[:, 0, 0] = Pc[:, 1, 1] = v["meas_pos_std_m"]
        Pc[:, 2, 2] = v["init_speed_std_mps"]
        Pc[:, 3, 3] = v["meas_yaw_std_rad"]
        Pc[:, 4, 4] = v["init_yaw_rate_std_rps"]
        b[:, _Q_ACC], b[:, _Q_YAW] = v["accel_std_mps2"], v["yaw_accel_std_rps2"]
        b[:, _Q_SIZE], b[:, _R_YAW] = v["size_std_mps"], v["meas_yaw_std_rad"]
        b[:, _R_SIZE] = v["meas_size_std_m"]
        return b

    # views of the packed rows (writable: writing them writes the bank)
    x = property(lambda self: self.packed[:, _X], doc="[N, 4] position filter states.")
    P = property(lambda self: _square(self.packed[:, _P], 4), doc="[N, 4, 4] their covariances.")
    h = property(lambda self: self.packed[:, _H], doc="[N, 2] heading filter states.")
    Ph = property(lambda self: _square(self.packed[:, _PH], 2), doc="[N, 2, 2] covariances.")
    s = property(lambda self: self.packed[:, _S], doc="[N, 3] box sizes.")
    Ps = property(lambda self: self.packed[:, _PS], doc="[N, 3] their variances.")
    z = property(lambda self: self.packed[:, _Z], doc="[N] heights of the box centre.")
    R_pos = property(lambda self: _square(self.packed[:, _R], 2), doc="[N, 2, 2] noise of xy.")
    xc = property(lambda self: self.packed[:, _XC], doc="[N, 5] CTRV states.")
    Pc = property(lambda self: _square(self.packed[:, _PC], 5), doc="[N, 5, 5] covariances.")

    def __len__(self) -> int:
        return int(self.cls.shape[0])

    def add(
        self, cls: IntArray, xy: FloatArray, yaw: FloatArray, size: FloatArray, z: FloatArray
    ) -> None:
        """Start filters for new tracks from their first detections."""
        n = len(cls)
        b = self._new_row[cls]  # [n, _WIDTH] the class's initial covariances and noise
        b[:, 0:2] = xy  # x = [x, y, 0, 0]
        b[:, _H.start] = yaw  # h = [yaw, 0]
        b[:, _S] = size
        b[:, _Z] = z
        b[:, _XC.start : _XC.start + 2] = xy  # xc = [x, y, 0, yaw, 0]
        b[:, _XC.start + 3] = yaw
        self.packed = np.concatenate([self.packed, b])
        self.cls = np.concatenate([self.cls, cls])
        self.ctrv = np.concatenate([self.ctrv, self._ctrv_cls[cls]])
        if self._any_ctrv:
            self._sync(np.flatnonzero(self.ctrv[-n:]) + (len(self) - n))

    def keep(self, mask: npt.NDArray[np.bool_]) -> None:
        """Keep only the rows where ``mask`` is True (``mask`` may be empty: drop all)."""
        if not len(mask):
            mask = np.zeros(len(self), dtype=bool)
        self.packed, self.cls, self.ctrv = self.packed[mask], self.cls[mask], self.ctrv[mask]

    def predict(self, dt_s: float) -> None:
        """Predict every filter ``dt_s`` seconds ahead."""
        n = len(self)
        if n == 0:
            return
        F, Q1, Fh, Qh1 = self._unit_models(dt_s)
        b = self.packed
        # Q is linear in the noise variance: Q(dt, var) = var * Q(dt, 1)
        Q = b[:, _Q_ACC, None, None] * Q1
        # (x contiguous, as it always was: the same BLAS call for x @ F')
        x, P = kalman.predict(np.ascontiguousarray(b[:, _X]), self.P, F, Q)
        b[:, _X], b[:, _P] = x, P.reshape(n, 16)
        Qh = b[:, _Q_YAW, None, None] * Qh1
        h, Ph = kalman.predict(np.ascontiguousarray(b[:, _H]), self.Ph, Fh, Qh)
        h[:, 0] = kalman.wrap_angle(h[:, 0])
        b[:, _H], b[:, _PH] = h, Ph.reshape(n, 4)
        # random walk: P = P + var * dt
        b[:, _PS] += (b[:, _Q_SIZE] * dt_s)[:, None]
        if self._any_ctrv and self.ctrv.any():
            rows = self.ctrv.nonzero()[0]
            v, cr = self._var, self.cls[rows]
            xc = self.xc[rows]
            Qc = ukf.ctrv_process_noise(
                xc, dt_s, v["accel_std_mps2"][cr], v["yaw_accel_std_rps2"][cr]
            )
            self.xc[rows], self.Pc[rows] = ukf.predict(xc, self.Pc[rows], dt_s, Qc, self._sigma)
            self._sync(rows)

    def _sync(self, rows: npt.NDArray[np.intp]) -> None:
        """Write the CTRV ``rows`` into the constant-velocity and heading views."""
        if not len(rows):
            return
        xc, Pc = self.xc[rows], self.Pc[rows]
        self.x[rows], self.P[rows] = ukf.to_cv(xc, Pc)
        self.h[rows] = xc[:, 3:5]
        self.Ph[rows] = Pc[:, 3:5, 3:5]

    def _update_ctrv(self, rows: npt.NDArray[np.intp], xy: FloatArray, yaw: FloatArray) -> int:
        """UKF update of CTRV ``rows``; returns the heading flips."""
        v, c = self._var, self.cls[rows]
        xc = self.xc[rows]
        # a box heading is ambiguous by pi: take the one nearer the filter's heading
        flip = np.abs(ukf.wrap(yaw - xc[:, 3])) > 0.5 * np.pi
        z = np.column_stack([xy, ukf.wrap(np.where(flip, yaw + np.pi, yaw))])
        R = np.zeros((len(rows), 3, 3))
        R[:, 0, 0] = R[:, 1, 1] = v["meas_pos_std_m"][c]
        R[:, 2, 2] = v["meas_yaw_std_rad"][c]
        xc, Pc = ukf.update(xc, self.Pc[rows], z, R, self._sigma)
        # moving backwards (beyond doubt): the same motion with heading + pi, speed > 0
        back = xc[:, 2] < -(self._heading_speed + 2.0 * np.sqrt(Pc[:, 2, 2]))
        if back.any():
            T = np.ones(5)
            T[2] = -1.0
            xc[back, 2] = -xc[back, 2]
            xc[back, 3] += np.pi
            Pc[back] = Pc[back] * T[:, None] * T[None, :]
        xc[:, 3] = ukf.wrap(xc[:, 3])
        self.xc[rows], self.Pc[rows] = xc, Pc
        self._sync(rows)
        return int(flip.sum() + back.sum())

    def _unit_models(self, dt_s: float) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """F and unit-variance Q of the position and heading models for ``dt_s`` (cached)."""
        hit = self._models.get(dt_s)
        if hit is None:
            dt, one = np.array([dt_s]), np.ones(1)
            hit = (
                kalman.cv_transition(dt)[0],
                kalman.cv_process_noise(dt, one)[0],
                kalman.heading_transition(dt)[0],
                kalman.heading_process_noise(dt, one)[0],
            )
            if len(self._models) > 64:
                self._models.clear()
            self._models[dt_s] = hit
        return hit

    def update(
        self,
        rows: npt.NDArray[np.intp],
        xy: FloatArray,
        yaw: FloatArray,
        size: FloatArray,
        z: FloatArray,
    ) -> int:
        """Update the filters of ``rows`` with their detections; returns the heading flips."""
        # every filter, in order: no gather/scatter copies
        every = len(rows) == len(self) and bool((rows == np.arange(len(rows))).all())
        b = self.packed if every else self.packed[rows]  # [R, _WIDTH] (a copy: written back)
        n = len(b)
        x, P = kalman.update_position(b[:, _X], _square(b[:, _P], 4), xy, _square(b[:, _R], 2))
        b[:, _X], b[:, _P] = x, P.reshape(n, 16)
        h = b[:, _H]
        yaw_meas, flipped = self._resolve_heading(h, x, P, yaw)
        h, Ph = kalman.update_heading(h, _square(b[:, _PH], 2), yaw_meas, b[:, _R_YAW])
        h[:, 0] = kalman.wrap_angle(h[:, 0])
        b[:, _H], b[:, _PH] = h, Ph.reshape(n, 4)
        # the same noise for length, width and height (broadcast over them)
        b[:, _S], b[:, _PS] = kalman.update_diagonal(b[:, _S], b[:, _PS], size, b[:, _R_SIZE, None])
        z_old = b[:, _Z]
        b[:, _Z] = z_old + Z_SMOOTHING * (z - z_old)
        if not every:
            self.packed[rows] = b
        if not self._any_ctrv:
            return int(np.count_nonzero(flipped))
        ctrv = self.ctrv[rows]
        flips = int(flipped[~ctrv].sum())
        if ctrv.any():  # CTRV rows: the UKF replaces the CV and heading updates above
            flips += self._update_ctrv(rows[ctrv], xy[ctrv], yaw[ctrv])
        return flips

    def _resolve_heading(
        self, h: FloatArray, x: FloatArray, P: FloatArray, yaw: FloatArray
    ) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
        """Measured headings made continuous with the track (box headings are ambiguous by pi).

        Where the track moves faster than the threshold its velocity direction
        is the reference (and a track heading that points backwards is turned
        first, in ``h``); otherwise the predicted heading is.

        Args:
            h: [N, 2] predicted heading filters of the rows (turned in place).
            x: [N, 4] and P: [N, 4, 4] their updated position filters.
            yaw: [N] measured headings.
        """
        pred = h[:, 0]
        speed = np.hypot(x[:, 2], x[:, 3])
        # moving: faster than the threshold plus twice the speed uncertainty
        speed_std = np.sqrt(P[:, 2, 2] + P[:, 3, 3])
        moving = speed > self._heading_speed + 2.0 * speed_std
        motion = np.arctan2(x[:, 3], x[:, 2])
        back = moving & (np.abs(kalman.wrap_angle(pred - motion)) > 0.5 * np.pi)
        if np.count_nonzero(back):
            pred = np.where(back, kalman.wrap_angle(pred + np.pi), pred)
            h[:, 0] = pred
        ref = np.where(moving, motion, pred)
        flip = np.abs(kalman.wrap_angle(yaw - ref)) > 0.5 * np.pi
        yaw = np.where(flip, yaw + np.pi, yaw)
        # unwrap around the prediction so that the linear update sees a small residual
        yaw_meas = pred + kalman.wrap_angle(yaw - pred)
        return yaw_meas, flip | back

    def rows(self, updated: npt.NDArray[np.bool_], out: FloatArray | None = None) -> FloatArray:
        """[N, NCOL] storage rows (:mod:`tracking.store` layout) of every filter (into ``out``)."""
        b = self.packed
        if out is None:
            out = np.empty((len(b), NCOL))
        out[:, :4] = b[:, _X]
        out[:, YAW : YAW + 2] = b[:, _H]
        out[:, YAW + 2 : YAW + 5] = b[:, _S]
        out[:, Z] = b[:, _Z]
        out[:, UPDATED] = updated
        out[:, COV0:] = b[:, _P]
        return out
