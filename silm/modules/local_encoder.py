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
from silm.layers.attention import masked_exp, merge_heads, split_heads, weighted_mean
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
        """[B, T, N, C] neighbour attention of each agent at each step.

        The position terms are evaluated without [N, N] tensors of offsets:
        u_i . R_i^T r_ij = (R_i u_i) . (x_j - x_i) is a rank-2 product, appended to
        q / k as three more columns (R_i u_i, -(R_i u_i) . x_i against x_j, 1), and
        sum_j a_ij r_ij = sum_j a_ij x_j - x_i (the weights of a valid row sum to one)
        comes out of the value product as two more columns (x_j), then R_i^T.
        Only the distance |r_ij| is formed per pair, for gamma and the distance bias.
        """
        # z [B, T, N, C], xy [B, T, N, 2] (m), valid [B, T, N], ref_yaw [B, N] -> [B, T, N, C]
        b, t, n, _ = z.shape
        h = self.heads
        # contiguous [B, T, N] components (ops on a trailing dim of 2 are slow on CPU)
        x = (xy[..., 0] / self.cfg.pos_scale_m).contiguous()  # pos_scale units
        y = (xy[..., 1] / self.cfg.pos_scale_m).contiguous()
        rel_x = x.unsqueeze(-2) - x.unsqueeze(-1)  # [B, T, N(i), N(j)]
        rel_y = y.unsqueeze(-2) - y.unsqueeze(-1)
        dist = torch.sqrt(rel_x * rel_x + rel_y * rel_y)  # [B, T, N, N]
        eye = torch.eye(n, dtype=torch.bool, device=z.device)
        mask = ((dist <= self.cfg.radius_m / self.cfg.pos_scale_m) & valid.unsqueeze(-2)) | eye
        mask = mask & valid.unsqueeze(-1)  # [B, T, N, N]; rows of masked steps are empty
        q, k, v = (split_heads(p, h) for p in self.qkv(z).chunk(3, dim=-1))  # [B, T, H, N, E]
        u = self.direction(z).view(b, t, n, h, 2).transpose(2, 3)  # [B, T, H, N, 2]
        ux, uy = u[..., 0], u[..., 1]  # [B, T, H, N]
        if ref_yaw is not None:  # R_i u_i: the direction term in agent i's frame
            c, s = torch.cos(ref_yaw)[:, None, None, :], torch.sin(ref_yaw)[:, None, None, :]
            ux, uy = c * ux - s * uy, s * ux + c * uy
        px, py = x.unsqueeze(2), y.unsqueeze(2)  # [B, T, 1, N]
        pos = torch.stack([px, py], dim=-1).expand(b, t, h, n, 2)  # [B, T, H, N, 2] x_j
        q_aug = torch.cat(
            [q * self.scale, ux[..., None], uy[..., None], -(ux * px + uy * py)[..., None]], dim=-1
        )
        k_aug = torch.cat([k, pos, torch.ones_like(k[..., :1])], dim=-1)
        logits = q_aug @ k_aug.transpose(-1, -2)  # [B, T, H, N, N] q.k / sqrt(E) + u_i . r_ij
        e = masked_exp(logits + self._dist_bias(dist), mask.unsqueeze(2))  # [B, T, H, N, N]
        out = weighted_mean(e, torch.cat([v, pos], dim=-1))  # [B, T, H, N, E + 2]
        agg = merge_heads(out[..., :-2].contiguous())  # [B, T, N, C]
        w = valid.unsqueeze(2).to(z.dtype)  # [B, T, 1, N]: the row weights' sum
        sx, sy = out[..., -2] - w * px, out[..., -1] - w * py  # sum_j a_ij r_ij, [B, T, H, N]
        if ref_yaw is not None:
            sx, sy = to_frame(sx, sy, c, s)
        agg_rel = torch.stack([sx, sy], dim=-1).transpose(2, 3).reshape(b, t, n, 2 * h)
        return self.out(agg) + self.rel_value(agg_rel)

    def _dist_bias(self, dist: torch.Tensor) -> torch.Tensor:
        """[B, T, H, N, N] learned distance bias b(|r_ij|) from ``dist`` [B, T, N, N].

        ``dist_bias`` is Linear(1, M) -> ReLU -> Linear(M, H) (M = 16, or fewer after
        :meth:`pruned_dist_bias`); its first layer on
        a scalar is written as one fused multiply-add (a matmul of inner size 1 is slow).
        """
        first, last = cast(nn.Linear, self.dist_bias[0]), cast(nn.Linear, self.dist_bias[2])
        hidden = torch.addcmul(first.bias, dist.unsqueeze(-1), first.weight.view(-1)).relu_()
        return functional.linear(hidden, last.weight, last.bias).permute(0, 1, 4, 2, 3)

    def pruned_dist_bias(self) -> nn.Sequential:
        """``dist_bias`` keeping only the hidden units that bend on [0, gamma]; equal there.

        b(d) = c + sum_k w_k relu(a_k d + b_k) is piecewise linear in d with kinks
        at t_k = -b_k / a_k. With relu(a d + b) = a relu(d - t) for a > 0 and
        (a d + b) + |a| relu(d - t) for a < 0, every unit whose kink lies outside
        (0, gamma) is affine or zero on the distances that matter (d >= 0; pairs
        beyond gamma are masked out), so it folds into one linear unit relu(d) = d.
        The result has the same Linear(1, m) -> ReLU -> Linear(m, H) form, with m the
        number of kinks inside plus one (7 instead of 16 in the bundled checkpoint).
        """
        first, last = cast(nn.Linear, self.dist_bias[0]), cast(nn.Linear, self.dist_bias[2])
        with torch.no_grad():
            a = first.weight.view(-1).double()  # [16]
            b = first.bias.double()
            w = last.weight.double()  # [H, 16]
            c0, c1 = last.bias.double().clone(), torch.zeros_like(last.bias, dtype=torch.float64)
            kinks, gains = [], []
            d_max = self.cfg.radius_m / self.cfg.pos_scale_m
            for k in range(a.numel()):
                ak, bk, wk = float(a[k]), float(b[k]), w[:, k]
                if ak == 0.0:
                    c0 += wk * max(bk, 0.0)
                    continue
                t = -bk / ak
                inside = 0.0 < t < d_max
                if (ak > 0 and t <= 0.0) or (ak < 0 and (t >= d_max or inside)):
                    c0, c1 = c0 + wk * bk, c1 + wk * ak  # the affine part a d + b
                if inside:
                    kinks.append(t)
                    gains.append(wk * abs(ak))
            m = len(kinks) + 1
            pruned = nn.Sequential(nn.Linear(1, m), nn.ReLU(inplace=True), nn.Linear(m, self.heads))
            new_first, new_last = cast(nn.Linear, pruned[0]), cast(nn.Linear, pruned[2])
            new_first.weight.fill_(1.0)
            new_first.bias.copy_(torch.tensor([-t for t in kinks] + [0.0]))  # relu(d) = d
            new_last.weight.copy_(torch.stack([*gains, c1], dim=1))
            new_last.bias.copy_(c0)
        return pruned.to(first.weight.dtype)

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
