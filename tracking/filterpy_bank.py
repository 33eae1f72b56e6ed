"""The filter bank on filterpy: each live track's filters are filterpy objects, one per part.

A drop-in for :class:`tracking.filters.FilterBank` (``TrackerConfig(filter_backend=
"filterpy")``) with the same models, noise and numbers (equal to rounding): row ``i``
holds one track as a :class:`_Row` of a ``filterpy.kalman.KalmanFilter`` for the
constant-velocity position ``[x, y, vx, vy]`` (m, m/s, in map), one for the heading
``[yaw, yaw_rate]`` (rad, rad/s) and one for the box size ``[length, width, height]``
(m, random walk), the smoothed height of the box centre ``z`` (m), and for the
classes of ``config.ctrv_classes`` a ``filterpy.kalman.UnscentedKalmanFilter`` on
``[x, y, v, yaw, yaw_rate]`` (:mod:`tracking.ukf`) whose state is copied into the
position and heading filters after each step, as the batched bank does.

Every filter is stepped by its own filterpy ``predict``/``update`` call, one track at a
time; the heading ambiguity (pi) is resolved per track with the batched bank's rules.
Kept for the measurement of issue #20 (``bench/filterpy_ab.py``); the batched bank is
the default. filterpy's ``KalmanFilter.update`` keeps the Joseph form, where the
batched bank uses the symmetrised short form: equal to rounding.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import numpy.typing as npt
from filterpy.kalman import KalmanFilter, MerweScaledSigmaPoints, UnscentedKalmanFilter

from tracking import kalman, ukf
from tracking.config import ClassNoise, TrackerConfig
from tracking.store import COV0, NCOL, UPDATED, YAW, Z
from tracking.types import AgentClass, FloatArray

IntArray = npt.NDArray[np.int64]
Z_SMOOTHING = 0.3  # weight of a new measurement of the box centre height (as FilterBank)
_HALF_PI, _TWO_PI = 0.5 * math.pi, 2.0 * math.pi
_EYE3 = np.eye(3)


def _wrap(a: float) -> float:
    """An angle wrapped into [-pi, pi) (:func:`tracking.kalman.wrap_angle`, one value)."""
    return float((a + math.pi) % _TWO_PI - math.pi)


class _SigmaPoints(MerweScaledSigmaPoints):
    """filterpy's Merwe points drawn by :func:`tracking.ukf.sigma_points` (its repaired
    Cholesky factor where rounding made a covariance indefinite, as the batched bank)."""

    def __init__(self, w: ukf.SigmaWeights) -> None:
        super().__init__(ukf.N_X, alpha=w.alpha, beta=w.beta, kappa=w.kappa)
        self._w = w

    def sigma_points(self, x: FloatArray, P: FloatArray) -> FloatArray:
        # [S, n] = the one filter's [1, S, n]
        pts: FloatArray = ukf.sigma_points(x[None, :], P[None, :, :], self._w)[0]
        return pts


def _angle_mean(index: int) -> Callable[[FloatArray, FloatArray], FloatArray]:
    """Weighted mean of sigma points [S, d], circular at ``index`` (``tracking.ukf._mean``)."""

    def mean(sig: FloatArray, Wm: FloatArray) -> FloatArray:
        m: FloatArray = Wm @ sig
        m[index] = np.arctan2(np.sin(sig[:, index]) @ Wm, np.cos(sig[:, index]) @ Wm)
        return m

    return mean


def _angle_residual(index: int) -> Callable[[FloatArray, FloatArray], FloatArray]:
    """``a - b`` with the angle at ``index`` wrapped."""

    def residual(a: FloatArray, b: FloatArray) -> FloatArray:
        d: FloatArray = np.array(a - b, dtype=float)
        d[index] = _wrap(float(d[index]))
        return d

    return residual


def _measure_ctrv(s: FloatArray) -> FloatArray:
    """h(x) of the CTRV filter: ``(x, y, yaw)``."""
    return s[[0, 1, 3]]


class _Row:
    """One track's filters: position, heading, size, the box centre height, CTRV (or None)."""

    __slots__ = ("ctrv", "head", "pos", "size", "z")

    def __init__(
        self,
        pos: KalmanFilter,
        head: KalmanFilter,
        size: KalmanFilter,
        z: float,
        ctrv: UnscentedKalmanFilter | None,
    ) -> None:
        self.pos, self.head, self.size, self.z, self.ctrv = pos, head, size, z, ctrv


