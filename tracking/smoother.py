"""Offline Rauch-Tung-Striebel smoothing of a finished track (filterpy's ``rts_smoother``).

Used for the reference future in scoring: the smoothed position and velocity
at each state use every detection of the track, past and future. Heading,
size and keypoints stay as filtered.
"""

from __future__ import annotations

import numpy as np

from tracking import TrackingError
from tracking.config import TrackerConfig
from tracking.kalman import cv_process_noise, cv_transition
from tracking.store import COV0, VX, VY, X, Y, new_state, states_to_arrays
from tracking.types import FloatArray, Track, TrackState

_DEFAULT_CONFIG: list[TrackerConfig] = []  # built once, on first use


def smooth_track(track: Track, config: TrackerConfig | None = None) -> Track:
    """RTS-smoothed copy of ``track`` (constant-velocity model of its class).

    Args:
        track: a finished track whose states carry ``state_cov`` (as the
            tracker writes them); states without it use their position
            covariance and a zero velocity covariance.
        config: the tracker's configuration (its process noise); default
            ``TrackerConfig()``.

    Returns:
        The same track with smoothed x, y, vx, vy and covariances.

    Raises:
        TrackingError: the class has no noise configured, or stamps do not increase.
    """
    if config is None:
        if not _DEFAULT_CONFIG:
            _DEFAULT_CONFIG.append(TrackerConfig())
        config = _DEFAULT_CONFIG[0]
    noise = config.noise.get(track.agent_class)
    if noise is None:
        raise TrackingError(f"no noise configured for class {track.agent_class.name}")
    if len(track.states) < 2:
        return track
    t, rows, _ = states_to_arrays(track.states)
    dt_s = np.diff(t) * 1e-9  # [n-1]
    if np.any(dt_s <= 0.0):
        raise TrackingError(f"track {track.track_id}: state stamps do not increase")
    n = len(t)
    Xs = rows[:, [X, Y, VX, VY]]
    Ps = rows[:, COV0:].reshape(n, 4, 4)
    # Fs[k], Qs[k] take state k to k+1 (the last entries are unused)
    dt_full = np.append(dt_s, dt_s[-1])
    Fs = cv_transition(dt_full)
    Qs = cv_process_noise(dt_full, np.full(n, noise.accel_std_mps2**2))
    xs, Pss = rts_smooth(Xs, Ps, Fs, Qs)
    states = tuple(map(_smoothed, track.states, xs.tolist(), Pss.reshape(n, 16).tolist()))
    return Track(track.track_id, track.agent_class, track.status, states, track.label)


def _smoothed(s: TrackState, x: list[float], P: list[float]) -> TrackState:
    """``dataclasses.replace(s, x_m=x[0], ..., state_cov=tuple(P))``, without its overhead."""
    return new_state(
        s.t_ns,
        x[0],
        x[1],
        x[2],
        x[3],
        s.yaw_rad,
        s.length_m,
        s.width_m,
        s.height_m,
        s.z_m,
        s.yaw_rate_rps,
        s.keypoints,
        (P[0], P[1], P[5]),
        s.updated,
        tuple(P),
    )


def rts_smooth(
    x: FloatArray, P: FloatArray, F: FloatArray, Q: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """filterpy's ``rts_smoother`` (the same numbers), the steps that use only filtered
    estimates done for all states at once; the backward pass then only adds the corrections.

    Args:
        x: [n, D] filtered states.
        P: [n, D, D] their covariances.
        F: [n, D, D] ``F[k]`` takes state ``k`` to ``k + 1`` (``F[n - 1]`` unused).
        Q: [n, D, D] the process noise of that step.

    Returns:
        The smoothed states [n, D] and covariances [n, D, D].
    """
    x, P = x.copy(), P.copy()
    F, Q, Ft = F[:-1], Q[:-1], np.swapaxes(F[:-1], 1, 2)
    # (with the filtered P and x of each step)
    # P_pred = F P F' + Q
    P_pred = F @ P[:-1] @ Ft + Q
    # K = P F' P_pred^-1
    K = P[:-1] @ Ft @ np.linalg.inv(P_pred)
    # x_pred = F x
    x_pred = (F @ x[:-1, :, None])[:, :, 0]
    xk, Pk, Kk, x_p, P_p = list(x), list(P), list(K), list(x_pred), list(P_pred)  # row views
    for k in range(len(x) - 2, -1, -1):
        # x = x + K (x_smooth[k + 1] - x_pred)
        xk[k] += Kk[k] @ (xk[k + 1] - x_p[k])
        # P = P + K (P_smooth[k + 1] - P_pred) K'
        Pk[k] += Kk[k] @ (Pk[k + 1] - P_p[k]) @ Kk[k].T
    return x, P
