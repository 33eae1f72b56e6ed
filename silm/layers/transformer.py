"""Pre-norm Transformer blocks built on the masked attention."""

from __future__ import annotations

import torch
from torch import nn

from silm.layers.attention import MultiHeadAttention


class FeedForward(nn.Module):
    """Pre-norm position-wise feed-forward with a residual."""

    def __init__(self, dim: int, dropout: float) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(normalized_shape=dim)
        self.net = nn.Sequential(
            nn.Linear(in_features=dim, out_features=2 * dim),
            nn.ReLU(inplace=True),
            nn.Dropout(p=dropout),
            nn.Linear(in_features=2 * dim, out_features=dim),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.net(self.norm(x))


class EncoderBlock(nn.Module):
    """Self-attention under a boolean mask [..., L, L], then feed-forward (pre-norm)."""

    def __init__(self, dim: int, heads: int, dropout: float) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(normalized_shape=dim)
        self.attn = MultiHeadAttention(dim=dim, heads=heads)
        self.drop = nn.Dropout(p=dropout)
        self.ff = FeedForward(dim=dim, dropout=dropout)

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        h = self.norm(x)
        x = x + self.drop(self.attn(x=h, memory=h, mask=mask))
        return self.ff(x)

    def forward_last(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """[..., 1, D]: :meth:`forward`'s output at the last position only."""
        h = self.norm(x)
        out = x[..., -1:, :] + self.drop(
            self.attn(x=h[..., -1:, :], memory=h, mask=mask[..., -1:, :])
        )
        return self.ff(out)


class DecoderBlock(nn.Module):
    """Self-attention among queries, cross-attention to a memory, feed-forward (pre-norm)."""

    def __init__(self, dim: int, heads: int, dropout: float) -> None:
        super().__init__()
        self.norm_s = nn.LayerNorm(normalized_shape=dim)
        self.self_attn = MultiHeadAttention(dim=dim, heads=heads)
        self.norm_q = nn.LayerNorm(normalized_shape=dim)
        self.norm_m = nn.LayerNorm(normalized_shape=dim)
        self.cross = MultiHeadAttention(dim=dim, heads=heads)
        self.drop = nn.Dropout(p=dropout)
        self.ff = FeedForward(dim=dim, dropout=dropout)

    def forward(
        self,
        x: torch.Tensor,
        self_mask: torch.Tensor,
        memory: torch.Tensor,
        cross_mask: torch.Tensor,
    ) -> torch.Tensor:
        # x: [B, N, M, D] mode queries; memory: [B, N, D] scene tokens
        b, n, m, d = x.shape
        h = self.norm_s(x)
        x = x + self.drop(self.self_attn(x=h, memory=h, mask=self_mask))  # among the M modes
        q = self.norm_q(x).view(b, n * m, d)  # [B, N x M, D]
        mem = self.norm_m(memory)
        x = x + self.drop(self.cross(x=q, memory=mem, mask=cross_mask)).view(b, n, m, d)
        return self.ff(x)
