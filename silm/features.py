"""Scene tensors: scene arrays (:mod:`silm.scene`) -> padded, ego-centric torch batches.

Shape legend: B scenes, N agents, T history steps (the last is the current
step), F future steps, K = 9 keypoints. Frames: see :mod:`silm.scene`. The
network itself is translation invariant (it sees only displacements and
relative positions), so the choice of origin changes nothing but rounding.

Keypoints enter the network relative to their agent: x, y in the agent's
heading frame at that step, z as height above the agent's lowest valid
point, plus the confidence (0 = absent or masked).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
import torch

from silm import SILMError
from silm.config import SILMConfig
from silm.scene import (
    B8,
    F32,
    F64,
    I64,
    SceneArrays,
    SceneColumns,
    derived_keypoint_arrays,
    histories_from_scene,
    map_to_scene_xy,
    rot2,
    scene_from_columns,
    scene_from_histories,
    scene_reference,
    scene_to_map_xy,
)

__all__ = [
    "B8",
    "F32",
    "F64",
    "I64",
    "SceneArrays",
    "SceneBatch",
    "SceneColumns",
    "agent_keypoints",
    "collate",
    "derived_keypoint_arrays",
    "histories_from_scene",
    "keypoint_features",
    "map_to_scene_xy",
    "node_features",
    "reference_yaw",
    "rot2",
    "rotate_batch",
    "scene_from_columns",
    "scene_from_histories",
    "scene_reference",
    "scene_to_map_xy",
    "to_frame",
]


@dataclass(frozen=True, eq=False)
class SceneBatch:
    """Padded batch of scenes (torch); ``agent_mask`` marks real agents."""

    agent_class: torch.Tensor  # [B, N] long
    xy: torch.Tensor  # [B, N, T, 2]
    vel: torch.Tensor  # [B, N, T, 2]
    yaw: torch.Tensor  # [B, N, T]
    valid: torch.Tensor  # [B, N, T] bool
    kp_xyz: torch.Tensor  # [B, N, T, K, 3]
    kp_conf: torch.Tensor  # [B, N, T, K]
    fut_xy: torch.Tensor  # [B, N, F, 2]
    fut_valid: torch.Tensor  # [B, N, F] bool
    scored: torch.Tensor  # [B, N] bool
    agent_mask: torch.Tensor  # [B, N] bool

    def replace(self, **changes: torch.Tensor) -> SceneBatch:
        data = {f.name: getattr(self, f.name) for f in fields(self)}
        data.update(changes)
        return SceneBatch(**data)


def collate(scenes: Sequence[SceneArrays], future_steps: int | None = None) -> SceneBatch:
    """Pad scenes to the largest agent count and stack them into a batch."""
    if not scenes:
        raise SILMError("cannot collate an empty list of scenes")
    b = len(scenes)
    n = max(1, max(s.num_agents for s in scenes))
    t, k = scenes[0].xy.shape[1], scenes[0].kp_conf.shape[2]
    f = scenes[0].fut_xy.shape[1] if future_steps is None else future_steps
    if any(s.fut_xy.shape[1] not in (0, f) for s in scenes):
        raise SILMError("scenes of one batch must share the number of future steps")

    def pad(name: str, tail: tuple[int, ...], dtype: type) -> torch.Tensor:
        out: np.ndarray = np.zeros((b, n, *tail), dtype=dtype)
        for i, s in enumerate(scenes):
            arr = getattr(s, name)
            out[i, : arr.shape[0], ...] = arr
        return torch.from_numpy(out)

    has_future = all(s.fut_xy.shape[1] == f for s in scenes) and f > 0
    mask = np.zeros((b, n), dtype=bool)
    for i, s in enumerate(scenes):
        mask[i, : s.num_agents] = True
    return SceneBatch(
        agent_class=pad("agent_class", (), np.int64),
        xy=pad("xy", (t, 2), np.float32),
        vel=pad("vel", (t, 2), np.float32),
        yaw=pad("yaw", (t,), np.float32),
        valid=pad("valid", (t,), np.bool_),
        kp_xyz=pad("kp_xyz", (t, k, 3), np.float32),
        kp_conf=pad("kp_conf", (t, k), np.float32),
        fut_xy=pad("fut_xy", (f, 2), np.float32) if has_future else torch.zeros(b, n, f, 2),
        fut_valid=pad("fut_valid", (f,), np.bool_)
        if has_future
        else torch.zeros(b, n, f, dtype=torch.bool),
        scored=pad("scored", (), np.bool_),
        agent_mask=torch.from_numpy(mask),
    )


def rotate_batch(batch: SceneBatch, angle_rad: torch.Tensor) -> SceneBatch:
    """Rotate every scene b by ``angle_rad[b]`` about the scene origin (augmentation)."""
    c, s = torch.cos(angle_rad), torch.sin(angle_rad)
    rot = torch.stack([torch.stack([c, -s], -1), torch.stack([s, c], -1)], -2)  # [B, 2, 2]

    def turn(x: torch.Tensor) -> torch.Tensor:  # [B, ..., 2] -> rotated
        shape = x.shape
        flat = x.reshape(shape[0], -1, 2)  # [B, P, 2]
        return (flat @ rot.transpose(1, 2)).reshape(shape)

    kp = torch.cat([turn(batch.kp_xyz[..., :2].contiguous()), batch.kp_xyz[..., 2:]], dim=-1)
    yaw = batch.yaw + angle_rad.view(-1, 1, 1) * batch.valid
    return batch.replace(
        xy=turn(batch.xy), vel=turn(batch.vel), yaw=yaw, kp_xyz=kp, fut_xy=turn(batch.fut_xy)
    )


def reference_yaw(batch: SceneBatch) -> torch.Tensor:
    """[B, N] each agent's heading at its last valid step (0 for an agent with none)."""
    t = batch.valid.shape[-1]
    steps = torch.arange(1, t + 1, device=batch.valid.device)
    last = (batch.valid * steps).argmax(dim=-1, keepdim=True)  # [B, N, 1]
    return batch.yaw.gather(-1, last).squeeze(-1) * batch.valid.any(dim=-1)


