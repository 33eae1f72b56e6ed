"""Global encoder (eqs. 12-14): attention across all agents at the last observed step.

Legend: B scenes, N agents, H heads, E per-head width, D = d_h.
Edge features {dx, dy, dvx, dvy, cos dtheta, sin dtheta} of the pair (i, j),
expressed in agent i's heading frame, go through an MLP and are added to the
keys and the values of j for query i.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from silm.config import SILMConfig
from silm.layers.attention import masked_softmax, merge_heads, split_heads
from silm.layers.mlp import MLP
from silm.layers.transformer import FeedForward


def edge_features(
    xy: torch.Tensor, vel: torch.Tensor, yaw: torch.Tensor, cfg: SILMConfig
) -> torch.Tensor:
    """[B, N, N, 6] features of the pair (i, j) in agent i's frame from the current step."""
    # xy, vel [B, N, 2]; yaw [B, N]; pairs built per component (trailing dims of 2 are slow)
    speed = torch.sqrt(vel[..., 0] ** 2 + vel[..., 1] ** 2)  # [B, N]
    cap = torch.clamp(cfg.max_speed_mps / (speed + 1e-9), max=1.0) / cfg.vel_scale_mps
    vx, vy = vel[..., 0] * cap, vel[..., 1] * cap
    x, y = xy[..., 0] / cfg.pos_scale_m, xy[..., 1] / cfg.pos_scale_m
    ci, si = torch.cos(yaw), torch.sin(yaw)  # [B, N]
    c, s = ci.unsqueeze(2), si.unsqueeze(2)  # [B, N(i), 1]

    def pair(a: torch.Tensor) -> torch.Tensor:  # [B, N] -> [B, N(i), N(j)] a_j - a_i
        return a.unsqueeze(1) - a.unsqueeze(2)

    dx, dy, dvx, dvy = pair(x), pair(y), pair(vx), pair(vy)
    # scene -> agent i's heading frame; cos/sin of yaw_j - yaw_i by the angle-difference identities
    feats = [
        (c * dx + s * dy).clamp(-20, 20),
        (-s * dx + c * dy).clamp(-20, 20),
        c * dvx + s * dvy,
        -s * dvx + c * dvy,
        ci.unsqueeze(1) * c + si.unsqueeze(1) * s,
        si.unsqueeze(1) * c - ci.unsqueeze(1) * s,
    ]
    return torch.stack(feats, dim=-1)  # [B, N, N, 6]


class GlobalEncoder(nn.Module):
    """One or more global interaction layers over all agents of a scene."""

    def __init__(self, cfg: SILMConfig) -> None:
        super().__init__()
        d = cfg.hidden_dim
        self.cfg = cfg
        self.heads = cfg.num_heads
        self.scale = 1.0 / math.sqrt(d // cfg.num_heads)
        self.edge = MLP(in_dim=6, hidden_dim=d // 2, out_dim=d)
        self.layers = nn.ModuleList([_GlobalLayer(cfg) for _ in range(cfg.global_layers)])

    def forward(
        self,
        h: torch.Tensor,
        xy: torch.Tensor,
        vel: torch.Tensor,
        yaw: torch.Tensor,
        present: torch.Tensor,
    ) -> torch.Tensor:
        # h [B, N, D]; xy, vel [B, N, 2]; yaw [B, N]; present [B, N] -> [B, N, D]
        e = self.edge(edge_features(xy, vel, yaw, self.cfg))  # [B, N, N, D]
        n = h.shape[1]
        eye = torch.eye(n, dtype=torch.bool, device=h.device)
        mask = (present.unsqueeze(1) | eye) & present.unsqueeze(2)  # [B, N(i), N(j)]
        for layer in self.layers:
            h = layer(h, e, mask)
        return h


class _GlobalLayer(nn.Module):
    def __init__(self, cfg: SILMConfig) -> None:
        super().__init__()
        d = cfg.hidden_dim
        self.heads = cfg.num_heads
        self.scale = 1.0 / math.sqrt(d // cfg.num_heads)
        self.norm = nn.LayerNorm(normalized_shape=d)
        self.qkv = nn.Linear(in_features=d, out_features=3 * d)
        self.out = nn.Linear(in_features=d, out_features=d)
        self.drop = nn.Dropout(p=cfg.dropout)
        self.ff = FeedForward(dim=d, dropout=cfg.dropout)

    def forward(self, h: torch.Tensor, e: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        # h [B, N, D], e [B, N, N, D], mask [B, N, N]
        b, n, d = h.shape
        hh = self.heads
        q, k, v = (
            split_heads(p, hh) for p in self.qkv(self.norm(h)).chunk(3, dim=-1)
        )  # [B, H, N, E]
        e_h = e.view(b, n, n, hh, d // hh)  # [B, N(i), N(j), H, E]
        logits = q @ k.transpose(-1, -2) + torch.einsum("bhie,bijhe->bhij", q, e_h)
        a = masked_softmax(logits * self.scale, mask.unsqueeze(1))  # [B, H, N, N]
        agg = a @ v + torch.einsum("bhij,bijhe->bhie", a, e_h)  # values v_j + e_ij
        h = h + self.drop(self.out(merge_heads(agg)))
        return self.ff(h)
