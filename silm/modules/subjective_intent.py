"""Subjective Intent module (eqs. 4-5): keypoints of each agent and step -> Z_pose.

Legend: B scenes, N agents, T steps, K keypoints, S = si_dim token width, D = d_h.
Every (agent, step) row is encoded with its keypoint mask (no data-dependent
row selection, so the forward has static shapes); rows without a valid
keypoint give a zero Z_pose, so masked keypoints carry no information.
"""

from __future__ import annotations

import torch
from torch import nn

from silm.config import SILMConfig
from silm.layers.transformer import EncoderBlock


class SubjectiveIntent(nn.Module):
    """Per-point embedding + point-index/category embeddings -> Transformer over K -> pool."""

    def __init__(self, cfg: SILMConfig) -> None:
        super().__init__()
        s = cfg.si_dim
        self.point_in = nn.Linear(in_features=4, out_features=s)  # (x, y, z, conf)
        self.point_index = nn.Embedding(num_embeddings=cfg.num_keypoints, embedding_dim=s)
        self.category = nn.Embedding(num_embeddings=cfg.num_classes, embedding_dim=s)
        self.blocks = nn.ModuleList(
            [
                EncoderBlock(dim=s, heads=cfg.si_heads, dropout=cfg.dropout)
                for _ in range(cfg.si_layers)
            ]
        )
        self.norm = nn.LayerNorm(normalized_shape=s)
        self.out = nn.Linear(in_features=s, out_features=cfg.hidden_dim)
        self.hidden_dim = cfg.hidden_dim

    def forward(
        self, kp_feats: torch.Tensor, kp_mask: torch.Tensor, agent_class: torch.Tensor
    ) -> torch.Tensor:
        # kp_feats [B, N, T, K, 4], kp_mask [B, N, T, K], agent_class [B, N] -> [B, N, T, D]
        b, n, t, k, _ = kp_feats.shape
        rows = kp_mask.any(dim=-1).reshape(b * n * t, 1)  # [R, 1]: rows with a valid point
        feats = kp_feats.reshape(b * n * t, k, 4)  # [R, K, 4]
        mask = kp_mask.reshape(b * n * t, k)  # [R, K]
        cls = agent_class.unsqueeze(-1).expand(b, n, t).reshape(-1)  # [R]
        x = self.point_in(feats) + self.point_index.weight[None] + self.category(cls)[:, None]
        attn_mask = mask[:, None, :].expand(-1, k, -1)  # [R, K, K] keys = valid points
        for block in self.blocks:
            x = block(x, attn_mask)
        x = self.norm(x)
        w = mask.unsqueeze(-1).to(x.dtype)  # masked mean over K
        pooled = (x * w).sum(dim=1) / w.sum(dim=1).clamp(min=1.0)  # [R, S]
        out = self.out(pooled) * rows  # rows without a valid point give exact zeros
        return out.view(b, n, t, self.hidden_dim)
