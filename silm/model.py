"""SILM: subjective intent + local + global encoders and the multimodal decoder.

Legend: B scenes, N agents, T history steps, K keypoints, M modes, F future steps, D = d_h.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any, cast

import torch
from torch import nn

from silm import SILMError
from silm.config import SILMConfig
from silm.features import (
    SceneBatch,
    agent_keypoints,
    keypoint_features,
    node_features,
    reference_yaw,
)
from silm.layers.mlp import MLP
from silm.modules.decoder import ModelOutput, MultimodalDecoder
from silm.modules.global_encoder import GlobalEncoder
from silm.modules.local_encoder import LocalEncoder
from silm.modules.subjective_intent import SubjectiveIntent


class SILM(nn.Module):
    """The joint multi-agent predictor; ``cfg.use_si`` switches the keypoint branch."""

    def __init__(self, cfg: SILMConfig) -> None:
        super().__init__()
        d = cfg.hidden_dim
        self.cfg = cfg
        self.traj = MLP(in_dim=7, hidden_dim=d, out_dim=d)  # z_tra = MLP(n), eq. 5
        self.class_emb = nn.Embedding(num_embeddings=cfg.num_classes, embedding_dim=d)
        self.si = SubjectiveIntent(cfg) if cfg.use_si else None
        in_dim = 2 * d if cfg.use_si else d
        self.local = LocalEncoder(cfg, in_dim=in_dim)
        self.glob = GlobalEncoder(cfg)
        self.decoder = MultimodalDecoder(cfg)

    def forward(self, batch: SceneBatch, z_pose: torch.Tensor | None = None) -> ModelOutput:
        """Joint prediction of every scene of ``batch``.

        ``z_pose`` [B, N, T, D]: the SI module's output, when the caller has it already
        (from :meth:`pose_rows`, zeros on invalid steps and padding); None computes it.
        """
        valid = batch.valid & batch.agent_mask.unsqueeze(-1)  # [B, N, T]
        ref_yaw = self._reference_yaw(batch)  # [B, N] or None
        n_feat = node_features(batch, self.cfg, ref_yaw)  # [B, N, T, 7]
        z = self.traj(n_feat) + self.class_emb(batch.agent_class).unsqueeze(2)  # [B, N, T, D]
        z = z * valid.unsqueeze(-1)
        if self.si is not None:
            z_pose = self.batch_pose(batch) if z_pose is None else z_pose
            z = torch.cat([z, z_pose], dim=-1)  # [B, N, T, 2D], eq. 5
        local = self.local(z, batch.xy, valid, ref_yaw, last_only=True)[:, :, -1]  # [B, N, D] now
        present = valid[:, :, -1]  # [B, N]
        glob = self.glob(
            local, batch.xy[:, :, -1], batch.vel[:, :, -1], batch.yaw[:, :, -1], present
        )
        out = self.decoder(local, glob, present)
        if ref_yaw is None:
            return out
        # agent frame -> scene frame: rotate by +ref_yaw; the scales keep the agent's axes
        c = torch.cos(ref_yaw)[:, :, None, None]
        s = torch.sin(ref_yaw)[:, :, None, None]
        lx, ly = out.loc[..., 0], out.loc[..., 1]
        loc = torch.stack([c * lx - s * ly, s * lx + c * ly], dim=-1)
        return out._replace(loc=loc, scale_yaw=ref_yaw)

    def batch_pose(self, batch: SceneBatch) -> torch.Tensor:
        """[B, N, T, D] Z_pose of every (agent, step) of ``batch``: the SI module (eqs. 4-5)."""
        if self.si is None:
            raise SILMError("this model has no subjective intent module (use_si=False)")
        valid = batch.valid & batch.agent_mask.unsqueeze(-1)  # [B, N, T]
        kp, kp_mask = keypoint_features(batch)
        return self.si(kp, kp_mask & valid.unsqueeze(-1), batch.agent_class)

    def pose_rows(
        self,
        xy: torch.Tensor,
        yaw: torch.Tensor,
        kp_xyz: torch.Tensor,
        kp_conf: torch.Tensor,
        agent_class: torch.Tensor,
    ) -> torch.Tensor:
        """[R, D] Z_pose of single (agent, step) rows: the SI module on each row alone.

        ``xy`` [R, 2], ``yaw`` [R], ``kp_xyz`` [R, K, 3], ``kp_conf`` [R, K] of valid steps,
        in any one frame and float dtype (e.g. ``map`` in float64: the features are
        relative to the agent), ``agent_class`` [R]. A row's output depends on that row
        only, so a caller predicting overlapping histories can encode each row once.
        """
        if self.si is None:
            raise SILMError("this model has no subjective intent module (use_si=False)")
        valid = torch.ones_like(yaw, dtype=torch.bool)
        feats, mask = agent_keypoints(xy, yaw, valid, kp_xyz, kp_conf)  # [R, K, 4], [R, K]
        r, k, c = feats.shape
        dtype = self.class_emb.weight.dtype
        out = self.si(
            feats.to(dtype).view(1, r, 1, k, c), mask.view(1, r, 1, k), agent_class.view(1, r)
        )
        return out.view(r, self.cfg.hidden_dim)  # [1, R, 1, D] -> [R, D]

    def _reference_yaw(self, batch: SceneBatch) -> torch.Tensor | None:
        """Each agent's frame heading (0 = scene frame for ``scene_frame_classes``), or None."""
        if not self.cfg.agent_frame:
            return None
        yaw = reference_yaw(batch)
        for cls in self.cfg.scene_frame_classes:
            yaw = torch.where(batch.agent_class == cls, torch.zeros_like(yaw), yaw)
        return yaw

    def for_inference(self) -> SILM:
        """An eval-mode copy with the same outputs, cheaper to run: the local encoder's
        distance bias keeps only the hidden units that bend within gamma
        (:meth:`LocalEncoder.pruned_dist_bias`). Not for training (other parameters)."""
        clone = copy.deepcopy(self).eval()
        clone.local.dist_bias = clone.local.pruned_dist_bias()
        clone.requires_grad_(False)
        return clone

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())


# Inductor options for CPU inference (0.93x the default options in bench/silm_ab.py): ``freezing``
# folds the weights into the graph as constants (prepacked for MKL), ``cpp_wrapper``
# calls the kernels from C++ instead of Python.
INFERENCE_COMPILE_OPTIONS: dict[str, bool] = {"freezing": True, "cpp_wrapper": True}


def compile_for_inference(model: SILM) -> Callable[[SceneBatch], ModelOutput]:
    """``model`` (its :meth:`SILM.for_inference` copy) through ``torch.compile``, CPU inference.

    Static shapes (one compilation per scene shape, about half a minute each);
    call it under ``torch.inference_mode()``. The weights are frozen into the
    compiled code: a model whose weights change afterwards must be compiled again.
    """
    options: dict[str, Any] = dict(INFERENCE_COMPILE_OPTIONS)
    compiled = torch.compile(model.for_inference(), dynamic=False, options=options)
    return cast(Callable[[SceneBatch], ModelOutput], compiled)
