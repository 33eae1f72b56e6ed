"""Global encoder (eqs. 12-14): attention across all agents at the last observed step.

Legend: B scenes, N agents, H heads, E per-head width, D = d_h.
Edge features {dx, dy, dvx, dvy, cos dtheta, sin dtheta} of the pair (i, j),
expressed in agent i's heading frame, go through an MLP and are added to the
keys and the values of j for query i.

The MLP's last layer is linear, so its [B, N, N, D] output is never built:
``q . (W g + b)`` is computed as ``(W^T q) . g + q . b`` and ``sum_j a (W g + b)``
as ``W (sum_j a g) + b sum_j a``, on the MLP's narrower hidden features ``g``.
"""

from __future__ import annotations

import math
from typing import cast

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
        net = self.edge.net  # Linear -> LayerNorm -> ReLU -> Linear
        g = net[2](net[1](net[0](edge_features(xy, vel, yaw, self.cfg))))  # [B, N, N, G]
        last = cast(nn.Linear, net[3])
        w = last.weight.view(self.heads, -1, last.weight.shape[1])  # [H, E, G]
        bias = last.bias.view(self.heads, -1)  # [H, E]
        n = h.shape[1]
        eye = torch.eye(n, dtype=torch.bool, device=h.device)
        mask = (present.unsqueeze(1) | eye) & present.unsqueeze(2)  # [B, N(i), N(j)]
        for layer in self.layers:
            h = layer(h, (g, w, bias), mask)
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

    def forward(
        self,
        h: torch.Tensor,
        edge: tuple[torch.Tensor, torch.Tensor, torch.Tensor],
        mask: torch.Tensor,
    ) -> torch.Tensor:
        # h [B, N, D]; edge = (g [B, N, N, G], w [H, E, G], bias [H, E]): e_ij = w g_ij + bias
        g, w, bias = edge
        q, k, v = (
            split_heads(p, self.heads) for p in self.qkv(self.norm(h)).chunk(3, dim=-1)
        )  # [B, H, N, E]
        qw = (q.unsqueeze(-2) @ w.unsqueeze(1)).squeeze(-2)  # [B, H, N, G]: w^T q
        q_e = qw.transpose(1, 2) @ g.transpose(-1, -2)  # [B, N(i), H, N(j)]: (w^T q_i) . g_ij
        q_b = (q * bias.unsqueeze(1)).sum(-1, keepdim=True)  # [B, H, N, 1]: q_i . bias
        logits = q @ k.transpose(-1, -2) + q_e.transpose(1, 2) + q_b  # k_j + e_ij
        a = masked_softmax(logits * self.scale, mask.unsqueeze(1))  # [B, H, N, N]
        a_g = (a.transpose(1, 2) @ g).transpose(1, 2)  # [B, H, N, G]: sum_j a_ij g_ij
        a_e = (a_g.unsqueeze(-2) @ w.transpose(-1, -2).unsqueeze(1)).squeeze(-2)  # [B, H, N, E]
        agg = a @ v + a_e + bias.unsqueeze(1) * a.sum(-1, keepdim=True)  # values v_j + e_ij
        h = h + self.drop(self.out(merge_heads(agg)))
        return self.ff(h)
