"""Batched unscented Kalman filter for the constant turn rate and velocity (CTRV) model.

The equations are those of filterpy's ``UnscentedKalmanFilter`` with
``MerweScaledSigmaPoints`` (Cholesky square root, sigma points redrawn from
the prior after each predict), with an angle-aware mean and residual for
the heading, applied to N filters at once. ``tests/tracking/test_ukf.py``
checks them against filterpy on random inputs; filterpy stays the reference.

State layout ``[x, y, v, yaw, yaw_rate]``: x, y position in map (m), v speed
along the heading (m/s), yaw heading in map (rad), yaw_rate (rad/s).
Measurement ``[x, y, yaw]`` (m, m, rad).

Shapes: N filters, S = 2n + 1 = 11 sigma points, n = 5 state size.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracking.types import FloatArray

N_X = 5
YAW_RATE_EPS = 1e-4  # below this |yaw_rate| (rad/s) the straight-line limit is used


@dataclass(frozen=True, slots=True)
class SigmaWeights:
    """Merwe scaled sigma-point parameters and weights (as filterpy's)."""

    alpha: float
    beta: float
    kappa: float
    lambda_: float
    Wm: FloatArray  # [S]
    Wc: FloatArray  # [S]


def merwe_weights(
    n: int = N_X, alpha: float = 1.0, beta: float = 2.0, kappa: float = 0.0
) -> SigmaWeights:
    """Weights of ``MerweScaledSigmaPoints(n, alpha, beta, kappa)``.

    The default ``alpha = 1, kappa = 0`` gives no negative weight, so the
    predicted covariance stays positive definite.
    """
    lam = alpha**2 * (n + kappa) - n
    Wm = np.full(2 * n + 1, 0.5 / (n + lam))
    Wc = Wm.copy()
    Wm[0] = lam / (n + lam)
    Wc[0] = lam / (n + lam) + (1.0 - alpha**2 + beta)
    return SigmaWeights(alpha, beta, kappa, lam, Wm, Wc)


def wrap(a: FloatArray) -> FloatArray:
    """Angles wrapped into [-pi, pi)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def sigma_points(x: FloatArray, P: FloatArray, w: SigmaWeights) -> FloatArray:
    """[N, S, n] sigma points of N Gaussians ``x`` [N, n], ``P`` [N, n, n]."""
    n = x.shape[1]
    # U = chol((lambda + n) P), upper: its rows are the columns of the lower factor
    L = _cholesky((w.lambda_ + n) * P)
    U = np.swapaxes(L, 1, 2)  # [N, n, n], row k = offset k
    return np.concatenate([x[:, None, :], x[:, None, :] + U, x[:, None, :] - U], axis=1)


def _cholesky(A: FloatArray) -> FloatArray:
    """Lower Cholesky factors of [N, n, n]; a matrix that rounding made indefinite is
    first repaired (symmetrised, eigenvalues clamped to a tiny positive floor)."""
    try:
        L: FloatArray = np.asarray(np.linalg.cholesky(A), dtype=np.float64)
        return L
    except np.linalg.LinAlgError:
        pass
    A = 0.5 * (A + np.swapaxes(A, 1, 2))
    vals, vecs = np.linalg.eigh(A)
    floor = 1e-9 * np.maximum(vals.max(axis=1, keepdims=True), 1e-9)
    vals = np.maximum(vals, floor)
    fixed: FloatArray = np.linalg.cholesky((vecs * vals[:, None, :]) @ np.swapaxes(vecs, 1, 2))
    return fixed


def ctrv_fx(s: FloatArray, dt_s: float) -> FloatArray:
    """CTRV motion of states ``s`` [..., 5] over ``dt_s`` seconds."""
    x, y, v, yaw, w = s[..., 0], s[..., 1], s[..., 2], s[..., 3], s[..., 4]
    turning = np.abs(w) > YAW_RATE_EPS
    w_safe = np.where(turning, w, 1.0)
    yaw_new = yaw + w * dt_s
    # turning: arc of radius v / w ; straight: x + v cos(yaw) dt
    dx = np.where(turning, v / w_safe * (np.sin(yaw_new) - np.sin(yaw)), v * np.cos(yaw) * dt_s)
    dy = np.where(turning, v / w_safe * (np.cos(yaw) - np.cos(yaw_new)), v * np.sin(yaw) * dt_s)
    return np.stack([x + dx, y + dy, v, yaw_new, w], axis=-1)


def ctrv_process_noise(
    x: FloatArray, dt_s: float, accel_var: FloatArray, yaw_accel_var: FloatArray
) -> FloatArray:
    """[N, 5, 5] process noise ``Q = G diag(var_a, var_yaw_acc) G'`` at the prior means ``x``.

    ``G`` maps a white linear acceleration along the heading and a white
    angular acceleration over one step onto the state.
    """
    n = x.shape[0]
    c, s = np.cos(x[:, 3]), np.sin(x[:, 3])
    h = 0.5 * dt_s * dt_s
    G = np.zeros((n, 5, 2))
    G[:, 0, 0], G[:, 1, 0], G[:, 2, 0] = h * c, h * s, dt_s
    G[:, 3, 1], G[:, 4, 1] = h, dt_s
    q = np.zeros((n, 2, 2))
    q[:, 0, 0], q[:, 1, 1] = accel_var, yaw_accel_var
    return G @ q @ np.swapaxes(G, 1, 2)


def _mean(sig: FloatArray, Wm: FloatArray, angle: int) -> FloatArray:
    """[N, d] weighted mean of sigma points [N, S, d]; circular at index ``angle``."""
    m = Wm @ sig  # [N, d]
    m[:, angle] = np.arctan2(np.sin(sig[:, :, angle]) @ Wm, np.cos(sig[:, :, angle]) @ Wm)
    return m


def _weighted_outer(Wc: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """[N, i, j] = sum_s Wc[s] a[n, s, i] b[n, s, j]."""
    return np.swapaxes(a * Wc[None, :, None], 1, 2) @ b


def _residual(sig: FloatArray, m: FloatArray, angle: int) -> FloatArray:
    d = sig - m[:, None, :]
    d[:, :, angle] = wrap(d[:, :, angle])
    return d


def predict(
    x: FloatArray, P: FloatArray, dt_s: float, Q: FloatArray, w: SigmaWeights
) -> tuple[FloatArray, FloatArray]:
    """UKF predict of N CTRV filters: sigma points through ``ctrv_fx``, unscented transform."""
    sig_f = ctrv_fx(sigma_points(x, P, w), dt_s)  # [N, S, 5]
    x_new = _mean(sig_f, w.Wm, angle=3)
    d = _residual(sig_f, x_new, angle=3)
    # P = sum_k Wc_k d_k d_k' + Q
    P_new = _weighted_outer(w.Wc, d, d) + Q
    return x_new, P_new


def update(
    x: FloatArray, P: FloatArray, z: FloatArray, R: FloatArray, w: SigmaWeights
) -> tuple[FloatArray, FloatArray]:
    """UKF update of N CTRV filters with ``z`` [N, 3] = (x, y, yaw) and ``R`` [N, 3, 3]."""
    sig = sigma_points(x, P, w)  # prior sigma points (filterpy redraws them after predict)
    sig_h = sig[:, :, [0, 1, 3]]  # h(x) = (x, y, yaw)
    zp = _mean(sig_h, w.Wm, angle=2)
    dz = _residual(sig_h, zp, angle=2)
    dx = _residual(sig, x, angle=3)
    # S = sum Wc dz dz' + R ; Pxz = sum Wc dx dz'
    S = _weighted_outer(w.Wc, dz, dz) + R
    Pxz = _weighted_outer(w.Wc, dx, dz)
    S_inv = np.linalg.inv(S)
    # K = Pxz S^-1
    K = Pxz @ S_inv
    # y = z - zp (angle wrapped)
    y = z - zp
    y[:, 2] = wrap(y[:, 2])
    # x = x + Ky ; P = P - K S K'
    x_new = x + (K @ y[:, :, None])[:, :, 0]
    P_new = P - K @ S @ np.swapaxes(K, 1, 2)
    return x_new, 0.5 * (P_new + np.swapaxes(P_new, 1, 2))


def to_cv(x: FloatArray, P: FloatArray) -> tuple[FloatArray, FloatArray]:
    """CTRV states as constant-velocity ones: ``[x, y, vx, vy]`` [N, 4] and ``J P J'``.

    ``J`` [N, 4, 5] is the Jacobian of ``(x, y, v cos yaw, v sin yaw)`` at the mean.
    """
    n = x.shape[0]
    c, s, v = np.cos(x[:, 3]), np.sin(x[:, 3]), x[:, 2]
    out = np.stack([x[:, 0], x[:, 1], v * c, v * s], axis=1)
    J = np.zeros((n, 4, 5))
    J[:, 0, 0] = J[:, 1, 1] = 1.0
    J[:, 2, 2], J[:, 2, 3] = c, -v * s
    J[:, 3, 2], J[:, 3, 3] = s, v * c
    return out, J @ P @ np.swapaxes(J, 1, 2)
