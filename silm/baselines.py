"""Baselines on the same scene batches: constant velocity, 6-mode CV, Kalman CV (numpy).

Legend: B scenes, N agents, T history, M modes, F future steps.
The constant-velocity ones compute in numpy (:mod:`silm.cv`, the form ``replay run
--model cv`` uses, without torch). Every baseline returns offsets from the current
position in the scene frame, ``loc`` [B, N, M, F, 2] (m), and ``probs`` [B, N, M], like
the network.
The current velocity is the last backward displacement over dt (or the
batch velocity where the previous step is missing), clipped to
``max_speed_mps`` as the network's inputs are.
"""

from __future__ import annotations

import numpy as np
import torch

from silm import cv
from silm.features import SceneBatch


def current_velocity(batch: SceneBatch, dt_s: float, max_speed_mps: float = 40.0) -> torch.Tensor:
    """[B, N, 2] velocity at the current step (m/s, scene frame, as silm.cv's)."""
    return torch.from_numpy(
        cv.current_velocity(
            batch.xy.numpy(), batch.vel.numpy(), batch.valid.numpy(), dt_s, max_speed_mps
        )
    )


def constant_velocity(
    batch: SceneBatch, future_steps: int, dt_s: float, max_speed_mps: float = 40.0
) -> tuple[torch.Tensor, torch.Tensor]:
    """One mode: x(t) = x0 + v t."""
    vel = current_velocity(batch, dt_s, max_speed_mps)  # [B, N, 2]
    t_s = torch.arange(1, future_steps + 1, dtype=vel.dtype) * dt_s  # [F]
    loc = vel[:, :, None, None, :] * t_s[None, None, None, :, None]  # [B, N, 1, F, 2]
    return loc, torch.ones(loc.shape[:3])


def multimodal_constant_velocity(
    batch: SceneBatch,
    future_steps: int,
    dt_s: float,
    num_modes: int = 6,
    max_speed_mps: float = 40.0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """CV fanned out into speed/heading variants (:func:`silm.cv.multimodal_offsets`)."""
    vel = current_velocity(batch, dt_s, max_speed_mps).numpy()  # [B, N, 2]
    loc = torch.from_numpy(cv.multimodal_offsets(vel, future_steps, dt_s, num_modes))
    p = torch.from_numpy(cv.multimodal_probs(num_modes))
    return loc, p.expand(*loc.shape[:2], len(p)).clone()


def kalman_cv(
    batch: SceneBatch,
    future_steps: int,
    dt_s: float,
    accel_std: float = 2.0,
    meas_std_m: float = 0.5,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Kalman filter with a constant-velocity model over the history, then predict F steps."""
    xy = batch.xy.double().numpy()  # [B, N, T, 2]
    valid = (batch.valid & batch.agent_mask.unsqueeze(-1)).numpy()
    b, n, t, _ = xy.shape
    A = b * n
    z_all, ok_all = xy.reshape(A, t, 2), valid.reshape(A, t)
    F_ = np.eye(4)
    F_[0, 2] = F_[1, 3] = dt_s  # state [x, y, vx, vy]
    G = np.array([[dt_s**2 / 2, 0], [0, dt_s**2 / 2], [dt_s, 0], [0, dt_s]])
    Q = G @ G.T * accel_std**2
    H = np.eye(2, 4)
    R = np.eye(2) * meas_std_m**2
    x = np.zeros((A, 4))
    P = np.tile(np.diag([meas_std_m**2, meas_std_m**2, 100.0, 100.0]), (A, 1, 1))
    started = np.zeros(A, dtype=bool)
    for s in range(t):
        ok = ok_all[:, s]
        init = ok & ~started
        x[init, :2] = z_all[init, s]
        started |= init
        upd = ok & ~init & started
        # x = F x ; P = F P F' + Q  (for every started track)
        x[started] = x[started] @ F_.T
        P[started] = F_ @ P[started] @ F_.T + Q
        if upd.any():
            # y = z - H x ; S = H P H' + R ; K = P H' S^-1
            y = z_all[upd, s] - x[upd, :2]
            S = P[upd][:, :2, :2] + R
            K = P[upd][:, :, :2] @ np.linalg.inv(S)
            # x = x + K y ; P = (I - K H) P
            x[upd] = x[upd] + np.einsum("aij,aj->ai", K, y)
            P[upd] = (np.eye(4) - K @ H) @ P[upd]
    vel = x[:, 2:]
    speed = np.linalg.norm(vel, axis=-1, keepdims=True)
    vel = vel * np.minimum(1.0, 40.0 / (speed + 1e-9))
    t_s = np.arange(1, future_steps + 1) * dt_s
    cur = z_all[:, -1]  # offsets are from the measured current position
    pos = x[:, None, :2] + vel[:, None] * t_s[:, None] - cur[:, None]  # [A, F, 2]
    loc = torch.from_numpy(pos.reshape(b, n, 1, future_steps, 2)).float()
    return loc, torch.ones(b, n, 1)
