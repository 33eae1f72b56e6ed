"""Masked multi-head attention that stays finite when a query has no key.

Legend: H heads, Q queries, L keys, E = D / H per-head width; leading dims (...) are batch.
"""

from __future__ import annotations

import math

import torch
from torch import nn


def masked_exp(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Unnormalised softmax weights exp(logits) on ``mask``, exact zeros elsewhere.

    Written out because ``torch.softmax`` and ``amax`` on CPU are an order of
    magnitude slower for the short rows used here (K = 9 keypoints, T steps).
    Softmax is shift invariant, so instead of subtracting the row maximum the
    logits are clamped to +-80 (exp stays finite in float32); real logits
    are far inside that range, so the result equals the textbook softmax.
    """
    return torch.exp(logits.clamp(min=-80.0, max=80.0)) * mask


def masked_softmax(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Softmax over the last dim restricted to ``mask``; rows without a key give zeros."""
    e = masked_exp(logits, mask)
    return e / e.sum(dim=-1, keepdim=True).clamp(min=1e-30)


def weighted_mean(e: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """Softmax-weighted ``values`` [..., L, V] from the unnormalised weights ``e`` [..., Q, L].

    Equals ``masked_softmax(...) @ values`` with ``e`` from :func:`masked_exp`; the
    division acts on the [..., Q, V] product instead of the [..., Q, L] weights.
    """
    return (e @ values) / e.sum(dim=-1, keepdim=True).clamp(min=1e-30)


def split_heads(x: torch.Tensor, heads: int) -> torch.Tensor:
    """[..., L, D] -> [..., H, L, E]."""
    *lead, length, dim = x.shape
    return x.view(*lead, length, heads, dim // heads).transpose(-2, -3)


def merge_heads(x: torch.Tensor) -> torch.Tensor:
    """[..., H, L, E] -> [..., L, D]."""
    x = x.transpose(-2, -3)
    return x.reshape(*x.shape[:-2], x.shape[-2] * x.shape[-1])


class MultiHeadAttention(nn.Module):
    """Scaled dot-product attention with a boolean mask [..., Q, L] and an optional bias."""

    def __init__(self, dim: int, heads: int, kv_dim: int | None = None) -> None:
        super().__init__()
        self.heads = heads
        self.scale = 1.0 / math.sqrt(dim // heads)
        self.q = nn.Linear(in_features=dim, out_features=dim)
        self.kv = nn.Linear(in_features=kv_dim or dim, out_features=2 * dim)
        self.out = nn.Linear(in_features=dim, out_features=dim)

    def forward(
        self,
        x: torch.Tensor,
        memory: torch.Tensor,
        mask: torch.Tensor,
        bias: torch.Tensor | None = None,
    ) -> torch.Tensor:
        q = split_heads(self.q(x) * self.scale, self.heads)  # [..., H, Q, E]
        k, v = self.kv(memory).chunk(2, dim=-1)
        k, v = split_heads(k, self.heads), split_heads(v, self.heads)  # [..., H, L, E]
        logits = q @ k.transpose(-1, -2).contiguous()  # [..., H, Q, L]
        if bias is not None:
            logits = logits + bias
        e = masked_exp(logits, mask.unsqueeze(-3))
        return self.out(merge_heads(weighted_mean(e, v)))  # [..., Q, D]
