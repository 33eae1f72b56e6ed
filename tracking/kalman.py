"""Batched linear Kalman filter: predict/update of N independent filters at once.

The equations are filterpy's ``KalmanFilter.predict`` / ``update`` (Joseph
form), applied to a stack of N filters along the first axis, so that one
numpy call serves every track of a frame. ``tests/tracking/test_kalman.py``
checks them against filterpy on random inputs; filterpy stays the reference.

Shapes: N filters, D state size, M measurement size.

Models (state layouts):

* constant velocity, ``[x, y, vx, vy]`` — x, y position in map (m), vx, vy
  velocity in map (m/s); white-noise acceleration per axis.
* heading, ``[yaw, yaw_rate]`` — yaw in map (rad), yaw rate (rad/s);
  white-noise angular acceleration.
* size, ``[length, width, height]`` (m) — random walk.
"""

from __future__ import annotations

import numpy as np

from tracking.types import FloatArray

CV_H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
HEADING_H = np.array([[1.0, 0.0]])
SIZE_H = np.eye(3)
_ADJ_SIGN = np.array([[1.0, -1.0], [-1.0, 1.0]])  # signs of the 2x2 adjugate


def predict(
    x: FloatArray, P: FloatArray, F: FloatArray, Q: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Predict N filters one step.

    Args:
        x: [N, D] states.
        P: [N, D, D] covariances.
        F: [N, D, D] (or [D, D]) state transitions.
        Q: [N, D, D] (or [D, D]) process noise.

    Returns:
        The predicted states [N, D] and covariances [N, D, D].
    """
    # x = Fx
    x_new = x @ F.T if F.ndim == 2 else np.einsum("nij,nj->ni", F, x)
    # P = FPF' + Q
    P_new = F @ P @ np.swapaxes(F, -1, -2) + Q
    return x_new, P_new


def update(
    x: FloatArray, P: FloatArray, z: FloatArray, H: FloatArray, R: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Update N filters with one measurement each (Joseph form, as filterpy).

    Args:
        x: [N, D] predicted states.
        P: [N, D, D] predicted covariances.
        z: [N, M] measurements.
        H: [M, D] measurement matrix (shared).
        R: [N, M, M] (or [M, M]) measurement noise.

    Returns:
        The posterior states [N, D] and covariances [N, D, D].
    """
    Ht = H.T
    # y = z - Hx
    y = z - x @ Ht
    # S = HPH' + R
    PHt = P @ Ht
    S = H @ PHt + R
    # K = PH'S^-1
    K = PHt @ np.linalg.inv(S)
    # x = x + Ky
    x_new = x + np.einsum("nij,nj->ni", K, y)
    # P = (I-KH)P(I-KH)' + KRK'
    I_KH = np.eye(x.shape[1]) - K @ H
    P_new = I_KH @ P @ np.swapaxes(I_KH, -1, -2) + K @ R @ np.swapaxes(K, -1, -2)
    return x_new, P_new


def cv_transition(dt_s: FloatArray) -> FloatArray:
    """[N, 4, 4] constant-velocity transitions for the steps ``dt_s`` [N] (s)."""
    n = dt_s.shape[0]
    F = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    F[:, 0, 2] = dt_s
    F[:, 1, 3] = dt_s
    return F


def cv_process_noise(dt_s: FloatArray, accel_var: FloatArray) -> FloatArray:
    """[N, 4, 4] piecewise white-noise acceleration Q for ``[x, y, vx, vy]``.

    Per axis ``var * [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]``, as filterpy's
    ``Q_discrete_white_noise(2, dt, var, block_size=2, order_by_dim=False)``.
    """
    dt2 = dt_s * dt_s
    q_pp = 0.25 * dt2 * dt2 * accel_var
    q_pv = 0.5 * dt2 * dt_s * accel_var
    q_vv = dt2 * accel_var
    Q = np.zeros((dt_s.shape[0], 4, 4))
    Q[:, 0, 0] = Q[:, 1, 1] = q_pp
    Q[:, 0, 2] = Q[:, 2, 0] = Q[:, 1, 3] = Q[:, 3, 1] = q_pv
    Q[:, 2, 2] = Q[:, 3, 3] = q_vv
    return Q


def heading_transition(dt_s: FloatArray) -> FloatArray:
    """[N, 2, 2] transitions of ``[yaw, yaw_rate]``."""
    n = dt_s.shape[0]
    F = np.broadcast_to(np.eye(2), (n, 2, 2)).copy()
    F[:, 0, 1] = dt_s
    return F


def heading_process_noise(dt_s: FloatArray, yaw_accel_var: FloatArray) -> FloatArray:
    """[N, 2, 2] white-noise angular acceleration Q of ``[yaw, yaw_rate]``."""
    dt2 = dt_s * dt_s
    Q = np.empty((dt_s.shape[0], 2, 2))
    Q[:, 0, 0] = 0.25 * dt2 * dt2 * yaw_accel_var
    Q[:, 0, 1] = Q[:, 1, 0] = 0.5 * dt2 * dt_s * yaw_accel_var
    Q[:, 1, 1] = dt2 * yaw_accel_var
    return Q


def size_process_noise(dt_s: FloatArray, size_var: FloatArray) -> FloatArray:
    """[N, 3, 3] random-walk Q of the box size: ``var * dt * I``."""
    return (dt_s * size_var)[:, None, None] * np.eye(3)


def wrap_angle(a: FloatArray) -> FloatArray:
    """Angles wrapped into [-pi, pi)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def update_position(
    x: FloatArray, P: FloatArray, z: FloatArray, R: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """:func:`update` for ``H = CV_H`` (measure x, y of ``[x, y, vx, vy]``), unrolled.

    Uses the short covariance update ``P = (I - KH) P`` (symmetrised), which for
    the optimal gain equals filterpy's Joseph form up to rounding.

    Args:
        x: [N, 4] predicted states.
        P: [N, 4, 4] predicted covariances.
        z: [N, 2] measured positions.
        R: [N, 2, 2] measurement noise.
    """
    # y = z - Hx
    y = z - x[:, :2]
    # S = HPH' + R  (H picks the first two components)
    PHt = P[:, :, :2]  # [N, 4, 2]
    S = P[:, :2, :2] + R
    det = S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0]
    # S^-1 = adj(S) / |S|,  adj([[a, b], [c, d]]) = [[d, -b], [-c, a]]
    adj = S[:, ::-1, ::-1].transpose(0, 2, 1) * _ADJ_SIGN
    S_inv = np.divide(adj, det[:, None, None], order="C")  # C order: the same matmul as ever
    # K = PH'S^-1
    K = PHt @ S_inv  # [N, 4, 2]
    # x = x + Ky
    x_new = x + (K @ y[:, :, None])[:, :, 0]
    # P = (I-KH)P = P - K(HP), symmetrised (equal to the Joseph form for this optimal K)
    P_new = P - K @ P[:, :2, :]
    return x_new, 0.5 * (P_new + np.swapaxes(P_new, 1, 2))


def update_heading(
    h: FloatArray, Ph: FloatArray, z: FloatArray, r: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """:func:`update` for ``H = HEADING_H`` (a scalar yaw measurement), closed form.

    Args:
        h: [N, 2] predicted ``[yaw, yaw_rate]``.
        Ph: [N, 2, 2] predicted covariances.
        z: [N] measured yaw (already unwrapped around the prediction).
        r: [N] measurement variance.
    """
    # y = z - Hx ; S = HPH' + R ; K = PH'/S
    y = z - h[:, 0]
    S = Ph[:, 0, 0] + r
    K = Ph[:, :, 0] / S[:, None]  # [N, 2]
    # x = x + Ky
    h_new = h + K * y[:, None]
    # P = (I-KH)P = P - K(HP), symmetrised (the Joseph form, for this optimal K)
    Ph_new = Ph - K[:, :, None] * Ph[:, None, 0, :]
    return h_new, 0.5 * (Ph_new + np.swapaxes(Ph_new, 1, 2))


def update_diagonal(
    s: FloatArray, var: FloatArray, z: FloatArray, r: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """:func:`update` for ``H = I`` with diagonal P and R (independent components).

    Args:
        s: [N, D] predicted states.
        var: [N, D] their variances (the diagonal of P).
        z: [N, D] measurements.
        r: [N, D] measurement variances.
    """
    # K = P / (P + R)
    K = var / (var + r)
    # x = x + K(z - x)
    s_new = s + K * (z - s)
    # P = (1-K)^2 P + K^2 R   (Joseph form, diagonal)
    var_new = (1.0 - K) ** 2 * var + K * K * r
    return s_new, var_new
