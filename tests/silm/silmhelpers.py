"""Random scene batches for the SILM tests."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from silm.features import SceneBatch
from tracking.types import AgentClass, AgentHistory


def random_batch(
    b: int = 2,
    n: int = 6,
    t: int = 5,
    f: int = 6,
    k: int = 9,
    seed: int = 0,
    spread_m: float = 15.0,
) -> SceneBatch:
    g = torch.Generator().manual_seed(seed)
    xy0 = torch.randn(b, n, 1, 2, generator=g) * spread_m
    vel = torch.randn(b, n, 1, 2, generator=g) * 3.0
    steps = torch.arange(t, dtype=torch.float32).view(1, 1, t, 1) * 0.5
    xy = xy0 + vel * steps
    fut = xy[:, :, -1:] + vel * (torch.arange(1, f + 1, dtype=torch.float32).view(1, 1, f, 1) * 0.5)
    yaw = torch.atan2(vel[..., 1], vel[..., 0]).expand(b, n, t).clone()
    kp = xy.unsqueeze(-2) + torch.randn(b, n, t, k, 2, generator=g)
    kp = torch.cat([kp, torch.rand(b, n, t, k, 1, generator=g)], dim=-1)
    return SceneBatch(
        agent_class=torch.randint(0, 4, (b, n), generator=g),
        xy=xy,
        vel=vel.expand(b, n, t, 2).clone(),
        yaw=yaw,
        valid=torch.ones(b, n, t, dtype=torch.bool),
        kp_xyz=kp,
        kp_conf=torch.rand(b, n, t, k, generator=g) + 0.1,
        fut_xy=fut,
        fut_valid=torch.ones(b, n, f, dtype=torch.bool),
        scored=torch.ones(b, n, dtype=torch.bool),
        agent_mask=torch.ones(b, n, dtype=torch.bool),
    )


def history(
    track_id: int,
    x0: float,
    y0: float,
    vx: float,
    vy: float,
    t: int = 5,
    cls: AgentClass = AgentClass.VEHICLE,
) -> AgentHistory:
    s = np.arange(t) * 0.5
    xy = np.stack([x0 + vx * s, y0 + vy * s], axis=-1)
    kp = np.zeros((t, 9, 3))
    kp[..., :2] = xy[:, None]
    return AgentHistory(
        track_id=track_id,
        agent_class=cls,
        t_ns=2_000_000_000,
        dt_s=0.5,
        xy_m=xy,
        vel_mps=np.tile([vx, vy], (t, 1)),
        yaw_rad=np.full(t, math.atan2(vy, vx)),
        valid=np.ones(t, bool),
        keypoints_xyz_m=kp,
        keypoints_conf=np.ones((t, 9)),
        size_m=np.array([4.0, 2.0, 1.5]),
    )


def write_apollo_files(folder: Path, names: Sequence[str], frames: int) -> Path:
    """ApolloScape-format files with a vehicle, a pedestrian and a cyclist moving steadily."""
    rows = []
    for f in range(frames):
        rows.append(f"{f} 1 1 {f * 1.0:.3f} 0.0 0.0 4.0 2.0 1.5 0.0")
        rows.append(f"{f} 2 3 5.0 {f * 0.5:.3f} 0.0 0.5 0.5 1.7 0.0")
        rows.append(f"{f} 3 4 -5.0 {-f * 1.5:.3f} 0.0 1.8 0.6 1.6 0.0")
    folder.mkdir(parents=True, exist_ok=True)
    for name in names:
        (folder / name).write_text("\n".join(rows) + "\n")
    return folder
