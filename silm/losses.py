"""Training loss (eqs. 16-18): winner-mode cross-entropy + Laplace NLL on the winner.

Legend: B scenes, N agents, M modes, F future steps.
Distances are plain L2 (EVALUATION.md). Agents count when they are real and
have every future step (``fut_valid.all``).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch.nn import functional

from silm.features import to_frame
from silm.modules.decoder import ModelOutput


class LossTerms(NamedTuple):
    """Summed loss (eq. 18) and its two parts, averaged over the loss agents."""

    total: torch.Tensor
    classification: torch.Tensor
    regression: torch.Tensor
    num_agents: int


def winner_mode(loc: torch.Tensor, fut_xy: torch.Tensor) -> torch.Tensor:
    """[...] index of the mode of smallest mean L2 error; loc [..., M, F, 2], fut [..., F, 2]."""
    err = (loc - fut_xy.unsqueeze(-3)).norm(dim=-1).mean(dim=-1)  # [..., M]
    return err.argmin(dim=-1)


def laplace_nll(loc: torch.Tensor, scale: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Elementwise negative log-likelihood of a Laplace(loc, scale) at target."""
    return torch.log(2.0 * scale) + (target - loc).abs() / scale


def silm_loss(
    out: ModelOutput,
    fut_xy: torch.Tensor,
    loss_mask: torch.Tensor,
    agent_weight: torch.Tensor | None = None,
) -> LossTerms:
    """Loss over agents in ``loss_mask`` [B, N]; fut_xy [B, N, F, 2] offsets from now (m).

    ``agent_weight`` [B, N] turns both means over agents into weighted means.
    """
    loc, scale, logits = out.loc[loss_mask], out.scale[loss_mask], out.logits[loss_mask]
    target = fut_xy[loss_mask]  # [A, F, 2]
    a = target.shape[0]
    if a == 0:
        zero = out.loc.sum() * 0.0
        return LossTerms(zero, zero, zero, 0)
    best = winner_mode(loc.detach(), target)  # [A]
    w = None if agent_weight is None else agent_weight[loss_mask]  # [A]
    cls = _mean(functional.cross_entropy(logits, best, reduction="none"), w)  # eq. 16
    idx = torch.arange(a, device=loc.device)
    win = loc[idx, best]  # [A, F, 2]
    if out.scale_yaw is not None:  # the scales are per axis of the agent's frame
        yaw = out.scale_yaw[loss_mask]
        c, s = torch.cos(yaw)[:, None], torch.sin(yaw)[:, None]  # [A, 1]
        win = torch.stack(to_frame(win[..., 0], win[..., 1], c, s), dim=-1)
        target = torch.stack(to_frame(target[..., 0], target[..., 1], c, s), dim=-1)
    reg = _mean(laplace_nll(win, scale[idx, best], target).mean(dim=(-1, -2)), w)  # eq. 17
    return LossTerms(cls + reg, cls, reg, a)  # eq. 18


def _mean(per_agent: torch.Tensor, weight: torch.Tensor | None) -> torch.Tensor:
    if weight is None:
        return per_agent.mean()
    return (per_agent * weight).sum() / weight.sum().clamp(min=1e-12)
