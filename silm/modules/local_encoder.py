"""Local encoder (eqs. 6-11): neighbour attention per step within gamma, then causal time.

Legend: B scenes, N agents, T steps, H heads, E per-head width, C = 2 d_h (or d_h
without SI) node width, D = d_h.

Neighbour attention at step t: q_i, k_j, v_j from the concatenated features;
the relative position r_ij = x_j - x_i enters the logits through a learned
direction term u_i . r_ij and a learned distance bias b(|r_ij|), and the
values through a linear embedding W r_ij (aggregated exactly as
W sum_j a_ij r_ij). Edges with |r_ij| > gamma or a masked end are removed;
the agent itself is always a neighbour of a valid step. With a reference
heading per agent (``cfg.agent_frame``) r_ij is expressed in agent i's frame.
"""

from __future__ import annotations

import math
from typing import cast

import torch
from torch import nn
from torch.nn import functional

from silm.config import SILMConfig
from silm.features import to_frame
from silm.layers.attention import masked_softmax, merge_heads, split_heads
from silm.layers.mlp import MLP
from silm.layers.transformer import EncoderBlock


class LocalEncoder(nn.Module):
    """Agent-agent attention within gamma per step, mixed with alpha; causal temporal encoder."""

    def __init__(self, cfg: SILMConfig, in_dim: int) -> None:
        super().__init__()
        self.cfg = cfg
        self.heads = cfg.num_heads
        self.scale = 1.0 / math.sqrt(in_dim // cfg.num_heads)
        self.qkv = nn.Linear(in_features=in_dim, out_features=3 * in_dim)
        self.direction = nn.Linear(in_features=in_dim, out_features=2 * cfg.num_heads)
        self.dist_bias = nn.Sequential(
            nn.Linear(in_features=1, out_features=16),
            nn.ReLU(inplace=True),
            nn.Linear(in_features=16, out_features=cfg.num_heads),
        )
        self.rel_value = nn.Linear(in_features=2 * cfg.num_heads, out_features=in_dim)
        self.out = nn.Linear(in_features=in_dim, out_features=in_dim)
        self.gate = (
            MLP(in_dim=2 * in_dim, hidden_dim=in_dim, out_dim=in_dim) if cfg.learned_gate else None
        )
        self.norm = nn.LayerNorm(normalized_shape=in_dim)
        self.proj = nn.Linear(in_features=in_dim, out_features=cfg.hidden_dim)
        self.time_pos = nn.Parameter(torch.zeros(cfg.history_steps, cfg.hidden_dim))
        nn.init.normal_(self.time_pos, std=0.02)
        self.temporal = nn.ModuleList(
            [
                EncoderBlock(dim=cfg.hidden_dim, heads=cfg.num_heads, dropout=cfg.dropout)
                for _ in range(cfg.temporal_layers)
            ]
        )
        self.out_norm = nn.LayerNorm(normalized_shape=cfg.hidden_dim)

    def neighbour_attention(
        self,
        z: torch.Tensor,
        xy: torch.Tensor,
        valid: torch.Tensor,
        ref_yaw: torch.Tensor | None = None,
    ) -> torch.Tensor:
        # z [B, T, N, C], xy [B, T, N, 2] (m), valid [B, T, N], ref_yaw [B, N] -> [B, T, N, C]
        b, t, n, _ = z.shape
        h = self.heads
        # r_ij = x_j - x_i per component (ops on a trailing dim of 2 are slow on CPU)
        x, y = xy[..., 0] / self.cfg.pos_scale_m, xy[..., 1] / self.cfg.pos_scale_m  # [B, T, N]
        rel_x = x.unsqueeze(-2) - x.unsqueeze(-1)  # [B, T, N(i), N(j)] in pos_scale units
        rel_y = y.unsqueeze(-2) - y.unsqueeze(-1)
        dist = torch.sqrt(rel_x * rel_x + rel_y * rel_y)  # [B, T, N, N]
        if ref_yaw is not None:  # r_ij in agent i's frame
            c, s = torch.cos(ref_yaw)[:, None, :, None], torch.sin(ref_yaw)[:, None, :, None]
            rel_x, rel_y = to_frame(rel_x, rel_y, c, s)
        eye = torch.eye(n, dtype=torch.bool, device=z.device)
        mask = ((dist <= self.cfg.radius_m / self.cfg.pos_scale_m) & valid.unsqueeze(-2)) | eye
        mask = mask & valid.unsqueeze(-1)  # [B, T, N, N]; rows of masked steps are empty
        q, k, v = (split_heads(p, h) for p in self.qkv(z).chunk(3, dim=-1))  # [B, T, H, N, E]
        u = self.direction(z).view(b, t, n, h, 2)  # [B, T, N, H, 2]
        logits = (q @ k.transpose(-1, -2)) * self.scale  # [B, T, H, N, N]
        u = u.permute(0, 1, 3, 2, 4).unsqueeze(-2)  # [B, T, H, N(i), 1, 2]
        rel_x, rel_y = rel_x.unsqueeze(2), rel_y.unsqueeze(2)  # [B, T, 1, N, N]
        logits = logits + u[..., 0] * rel_x + u[..., 1] * rel_y  # u_i . r_ij
        logits = logits + self._dist_bias(dist)
        a = masked_softmax(logits, mask.unsqueeze(2))  # [B, T, H, N, N]
        agg = merge_heads(a @ v)  # [B, T, N, C]
        agg_rel = torch.stack([(a * rel_x).sum(-1), (a * rel_y).sum(-1)], dim=-1)  # [B, T, H, N, 2]
        agg_rel = agg_rel.transpose(2, 3).reshape(b, t, n, 2 * h)  # sum_j a_ij r_ij
        return self.out(agg) + self.rel_value(agg_rel)

    def _dist_bias(self, dist: torch.Tensor) -> torch.Tensor:
        """[B, T, H, N, N] learned distance bias b(|r_ij|) from ``dist`` [B, T, N, N].

        ``dist_bias`` is Linear(1, 16) -> ReLU -> Linear(16, H); its first layer on
        a scalar is written as one fused multiply-add (a matmul of inner size 1 is slow).
        """
        first, last = cast(nn.Linear, self.dist_bias[0]), cast(nn.Linear, self.dist_bias[2])
        hidden = torch.addcmul(first.bias, dist.unsqueeze(-1), first.weight.view(-1)).relu_()
        return functional.linear(hidden, last.weight, last.bias).permute(0, 1, 4, 2, 3)

    def forward(
        self,
        z: torch.Tensor,
        xy: torch.Tensor,
        valid: torch.Tensor,
        ref_yaw: torch.Tensor | None = None,
        last_only: bool = False,
    ) -> torch.Tensor:
        """[B, N, T, D] features per step, or [B, N, 1, D] of the current step (``last_only``).

        With ``last_only`` the last temporal layer computes only the current step's
        query (the causal mask makes it independent of the other queries), which is
        all the predictor uses; the values are the same as the last step of the full output.
        """
        # z [B, N, T, C], xy [B, N, T, 2], valid [B, N, T], ref_yaw [B, N]
        b, n, t, _ = z.shape
        # contiguous [B, T, N, C]: a strided input sends the linears down a slow matmul path
        attn = self.neighbour_attention(
            z.transpose(1, 2).contiguous(), xy.transpose(1, 2), valid.transpose(1, 2), ref_yaw
        )
        attn = attn.transpose(1, 2)  # [B, N, T, C]
        if self.gate is not None:
            alpha = torch.sigmoid(self.gate(torch.cat([z, attn], dim=-1)))
        else:
            alpha = torch.full_like(z[..., :1], self.cfg.alpha)
        mixed = alpha * z + (1.0 - alpha) * attn  # eq. 8
        x = self.proj(self.norm(mixed)) + self.time_pos[:t]  # [B, N, T, D]
        x = x * valid.unsqueeze(-1)
        causal = torch.ones(t, t, dtype=torch.bool, device=z.device).tril()  # key s <= query t
        eye = torch.eye(t, dtype=torch.bool, device=z.device)
        tmask = (causal & valid.unsqueeze(-2)) | eye  # [B, N, T, T]
        x = x.reshape(b * n, t, -1)
        tmask = tmask.reshape(b * n, t, t)
        for i, block in enumerate(self.temporal):
            last = last_only and i == len(self.temporal) - 1
            x = cast(EncoderBlock, block).forward_last(x, tmask) if last else block(x, tmask)
        return self.out_norm(x).view(b, n, x.shape[1], -1)
