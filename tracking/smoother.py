"""Offline Rauch-Tung-Striebel smoothing of a finished track (filterpy's ``rts_smoother``).

Used for the reference future in scoring: the smoothed position and velocity
at each state use every detection of the track, past and future. Heading,
size and keypoints stay as filtered.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from filterpy.kalman import rts_smoother

from tracking import TrackingError
from tracking.config import TrackerConfig
from tracking.kalman import cv_process_noise, cv_transition
from tracking.store import COV0, VX, VY, X, Y, states_to_arrays
from tracking.types import Track, TrackState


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
    cfg = config or TrackerConfig()
    noise = cfg.noise.get(track.agent_class)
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
    xs, Pss, _, _ = rts_smoother(Xs, Ps, Fs, Qs)
    states: list[TrackState] = []
    for s, x, P in zip(track.states, xs.tolist(), Pss, strict=True):
        states.append(
            dataclasses.replace(
                s,
                x_m=x[0],
                y_m=x[1],
                vx_mps=x[2],
                vy_mps=x[3],
                position_cov_m2=(float(P[0, 0]), float(P[0, 1]), float(P[1, 1])),
                state_cov=tuple(P.ravel().tolist()),
            )
        )
    return dataclasses.replace(track, states=tuple(states))
