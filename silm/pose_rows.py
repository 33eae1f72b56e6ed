"""Subjective-intent rows shared by overlapping histories (inference on a tracker's histories).

The histories of consecutive prediction times overlap: at 2 Hz with 5 steps of 0.5 s,
one (agent, step) row is in five scenes. The SI module encodes every row on its own
(the row's keypoints relative to the agent, in the agent's heading frame; eqs. 4-5),
so its output depends on the row alone. :func:`distinct_pose_rows` computes those
inputs once per distinct row, in ``map`` (float64, then float32; the scene frame
only rotates and shifts them), and :func:`scene_pose` gathers the encoded rows
into a batch's ``z_pose`` for :meth:`silm.model.SILM.forward`.

Legend: H histories, T steps, K keypoints, U distinct rows, B scenes, N agents, D = d_h.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import torch

from silm.features import agent_keypoints
from tracking.types import AgentHistory


@dataclass(frozen=True, eq=False)
class PoseRows:
    """The distinct rows of some histories, as the SI module takes them.

    Attributes:
        kp_feats: [U, K, 4] keypoints relative to the agent (x, y, z, conf).
        kp_mask: [U, K] valid points.
        agent_class: [U] class of the row's agent (its category embedding).
        index: [H, T] row of each history step; ``U`` where the step has no valid
            point (its Z_pose is exactly zero, as the SI module gives it).
    """

    kp_feats: torch.Tensor
    kp_mask: torch.Tensor
    agent_class: torch.Tensor
    index: npt.NDArray[np.int64]

    @property
    def count(self) -> int:
        """U, the number of distinct rows."""
        return int(self.kp_feats.shape[0])


_MIX = np.random.default_rng(0x5111).integers(1, 2**63, size=64, dtype=np.uint64) | np.uint64(1)
"""Odd multipliers of the row hash (any values do: equal hashes are checked row by row)."""


def distinct_pose_rows(histories: Sequence[AgentHistory]) -> PoseRows:
    """The SI inputs of every step of ``histories`` (all of ``T`` steps), one per distinct row.

    Rows are the same when their inputs in ``map`` are (position, heading, keypoints,
    confidences, class; bit for bit): they give the same SI output. Equal rows are
    found through a 64-bit hash of each row and then compared in full.
    """
    h, t = len(histories), len(histories[0].valid) if histories else 0
    k = histories[0].keypoints_conf.shape[1] if histories else 0
    valid = np.stack([a.valid for a in histories]).reshape(h * t)  # [H x T]
    conf = np.stack([a.keypoints_conf for a in histories]).reshape(h * t, k)
    used = np.flatnonzero(valid & (conf > 0).any(axis=1))  # rows with a valid point
    cls = np.repeat(np.array([int(a.agent_class) for a in histories], np.float64), t)
    raw = np.concatenate([
        np.stack([a.xy_m for a in histories]).reshape(h * t, 2),  # map (m)
        np.stack([a.yaw_rad for a in histories]).reshape(h * t, 1),  # map (rad)
        np.stack([a.keypoints_xyz_m for a in histories]).reshape(h * t, 3 * k),  # map (m)
        conf, cls[:, None],
    ], axis=1, dtype=np.float64)[used]  # [rows, 2 + 1 + 3K + K + 1]  # fmt: skip
    bits = raw.view(np.uint64)
    key = (bits * _MIX[: bits.shape[1]]).sum(axis=1)  # wraps modulo 2^64
    _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    clash = np.flatnonzero((bits != bits[first[inverse]]).any(axis=1))  # equal hash, other row
    # hash clashes (vanishingly rare): equal rows hash alike, so the clashing rows are told
    # apart among themselves, in full
    _, c_first, c_inverse = np.unique(bits[clash], axis=0, return_index=True, return_inverse=True)
    rep = np.concatenate([first, clash[c_first]])  # a representative of each distinct row, [U]
    inverse[clash] = len(first) + c_inverse.reshape(-1)
    x = torch.from_numpy(raw[rep])  # [U, ...] float64
    feats, mask = agent_keypoints(
        x[:, 0:2], x[:, 2], torch.ones(len(rep), dtype=torch.bool),
        x[:, 3 : 3 + 3 * k].reshape(-1, k, 3), x[:, 3 + 3 * k : 3 + 4 * k],
    )  # fmt: skip
    index = np.full(h * t, len(rep), np.int64)
    index[used] = inverse
    return PoseRows(
        kp_feats=feats.float(),
        kp_mask=mask,
        agent_class=x[:, -1].long(),
        index=index.reshape(h, t),
    )


def scene_pose(
    z_rows: torch.Tensor, index: npt.NDArray[np.int64], scenes: Sequence[tuple[int, int]], n: int
) -> torch.Tensor:
    """[B, N, T, D] ``z_pose`` of a batch from the encoded rows.

    Args:
        z_rows: [U, D] the SI output of :class:`PoseRows`' rows.
        index: [H, T] :attr:`PoseRows.index`.
        scenes: per scene of the batch (in batch order), its first history and its
            number of agents (the histories of a scene are consecutive, in agent order).
        n: N, the batch's padded agent count.
    """
    u, t = z_rows.shape[0], index.shape[1]
    table = torch.cat([z_rows, z_rows.new_zeros(1, z_rows.shape[1])])  # row U: zeros
    idx = np.full((len(scenes), n, t), u, np.int64)  # padding agents: zeros
    for i, (start, count) in enumerate(scenes):
        idx[i, :count] = index[start : start + count]
    return table[torch.from_numpy(idx)]  # [B, N, T, D]
