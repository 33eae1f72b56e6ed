"""The constant-velocity baselines in numpy, and the predictor ``replay run --model cv`` uses.

No torch: a run with the baseline neither imports torch (about 1.4 s of CPU and 100+ MB)
nor forks a worker for it. :mod:`silm.baselines` gives the same numbers on torch batches
(it calls these functions), for ``silm eval``.

Legend: N agents (any leading axes), T history, M modes, F future steps. Offsets are
from the current position in the scene frame, ``loc`` [..., M, F, 2] (m), float32 as the
network's outputs. The current velocity is the last backward displacement over dt (or
the recorded velocity where the previous step is missing), clipped to ``max_speed_mps``
as the network's inputs are.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from silm import SILMError
from silm.scene import (
    F32,
    SceneColumns,
    SceneInput,
    ScenePrediction,
    aligned_columns,
    empty_prediction,
    scene_from_columns,
    scene_prediction,
)

# 6-mode CV: (speed factor, heading change over the horizon in rad); mode 0 is plain CV.
MULTIMODAL_CV_MODES: tuple[tuple[float, float], ...] = (
    (1.0, 0.0),
    (1.0, 0.3),
    (1.0, -0.3),
    (0.6, 0.0),
    (1.3, 0.0),
    (0.0, 0.0),
)
MULTIMODAL_CV_PROBS: tuple[float, ...] = (0.4, 0.15, 0.15, 0.1, 0.1, 0.1)


def current_velocity(
    xy: F32, vel: F32, valid: npt.NDArray[np.bool_], dt_s: float, max_speed_mps: float = 40.0
) -> F32:
    """[..., 2] velocity at the current step (m/s) of histories ``xy``, ``vel`` [..., T, 2]
    (float32) and ``valid`` [..., T]."""
    both = valid[..., -1] & valid[..., -2]
    disp = (xy[..., -1, :] - xy[..., -2, :]) / np.float32(dt_s)
    v = np.where(both[..., None], disp, vel[..., -1, :]).astype(np.float32)
    speed = np.sqrt(np.sum(v * v, axis=-1, keepdims=True, dtype=np.float32))
    scale = np.minimum(np.float32(max_speed_mps) / (speed + np.float32(1e-9)), np.float32(1.0))
    return (v * scale).astype(np.float32)


def multimodal_offsets(vel: F32, future_steps: int, dt_s: float, num_modes: int = 6) -> F32:
    """[..., M, F, 2] CV fanned out into speed/heading variants (``MULTIMODAL_CV_MODES``)
    from current velocities ``vel`` [..., 2]; ``num_modes`` <= 6."""
    modes = MULTIMODAL_CV_MODES[:num_modes]
    steps = np.arange(1, future_steps + 1, dtype=np.float32)  # [F]
    outs = []
    for factor, turn in modes:
        # heading changes linearly over the horizon: yaw rate = turn / horizon
        ang = (np.float32(turn) * steps / np.float32(future_steps)).astype(np.float32)  # [F]
        c, s = np.cos(ang), np.sin(ang)
        vx = vel[..., 0:1] * np.float32(factor)  # [..., 1]
        vy = vel[..., 1:2] * np.float32(factor)
        step_vel = np.stack([c * vx - s * vy, s * vx + c * vy], axis=-1)  # [..., F, 2]
        # summed in float64, as torch sums float32 (same values as silm.baselines had)
        summed = np.cumsum(step_vel, axis=-2, dtype=np.float64).astype(np.float32)
        outs.append(summed * np.float32(dt_s))
    return np.stack(outs, axis=-3).astype(np.float32)


def multimodal_probs(num_modes: int) -> npt.NDArray[np.float32]:
    """[M] the modes' weights (normalised)."""
    p = np.array(MULTIMODAL_CV_PROBS[:num_modes], dtype=np.float32)
    return p / np.float32(p.sum(dtype=np.float64))  # for 6 modes, torch's float32 sum to the bit


class ConstantVelocityPredictor:
    """The multimodal constant-velocity baseline over scenes (histories or columns), with
    :class:`silm.predictor.Predictor`'s interface; no weights, no torch."""

    name = "constant-velocity"
    checkpoint_sha256 = None

    def __init__(
        self, history_steps: int = 5, dt_s: float = 0.5, future_steps: int = 6, num_modes: int = 6
    ) -> None:
        if not 1 <= num_modes <= 6:
            raise SILMError(f"constant_velocity supports 1..6 modes, got {num_modes}")
        self.history_steps = history_steps
        self.dt_s = dt_s
        self.future_steps = future_steps
        self.num_modes = num_modes

    def prepare(self) -> None:
        """Nothing to set up (the interface of :meth:`Predictor.prepare`)."""

    def config_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "checkpoint_sha256": self.checkpoint_sha256,
            "history_steps": self.history_steps,
            "dt_s": self.dt_s,
            "future_steps": self.future_steps,
            "num_modes": self.num_modes,
        }

    def predict(self, scenes: Sequence[SceneInput | SceneColumns]) -> list[ScenePrediction]:
        """Predict every scene (each agent on its own: the baseline is not joint)."""
        probs = multimodal_probs(self.num_modes).astype(np.float64)
        out = []
        for s in scenes:
            c = aligned_columns(s, self.history_steps, self.dt_s)
            if c is None:
                out.append(empty_prediction(s, self.num_modes, self.future_steps, self.dt_s))
                continue
            a = scene_from_columns(c)
            vel = current_velocity(a.xy, a.vel, a.valid, self.dt_s)  # [N, 2]
            loc = multimodal_offsets(vel, self.future_steps, self.dt_s, self.num_modes)
            p = np.broadcast_to(probs, (a.num_agents, self.num_modes))
            out.append(scene_prediction(a, loc.astype(np.float64), p, self.dt_s))
        return out
