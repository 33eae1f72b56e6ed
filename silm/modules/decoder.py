"""Multimodal predictor (eq. 15): gated local/global fusion, M mode queries, trajectories.

Legend: B scenes, N agents, M modes, F future steps, D = d_h.
Outputs are in the scene frame, relative to each agent's current position:
``loc`` [B, N, M, F, 2] (m), Laplace ``scale`` [B, N, M, F, 2] (m), ``logits`` [B, N, M].
The scales are per axis of the frame the decoder worked in: the scene axes, or,
when ``scale_yaw`` [B, N] is set, the axes rotated by it (the agent's frame).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import nn
from torch.nn import functional

from silm.config import SILMConfig
from silm.layers.mlp import MLP
from silm.layers.transformer import DecoderBlock


class ModelOutput(NamedTuple):
    """Raw network output in the scene frame, offsets from the current positions."""

    loc: torch.Tensor  # [B, N, M, F, 2] (m)
    scale: torch.Tensor  # [B, N, M, F, 2] (m)
    logits: torch.Tensor  # [B, N, M]
    scale_yaw: torch.Tensor | None = None  # [B, N] axes of ``scale``; None: the scene axes


class MultimodalDecoder(nn.Module):
    """Gate delta = sigmoid(MLP(global)); Transformer decoder with M learned mode queries."""

    def __init__(self, cfg: SILMConfig) -> None:
        super().__init__()
        d = cfg.hidden_dim
        self.cfg = cfg
        self.gate = MLP(in_dim=d, hidden_dim=d, out_dim=d)
        self.mode_queries = nn.Parameter(torch.randn(cfg.num_modes, d) * 0.1)
        self.blocks = nn.ModuleList(
            [
                DecoderBlock(dim=d, heads=cfg.num_heads, dropout=cfg.dropout)
                for _ in range(cfg.decoder_layers)
            ]
        )
        self.norm = nn.LayerNorm(normalized_shape=d)
        self.loc = MLP(in_dim=d, hidden_dim=d, out_dim=cfg.future_steps * 2)
        self.scale = MLP(in_dim=d, hidden_dim=d, out_dim=cfg.future_steps * 2)
        self.logit = MLP(in_dim=d, hidden_dim=d, out_dim=1)

    def forward(
        self, local: torch.Tensor, glob: torch.Tensor, present: torch.Tensor
    ) -> ModelOutput:
        # local, glob [B, N, D]; present [B, N]
        b, n, _ = local.shape
        m, f = self.cfg.num_modes, self.cfg.future_steps
        delta = torch.sigmoid(self.gate(glob))
        fused = delta * glob + (1.0 - delta) * local  # eq. 15, [B, N, D]
        x = fused.unsqueeze(2) + self.mode_queries  # [B, N, M, D]
        self_mask = torch.ones(b, n, m, m, dtype=torch.bool, device=local.device)
        cross_mask = present.unsqueeze(1).expand(b, n * m, n)  # [B, N x M, N]
        for block in self.blocks:
            x = block(x, self_mask, fused, cross_mask)
        x = self.norm(x)
        steps = self.loc(x).view(b, n, m, f, 2) * self.cfg.pos_scale_m * self.cfg.dt_s
        loc = steps.cumsum(dim=-2)  # per-step displacements -> offsets from now
        scale = functional.softplus(self.scale(x).view(b, n, m, f, 2)) + self.cfg.min_scale_m
        return ModelOutput(loc=loc, scale=scale, logits=self.logit(x).squeeze(-1))