def to_frame(
    x: torch.Tensor, y: torch.Tensor, c: torch.Tensor, s: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Components (x, y) rotated by -yaw, with c, s = cos, sin(yaw): scene -> that frame."""
    return c * x + s * y, c * y - s * x


def node_features(
    batch: SceneBatch, cfg: SILMConfig, ref_yaw: torch.Tensor | None = None
) -> torch.Tensor:
    """[B, N, T, 7] eq. 3 node features {dx, dy, vx, vy, cos yaw, sin yaw} + has-previous flag.

    Displacements and speeds are clipped to ``max_speed_mps`` and scaled;
    every feature is zero at masked steps. With ``ref_yaw`` [B, N] the
    vectors and the heading are expressed in each agent's reference frame.
    """
    valid = batch.valid
    has_prev = torch.zeros_like(valid)
    has_prev[..., 1:] = valid[..., 1:] & valid[..., :-1]
    disp = torch.zeros_like(batch.xy)
    disp[..., 1:, :] = batch.xy[..., 1:, :] - batch.xy[..., :-1, :]  # [B, N, T, 2]
    disp = disp * has_prev[..., None]
    disp = _clip_norm(disp, cfg.max_speed_mps * cfg.dt_s) / cfg.pos_scale_m
    vel = _clip_norm(batch.vel, cfg.max_speed_mps) / cfg.vel_scale_mps
    yaw = batch.yaw
    if ref_yaw is not None:
        c, s = torch.cos(ref_yaw)[..., None], torch.sin(ref_yaw)[..., None]  # [B, N, 1]
        disp = torch.stack(to_frame(disp[..., 0], disp[..., 1], c, s), dim=-1)
        vel = torch.stack(to_frame(vel[..., 0], vel[..., 1], c, s), dim=-1)
        yaw = yaw - ref_yaw[..., None]
    feats = torch.cat(
        [
            disp,
            vel,
            torch.cos(yaw)[..., None],
            torch.sin(yaw)[..., None],
            has_prev[..., None].float(),
        ],
        dim=-1,
    )
    return feats * valid[..., None]


def keypoint_features(batch: SceneBatch) -> tuple[torch.Tensor, torch.Tensor]:
    """([B, N, T, K, 4] agent-relative keypoints (x, y, z, conf), [B, N, T, K] point mask)."""
    return agent_keypoints(batch.xy, batch.yaw, batch.valid, batch.kp_xyz, batch.kp_conf)


def agent_keypoints(
    xy: torch.Tensor,
    yaw: torch.Tensor,
    valid: torch.Tensor,
    kp_xyz: torch.Tensor,
    kp_conf: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`keypoint_features` of any leading shape (...) and frame: the keypoints
    relative to the agent, in its heading frame, and their mask.

    Args: ``xy`` [..., 2], ``yaw`` [...], ``valid`` [...], ``kp_xyz`` [..., K, 3] and
    ``kp_conf`` [..., K], all in one frame (the scene's, or ``map`` in float64).
    Returns ([..., K, 4] (x, y, z, conf), [..., K] point mask).
    """
    kp_mask = (kp_conf > 0) & valid[..., None]
    rel = kp_xyz[..., :2] - xy[..., None, :]  # [..., K, 2] frame axes
    c, s = torch.cos(yaw)[..., None], torch.sin(yaw)[..., None]
    x_a = c * rel[..., 0] + s * rel[..., 1]  # frame -> agent heading frame
    y_a = -s * rel[..., 0] + c * rel[..., 1]
    z = kp_xyz[..., 2]
    big = torch.finfo(z.dtype).max
    z_min = torch.where(kp_mask, z, torch.full_like(z, big)).amin(dim=-1, keepdim=True)
    z_rel = torch.where(kp_mask, z - z_min, torch.zeros_like(z))
    feats = torch.stack(
        [x_a.clamp(-10, 10), y_a.clamp(-10, 10), z_rel.clamp(0, 5), kp_conf], dim=-1
    )
    return feats * kp_mask[..., None], kp_mask


def _clip_norm(v: torch.Tensor, max_norm: float) -> torch.Tensor:
    norm = v.norm(dim=-1, keepdim=True)
    return v * torch.clamp(max_norm / (norm + 1e-9), max=1.0)