class FilterpyBank:
    """Filter states of the live tracks, one filterpy filter per track and part (module doc)."""

    def __init__(self, config: TrackerConfig) -> None:
        self._noise: dict[int, ClassNoise] = {int(c): n for c, n in config.noise.items()}
        self._heading_speed = config.heading_speed_mps
        self._ctrv_cls = {int(c) for c in config.ctrv_classes}
        self._sigma = ukf.merwe_weights()
        n_cls = max(int(c) for c in AgentClass) + 1
        self._r_pos = np.full((n_cls, 2, 2), np.nan)  # [n_cls, 2, 2] noise of a detection's xy
        for c, nz in self._noise.items():
            self._r_pos[c] = nz.meas_pos_std_m**2 * np.eye(2)
        self._models: dict[float, dict[int, tuple[FloatArray, ...]]] = {}
        self._rows: list[_Row] = []  # row i: track i
        self.cls: IntArray = np.zeros(0, dtype=np.int64)
        self.ctrv: npt.NDArray[np.bool_] = np.zeros(0, dtype=bool)

    def __len__(self) -> int:
        return len(self._rows)

    # stacked read-outs of the filters (copies), the batched bank's views
    @property
    def x(self) -> FloatArray:
        """[N, 4] position filter states."""
        return np.array([r.pos.x for r in self._rows]).reshape(len(self), 4)

    @property
    def P(self) -> FloatArray:  # noqa: N802 (textbook symbol)
        """[N, 4, 4] their covariances."""
        return np.array([r.pos.P for r in self._rows]).reshape(len(self), 4, 4)

    @property
    def h(self) -> FloatArray:
        """[N, 2] heading filter states."""
        return np.array([r.head.x for r in self._rows]).reshape(len(self), 2)

    @property
    def Ph(self) -> FloatArray:  # noqa: N802 (textbook symbol)
        """[N, 2, 2] their covariances."""
        return np.array([r.head.P for r in self._rows]).reshape(len(self), 2, 2)

    @property
    def s(self) -> FloatArray:
        """[N, 3] box sizes."""
        return np.array([r.size.x for r in self._rows]).reshape(len(self), 3)

    @property
    def Ps(self) -> FloatArray:  # noqa: N802 (textbook symbol)
        """[N, 3] their variances (the diagonal of each size filter's P)."""
        return np.array([np.diag(r.size.P) for r in self._rows]).reshape(len(self), 3)

    @property
    def z(self) -> FloatArray:
        """[N] heights of the box centre."""
        return np.array([r.z for r in self._rows], dtype=float)

    @property
    def R_pos(self) -> FloatArray:  # noqa: N802 (textbook symbol)
        """[N, 2, 2] measurement noise of xy (the class's)."""
        return self._r_pos[self.cls]

    # ------------------------------------------------------------------ rows
    def add(
        self, cls: IntArray, xy: FloatArray, yaw: FloatArray, size: FloatArray, z: FloatArray
    ) -> None:
        """Start filters for new tracks from their first detections."""
        for c, p, a, sz, zz in zip(cls.tolist(), xy, yaw.tolist(), size, z.tolist(), strict=True):
            self._rows.append(self._new_row(c, p, a, sz, zz))
        self.cls = np.concatenate([self.cls, cls])
        self.ctrv = np.concatenate([self.ctrv, [c in self._ctrv_cls for c in cls.tolist()]])

    def _new_row(self, c: int, xy: FloatArray, yaw: float, size: FloatArray, z: float) -> _Row:
        nz = self._noise[c]
        var_xy, var_v = nz.meas_pos_std_m**2, nz.init_speed_std_mps**2
        pos = KalmanFilter(dim_x=4, dim_z=2)
        pos.x = np.array([xy[0], xy[1], 0.0, 0.0])
        pos.P = np.diag([var_xy, var_xy, var_v, var_v])
        pos.H, pos.R = kalman.CV_H, self._r_pos[c].copy()
        head = KalmanFilter(dim_x=2, dim_z=1)
        head.x = np.array([yaw, 0.0])
        head.P = np.diag([nz.meas_yaw_std_rad**2, nz.init_yaw_rate_std_rps**2])
        head.H, head.R = kalman.HEADING_H, np.array([[nz.meas_yaw_std_rad**2]])
        box = KalmanFilter(dim_x=3, dim_z=3)
        box.x = np.array(size, dtype=float)
        box.P = nz.meas_size_std_m**2 * _EYE3
        box.H, box.R = kalman.SIZE_H, nz.meas_size_std_m**2 * _EYE3
        row = _Row(pos, head, box, z, None)
        if c in self._ctrv_cls:
            row.ctrv = self._new_ctrv(nz, xy, yaw)
            self._sync(row)
        return row

    def _new_ctrv(self, nz: ClassNoise, xy: FloatArray, yaw: float) -> UnscentedKalmanFilter:
        f = UnscentedKalmanFilter(
            dim_x=5,
            dim_z=3,
            dt=0.1,
            hx=_measure_ctrv,
            fx=ukf.ctrv_fx,
            points=_SigmaPoints(self._sigma),
            x_mean_fn=_angle_mean(3),
            z_mean_fn=_angle_mean(2),
            residual_x=_angle_residual(3),
            residual_z=_angle_residual(2),
        )
        f.x = np.array([xy[0], xy[1], 0.0, yaw, 0.0])
        var_xy = nz.meas_pos_std_m**2
        f.P = np.diag(
            [
                var_xy,
                var_xy,
                nz.init_speed_std_mps**2,
                nz.meas_yaw_std_rad**2,
                nz.init_yaw_rate_std_rps**2,
            ]
        )
        f.R = np.diag([var_xy, var_xy, nz.meas_yaw_std_rad**2])
        return f

    def keep(self, mask: npt.NDArray[np.bool_]) -> None:
        """Keep only the rows where ``mask`` is True (``mask`` may be empty: drop all)."""
        if not len(mask):
            mask = np.zeros(len(self), dtype=bool)
        self._rows = [r for r, k in zip(self._rows, mask.tolist(), strict=True) if k]
        self.cls, self.ctrv = self.cls[mask], self.ctrv[mask]

    # --------------------------------------------------------------- predict
    def _class_models(self, dt_s: float, c: int) -> tuple[FloatArray, ...]:
        """F, Q of the position, heading and size models of class ``c`` for ``dt_s`` (cached)."""
        per_cls = self._models.get(dt_s)
        if per_cls is None:
            if len(self._models) > 64:
                self._models.clear()
            per_cls = self._models[dt_s] = {}
        hit = per_cls.get(c)
        if hit is None:
            nz, dt, one = self._noise[c], np.array([dt_s]), np.ones(1)
            hit = per_cls[c] = (
                kalman.cv_transition(dt)[0],
                nz.accel_std_mps2**2 * kalman.cv_process_noise(dt, one)[0],
                kalman.heading_transition(dt)[0],
                nz.yaw_accel_std_rps2**2 * kalman.heading_process_noise(dt, one)[0],
                # random walk: Q = var dt I
                (nz.size_std_mps**2 * dt_s) * _EYE3,
            )
        return hit

    def predict(self, dt_s: float) -> None:
        """Predict every filter ``dt_s`` seconds ahead."""
        for r, c in zip(self._rows, self.cls.tolist(), strict=True):
            F, Q, Fh, Qh, Qs = self._class_models(dt_s, c)
            if r.ctrv is None:
                r.pos.predict(F=F, Q=Q)
                r.head.predict(F=Fh, Q=Qh)
                r.head.x[0] = _wrap(r.head.x[0])
            else:
                nz = self._noise[c]
                r.ctrv.Q = ukf.ctrv_process_noise(
                    r.ctrv.x[None, :],
                    dt_s,
                    np.array([nz.accel_std_mps2**2]),
                    np.array([nz.yaw_accel_std_rps2**2]),
                )[0]
                r.ctrv.predict(dt=dt_s)
                self._sync(r)
            r.size.predict(F=_EYE3, Q=Qs)

    @staticmethod
    def _sync(r: _Row) -> None:
        """Write the CTRV filter of ``r`` into its position and heading filters."""
        assert r.ctrv is not None
        xc, Pc = r.ctrv.x, r.ctrv.P
        x, P = ukf.to_cv(xc[None, :], Pc[None, :, :])
        r.pos.x, r.pos.P = x[0], P[0]
        r.head.x, r.head.P = xc[3:5].copy(), Pc[3:5, 3:5].copy()

    # ---------------------------------------------------------------- update
    def update(
        self,
        rows: npt.NDArray[np.intp],
        xy: FloatArray,
        yaw: FloatArray,
        size: FloatArray,
        z: FloatArray,
    ) -> int:
        """Update the filters of ``rows`` with their detections; returns the heading flips."""
        flips = 0
        for i, k in enumerate(rows.tolist()):
            r = self._rows[k]
            if r.ctrv is None:
                r.pos.update(xy[i])
                flips += self._update_heading(r, float(yaw[i]))
            else:  # the UKF replaces the CV and heading updates
                flips += self._update_ctrv(r, xy[i], float(yaw[i]), self._noise[int(self.cls[k])])
            r.size.update(size[i])
            r.z = r.z + Z_SMOOTHING * (float(z[i]) - r.z)
        return flips

    def _update_heading(self, r: _Row, yaw: float) -> int:
        """Heading update of ``r`` with the box heading ``yaw`` made continuous with the track
        (``FilterBank._resolve_heading``: where the track moves faster than the threshold its
        velocity direction is the reference, a heading pointing backwards is turned first;
        otherwise the predicted heading is); returns 1 if a heading was flipped."""
        x, P = r.pos.x, r.pos.P
        pred = float(r.head.x[0])
        speed = math.hypot(x[2], x[3])
        # moving: faster than the threshold plus twice the speed uncertainty
        moving = speed > self._heading_speed + 2.0 * math.sqrt(P[2, 2] + P[3, 3])
        motion = math.atan2(x[3], x[2])
        back = moving and abs(_wrap(pred - motion)) > _HALF_PI
        if back:
            pred = _wrap(pred + math.pi)
            r.head.x[0] = pred
        flip = abs(_wrap(yaw - (motion if moving else pred))) > _HALF_PI
        if flip:
            yaw += math.pi
        # unwrap around the prediction so that the linear update sees a small residual
        r.head.update(pred + _wrap(yaw - pred))
        r.head.x[0] = _wrap(r.head.x[0])
        return int(flip or back)

    def _update_ctrv(self, r: _Row, xy: FloatArray, yaw: float, nz: ClassNoise) -> int:
        """UKF update of the CTRV filter of ``r``; returns the heading flips (0 to 2)."""
        f = r.ctrv
        assert f is not None
        # a box heading is ambiguous by pi: take the one nearer the filter's heading
        flip = abs(_wrap(yaw - f.x[3])) > _HALF_PI
        # sigma points drawn from the prior, as the batched bank
        f.sigmas_f = f.points_fn.sigma_points(f.x, f.P)
        f.update(np.array([xy[0], xy[1], _wrap(yaw + math.pi if flip else yaw)]))
        f.P = 0.5 * (f.P + f.P.T)  # symmetrised, as the batched bank
        # moving backwards (beyond doubt): the same motion with heading + pi, speed > 0
        back = f.x[2] < -(self._heading_speed + 2.0 * math.sqrt(f.P[2, 2]))
        if back:
            T = np.ones(5)
            T[2] = -1.0
            f.x[2] = -f.x[2]
            f.x[3] += math.pi
            f.P = f.P * T[:, None] * T[None, :]
        f.x[3] = _wrap(f.x[3])
        self._sync(r)
        return int(flip) + int(back)

    def rows(self, updated: npt.NDArray[np.bool_], out: FloatArray | None = None) -> FloatArray:
        """[N, NCOL] storage rows (:mod:`tracking.store` layout) of every filter (into ``out``)."""
        n = len(self)
        if out is None:
            out = np.empty((n, NCOL))
        out[:, :4] = self.x
        out[:, YAW : YAW + 2] = self.h
        out[:, YAW + 2 : YAW + 5] = self.s
        out[:, Z] = self.z
        out[:, UPDATED] = updated
        out[:, COV0:] = self.P.reshape(n, 16)
        return out
