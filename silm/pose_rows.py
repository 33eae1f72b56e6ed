"""Subjective-intent rows shared by overlapping histories (inference on a tracker's histories).

The histories of consecutive prediction times overlap: at 2 Hz with 5 steps of 0.5 s,
one (agent, step) row is in five scenes. The SI module encodes every row on its own
(the row's keypoints relative to the agent, in the agent's heading frame; eqs. 4-5),
so its output depends on the row alone. :func:`distinct_pose_rows` finds the
distinct rows (in ``map``, float64: the scene frame only rotates and shifts them)
for :meth:`silm.model.SILM.pose_rows`, and :func:`scene_pose` gathers the encoded
rows into a batch's ``z_pose`` for :meth:`silm.model.SILM.forward`.

All of it is numpy: called from the prediction thread, every eager torch operation
would let go of the GIL and wait to get it back from the busy main thread.

Legend: H histories, T steps, K keypoints, U distinct rows, B scenes, N agents, D = d_h.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import torch

from tracking.types import AgentHistory


@dataclass(frozen=True, eq=False)
class PoseRows:
    """The distinct rows of some histories, as :meth:`SILM.pose_rows` takes them.

    Attributes:
        xy: [U, 2] agent position in ``map`` (m), float64.
        yaw: [U] agent heading in ``map`` (rad), float64.
        kp_xyz: [U, K, 3] keypoints in ``map`` (m), float64.
        kp_conf: [U, K] keypoint confidences, float64.
        agent_class: [U] class of the row's agent (its category embedding), int64.
        index: [H, T] row of each history step; ``U`` where the step has no valid
            point (its Z_pose is exactly zero, as the SI module gives it).
    """

    xy: torch.Tensor
    yaw: torch.Tensor
    kp_xyz: torch.Tensor
    kp_conf: torch.Tensor
    agent_class: torch.Tensor
    index: npt.NDArray[np.int64]

    @property
    def count(self) -> int:
        """U, the number of distinct rows."""
        return int(self.yaw.shape[0])

    def inputs(self) -> tuple[torch.Tensor, ...]:
        """The arguments of :meth:`SILM.pose_rows`."""
        return self.xy, self.yaw, self.kp_xyz, self.kp_conf, self.agent_class


_MIX = np.random.default_rng(0x5111).integers(1, 2**63, size=64, dtype=np.uint64) | np.uint64(1)
"""Odd multipliers of the row hash (any values do: equal hashes are checked row by row)."""


def distinct_pose_rows(histories: Sequence[AgentHistory]) -> PoseRows:
    """:func:`distinct_pose_rows_of` the histories (of one length), their arrays stacked."""
    return distinct_pose_rows_of(
        xy=np.stack([a.xy_m for a in histories]),
        yaw=np.stack([a.yaw_rad for a in histories]),
        valid=np.stack([a.valid for a in histories]),
        kp_xyz=np.stack([a.keypoints_xyz_m for a in histories]),
        kp_conf=np.stack([a.keypoints_conf for a in histories]),
        agent_class=np.array([int(a.agent_class) for a in histories], np.int64),
    )


def distinct_pose_rows_of(
    *,
    xy: npt.NDArray[np.float64],
    yaw: npt.NDArray[np.float64],
    valid: npt.NDArray[np.bool_],
    kp_xyz: npt.NDArray[np.float64],
    kp_conf: npt.NDArray[np.float64],
    agent_class: npt.NDArray[np.int64],
) -> PoseRows:
    """The SI inputs of every step of H histories (all of ``T`` steps, in ``map``: ``xy``
    [H, T, 2], ``yaw`` [H, T], ``valid`` [H, T], ``kp_xyz`` [H, T, K, 3], ``kp_conf``
    [H, T, K], ``agent_class`` [H]), one per distinct row.

    Rows are the same when their inputs in ``map`` are (position, heading, keypoints,
    confidences, class; bit for bit): they give the same SI output. Equal rows are
    found through a 64-bit hash of each row and then compared in full.
    """
    h, t = valid.shape
    k = kp_conf.shape[2]
    conf = kp_conf.reshape(h * t, k)
    used = np.flatnonzero(valid.reshape(h * t) & (conf > 0).any(axis=1))  # rows with a point
    cls = np.repeat(np.asarray(agent_class, np.float64), t)
    raw = np.concatenate(
        [
            xy.reshape(h * t, 2),  # map (m)
            yaw.reshape(h * t, 1),  # map (rad)
            kp_xyz.reshape(h * t, 3 * k),  # map (m)
            conf,
            cls[:, None],
        ],
        axis=1,
        dtype=np.float64,
    )[used]  # [rows, 2 + 1 + 3K + K + 1]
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
    x = raw[rep]  # [U, ...] float64
    index = np.full(h * t, len(rep), np.int64)
    index[used] = inverse
    return PoseRows(
        xy=torch.from_numpy(x[:, 0:2]),
        yaw=torch.from_numpy(x[:, 2]),
        kp_xyz=torch.from_numpy(x[:, 3 : 3 + 3 * k].reshape(-1, k, 3)),
        kp_conf=torch.from_numpy(x[:, 3 + 3 * k : 3 + 4 * k]),
        agent_class=torch.from_numpy(x[:, -1].astype(np.int64)),
        index=index.reshape(h, t),
    )


def scene_pose(
    z_rows: npt.NDArray[np.float32],
    index: npt.NDArray[np.int64],
    scenes: Sequence[tuple[int, int]],
    n: int,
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
    table = np.concatenate([z_rows, np.zeros((1, z_rows.shape[1]), z_rows.dtype)])  # row U: 0
    idx = np.full((len(scenes), n, t), u, np.int64)  # padding agents: zeros
    for i, (start, count) in enumerate(scenes):
        idx[i, :count] = index[start : start + count]
    return torch.from_numpy(table[idx])  # [B, N, T, D]
