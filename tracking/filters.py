"""The filter states of every live track, stacked by row, and their per-class noise.

Row ``i`` holds one track: constant-velocity position filter ``x`` [N, 4]
(x, y in map (m), vx, vy (m/s)) with ``P`` [N, 4, 4]; heading filter ``h``
[N, 2] (yaw (rad), yaw rate (rad/s)) with ``Ph``; size filter ``s`` [N, 3]
(length, width, height (m)) with variances ``Ps`` [N, 3] (independent random
walks: the covariance stays diagonal); ``z`` [N] height of the box centre
(m, exponentially smoothed); ``cls`` [N] class. The equations are those of
:mod:`tracking.kalman`, one batched call per frame.
"""

from __future__ import annotations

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
        self.x: FloatArray = np.zeros((0, 4))
        self.P: FloatArray = np.zeros((0, 4, 4))
        self.h: FloatArray = np.zeros((0, 2))
        self.Ph: FloatArray = np.zeros((0, 2, 2))
        self.s: FloatArray = np.zeros((0, 3))
        self.Ps: FloatArray = np.zeros((0, 3))
        self.z: FloatArray = np.zeros(0)
        self.cls: IntArray = np.zeros(0, dtype=np.int64)
        self.R_pos: FloatArray = np.zeros((0, 2, 2))
        # CTRV rows (config.ctrv_classes): [x, y, v, yaw, yaw_rate] and its covariance;
        # x, P, h, Ph of those rows are kept in step with them by _sync
        self._ctrv_cls = np.zeros(n_cls, dtype=bool)
        self._ctrv_cls[[int(c) for c in config.ctrv_classes]] = True
        self._sigma = ukf.merwe_weights()
        self.ctrv: npt.NDArray[np.bool_] = np.zeros(0, dtype=bool)
        self.xc: FloatArray = np.zeros((0, 5))
        self.Pc: FloatArray = np.zeros((0, 5, 5))

    def __len__(self) -> int:
        return int(self.cls.shape[0])

    def add(
        self, cls: IntArray, xy: FloatArray, yaw: FloatArray, size: FloatArray, z: FloatArray
    ) -> None:
        """Start filters for new tracks from their first detections."""
        n = len(cls)
        v = self._var
        x = np.zeros((n, 4))
        x[:, :2] = xy
        P = np.zeros((n, 4, 4))
        P[:, 0, 0] = P[:, 1, 1] = v["meas_pos_std_m"][cls]
        P[:, 2, 2] = P[:, 3, 3] = v["init_speed_std_mps"][cls]
        h = np.stack([yaw, np.zeros(n)], axis=1)
        Ph = np.zeros((n, 2, 2))
        Ph[:, 0, 0] = v["meas_yaw_std_rad"][cls]
        Ph[:, 1, 1] = v["init_yaw_rate_std_rps"][cls]
        Ps = np.repeat(v["meas_size_std_m"][cls][:, None], 3, axis=1)
        R_pos = v["meas_pos_std_m"][cls][:, None, None] * np.eye(2)
        self.x = np.concatenate([self.x, x])
        self.P = np.concatenate([self.P, P])
        self.h = np.concatenate([self.h, h])
        self.Ph = np.concatenate([self.Ph, Ph])
        self.s = np.concatenate([self.s, size])
        self.Ps = np.concatenate([self.Ps, Ps])
        self.z = np.concatenate([self.z, z])
        self.cls = np.concatenate([self.cls, cls])
        self.R_pos = np.concatenate([self.R_pos, R_pos])
        xc = np.column_stack([xy, np.zeros(n), yaw, np.zeros(n)])
        Pc = np.zeros((n, 5, 5))
        Pc[:, 0, 0] = Pc[:, 1, 1] = v["meas_pos_std_m"][cls]
        Pc[:, 2, 2] = v["init_speed_std_mps"][cls]
        Pc[:, 3, 3] = v["meas_yaw_std_rad"][cls]
        Pc[:, 4, 4] = v["init_yaw_rate_std_rps"][cls]
        self.ctrv = np.concatenate([self.ctrv, self._ctrv_cls[cls]])
        self.xc = np.concatenate([self.xc, xc])
        self.Pc = np.concatenate([self.Pc, Pc])
        self._sync(np.flatnonzero(self.ctrv[-n:]) + (len(self) - n))

    def keep(self, mask: npt.NDArray[np.bool_]) -> None:
        """Keep only the rows where ``mask`` is True (``mask`` may be empty: drop all)."""
        if not len(mask):
            mask = np.zeros(len(self), dtype=bool)
        for name in ("x", "P", "h", "Ph", "s", "Ps", "z", "cls", "R_pos", "ctrv", "xc", "Pc"):
            setattr(self, name, getattr(self, name)[mask])

    def predict(self, dt_s: float) -> None:
        """Predict every filter ``dt_s`` seconds ahead."""
        n = len(self)
        if n == 0:
            return
        F, Q1, Fh, Qh1 = self._unit_models(dt_s)
        v, c = self._var, self.cls
        # Q is linear in the noise variance: Q(dt, var) = var * Q(dt, 1)
        Q = v["accel_std_mps2"][c][:, None, None] * Q1
        self.x, self.P = kalman.predict(self.x, self.P, F, Q)
        self.h, self.Ph = kalman.predict(
            self.h, self.Ph, Fh, v["yaw_accel_std_rps2"][c][:, None, None] * Qh1
        )
        self.h[:, 0] = kalman.wrap_angle(self.h[:, 0])
        # random walk: P = P + var * dt
        self.Ps = self.Ps + (v["size_std_mps"][c] * dt_s)[:, None]
        rows = np.flatnonzero(self.ctrv)
        if len(rows):
            cr = c[rows]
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
        sel: npt.NDArray[np.intp] | slice = rows
        if len(rows) == len(self) and (rows == np.arange(len(rows))).all():
            sel = slice(None)  # every filter, in order: no gather/scatter copies
        v, c = self._var, self.cls[sel]
        x, P = kalman.update_position(self.x[sel], self.P[sel], xy, self.R_pos[sel])
        self.x[sel], self.P[sel] = x, P
        yaw_meas, flipped = self._resolve_heading(sel, x, yaw)
        h, Ph = kalman.update_heading(self.h[sel], self.Ph[sel], yaw_meas, v["meas_yaw_std_rad"][c])
        h[:, 0] = kalman.wrap_angle(h[:, 0])
        self.h[sel], self.Ph[sel] = h, Ph
        r_size = np.repeat(v["meas_size_std_m"][c][:, None], 3, axis=1)
        s, Ps = kalman.update_diagonal(self.s[sel], self.Ps[sel], size, r_size)
        self.s[sel], self.Ps[sel] = s, Ps
        self.z[sel] += Z_SMOOTHING * (z - self.z[sel])
        ctrv = self.ctrv[sel]
        flips = int(flipped[~ctrv].sum())
        if ctrv.any():  # CTRV rows: the UKF replaces the CV and heading updates above
            rows_c = np.arange(len(self))[sel][ctrv]
            flips += self._update_ctrv(rows_c, xy[ctrv], yaw[ctrv])
        return flips

    def _resolve_heading(
        self, rows: npt.NDArray[np.intp] | slice, x: FloatArray, yaw: FloatArray
    ) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
        """Measured headings made continuous with the track (box headings are ambiguous by pi).

        Where the track moves faster than the threshold its velocity direction
        is the reference (and a track heading that points backwards is turned
        first); otherwise the predicted heading is.
        """
        pred = self.h[rows, 0]
        speed = np.hypot(x[:, 2], x[:, 3])
        # moving: faster than the threshold plus twice the speed uncertainty
        speed_std = np.sqrt(self.P[rows, 2, 2] + self.P[rows, 3, 3])
        moving = speed > self._heading_speed + 2.0 * speed_std
        motion = np.arctan2(x[:, 3], x[:, 2])
        back = moving & (np.abs(kalman.wrap_angle(pred - motion)) > 0.5 * np.pi)
        if back.any():
            pred = np.where(back, kalman.wrap_angle(pred + np.pi), pred)
            self.h[rows, 0] = pred
        ref = np.where(moving, motion, pred)
        flip = np.abs(kalman.wrap_angle(yaw - ref)) > 0.5 * np.pi
        yaw = np.where(flip, yaw + np.pi, yaw)
        # unwrap around the prediction so that the linear update sees a small residual
        yaw_meas = pred + kalman.wrap_angle(yaw - pred)
        return yaw_meas, flip | back

    def rows(self, updated: npt.NDArray[np.bool_]) -> FloatArray:
        """[N, NCOL] storage rows (:mod:`tracking.store` layout) of every filter."""
        n = len(self)
        out = np.empty((n, NCOL))
        out[:, :4] = self.x
        out[:, YAW : YAW + 2] = self.h
        out[:, YAW + 2 : YAW + 5] = self.s
        out[:, Z] = self.z
        out[:, UPDATED] = updated
        out[:, COV0:] = self.P.reshape(n, 16)
        return out
