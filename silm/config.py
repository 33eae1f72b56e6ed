"""The one frozen configuration of the SILM room, saved inside every checkpoint.

Defaults follow Table I of the SILM paper (d_h = 64, alpha = 0.5, gamma = 40 m,
Adam lr 5e-4, weight decay 1e-4, batch 32, 128 epochs) and Protocol A's timing
(5 history steps, 6 future steps at 2 Hz, M = 6 modes).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from silm import SILMError

NUM_CLASSES = 4  # tracking.types.AgentClass: UNKNOWN, VEHICLE, PEDESTRIAN, CYCLIST


@dataclass(frozen=True)
class SILMConfig:
    """Model, feature and training hyperparameters (Table I defaults)."""

    # timing
    history_steps: int = 5  # T, current step included
    future_steps: int = 6  # F
    dt_s: float = 0.5
    num_modes: int = 6  # M
    num_keypoints: int = 9  # K
    num_classes: int = NUM_CLASSES
    # network
    hidden_dim: int = 64  # d_h
    si_dim: int = 32  # width of the keypoint tokens inside the SI encoder
    num_heads: int = 4
    # attention heads of the SI encoder over its K keypoint tokens: one head of width si_dim
    # (ApolloScape val: as accurate as 4 heads of 8, and 10 % faster at N = 64; MODEL_CARD.md)
    si_heads: int = 1
    alpha: float = 0.5  # eq. 8 mixing of the node feature and the neighbour attention
    learned_gate: bool = False  # HiVT-style learned gate instead of the fixed alpha
    radius_m: float = 40.0  # gamma: local-encoder neighbourhood
    temporal_layers: int = 1
    global_layers: int = 1
    si_layers: int = 1
    decoder_layers: int = 1
    dropout: float = 0.1
    use_si: bool = True  # False: the SI ablation (no keypoint branch)
    # each agent's inputs, neighbour offsets and outputs in its own heading frame at its last
    # observed step (HiVT-style rotation invariance); outputs are rotated back to the scene frame
    agent_frame: bool = True
    # classes left in the scene frame under agent_frame: a pedestrian's motion heading is too
    # noisy to serve as a frame (ApolloScape val: pedestrians worse in their own frame)
    scene_frame_classes: tuple[int, ...] = (2,)  # AgentClass.PEDESTRIAN
    # input robustness (ApolloScape has implied speeds up to 145 m/s)
    max_speed_mps: float = 40.0
    pos_scale_m: float = 10.0  # divides displacements / relative positions fed to MLPs
    vel_scale_mps: float = 10.0
    min_scale_m: float = 0.01  # floor of the Laplace scale
    # training (Table I)
    lr: float = 5e-4
    weight_decay: float = 1e-4
    batch_size: int = 32
    epochs: int = 128
    seed: int = 0
    rotate_augment: bool = True
    # per-AgentClass loss weights (UNKNOWN, VEHICLE, PEDESTRIAN, CYCLIST); () = every agent alike
    loss_class_weights: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if self.hidden_dim % self.num_heads or self.si_dim % self.si_heads:
            raise SILMError("hidden_dim must be divisible by num_heads, si_dim by si_heads")
        if not 0.0 <= self.alpha <= 1.0:
            raise SILMError(f"alpha must be in [0, 1], got {self.alpha}")
        if self.history_steps < 2 or self.future_steps < 1 or self.num_modes < 1:
            raise SILMError("need history_steps >= 2, future_steps >= 1, num_modes >= 1")
        w = self.loss_class_weights
        if w and (len(w) != self.num_classes or min(w) < 0 or max(w) <= 0):
            raise SILMError(f"loss_class_weights needs {self.num_classes} weights >= 0, got {w}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SILMConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        data = dict(data)
        data.setdefault("agent_frame", False)  # checkpoints from before the field: scene frame
        data.setdefault("si_heads", data.get("num_heads", 4))  # before the field: num_heads
        data["scene_frame_classes"] = tuple(data.get("scene_frame_classes", ()))
        data["loss_class_weights"] = tuple(data.get("loss_class_weights", ()))
        unknown = set(data) - known
        if unknown:
            raise SILMError(f"unknown SILMConfig fields: {sorted(unknown)}")
        return cls(**data)

    def replace(self, **changes: Any) -> SILMConfig:
        return dataclasses.replace(self, **changes)
