"""Two-layer perceptron with layer norm, the small block used all over the model."""

from __future__ import annotations

import torch
from torch import nn


class MLP(nn.Module):
    """Linear -> LayerNorm -> ReLU -> Linear."""

    def __init__(self, in_dim: int, hidden_dim: int, out_dim: int) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(in_features=in_dim, out_features=hidden_dim),
            nn.LayerNorm(normalized_shape=hidden_dim),
            nn.ReLU(inplace=True),
            nn.Linear(in_features=hidden_dim, out_features=out_dim),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)
