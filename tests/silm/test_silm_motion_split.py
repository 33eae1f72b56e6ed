"""Moving / static agents reported apart: the 1 m rule and the evaluation rows (no data)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from silmhelpers import random_batch

from silm import SILMError
from silm.evaluate import baseline_methods, evaluate, format_table
from silm.features import SceneArrays
from silm.metrics import MOVING_THRESHOLD_M, moving_mask


def test_moving_mask_uses_current_to_last_future_step() -> None:
    cur = np.zeros((3, 2))
    gt = np.zeros((3, 6, 2))
    gt[0, :, 0] = np.linspace(0.2, 1.0, 6)  # exactly 1 m at the end: moving
    gt[1, :3, 0] = 5.0  # wanders off and comes back: static (only the last step counts)
    gt[2, :, 1] = np.linspace(0.1, 0.99, 6)  # just under 1 m: static
    assert MOVING_THRESHOLD_M == 1.0
    assert moving_mask(cur, gt).tolist() == [True, False, False]
    with pytest.raises(SILMError):
        moving_mask(cur[:2], gt)


def _scene(batch_i: int) -> SceneArrays:
    b = random_batch(b=1, n=6, seed=batch_i)
    fut = b.fut_xy.clone()
    fut[0, :3] = b.xy[0, :3, -1:].expand(-1, 6, -1)  # agents 0-2 stand still in the future
    cls = torch.tensor([[1, 2, 3, 1, 2, 3]])
    return SceneArrays(
        track_ids=np.arange(6),
        agent_class=cls[0].numpy(),
        xy=b.xy[0].numpy(),
        vel=b.vel[0].numpy(),
        yaw=b.yaw[0].numpy(),
        valid=b.valid[0].numpy(),
        kp_xyz=b.kp_xyz[0].numpy(),
        kp_conf=b.kp_conf[0].numpy(),
        fut_xy=fut[0].numpy(),
        fut_valid=b.fut_valid[0].numpy(),
        scored=np.ones(6, bool),
        origin_xy=np.zeros(2, np.float32),
        yaw_ref=0.0,
        t_ns=0,
    )


def test_evaluate_reports_moving_and_static_apart() -> None:
    scenes = [_scene(i) for i in range(4)]
    moving_now = [
        moving_mask(s.xy[:, -1], s.fut_xy) for s in scenes
    ]  # agents 3-5: 3 m/s-ish random velocities, almost surely >= 1 m
    n_moving = int(sum(m.sum() for m in moving_now))
    res = evaluate(scenes, baseline_methods(6, 0.5, 6), k=6)
    cv = res["constant velocity"]
    assert cv["moving"]["count"] + cv["static"]["count"] == cv["count"] == 24
    assert cv["moving"]["count"] == n_moving and cv["static"]["count"] >= 12
    assert cv["moving"]["minFDE"] < 1e-3  # the moving ones are on straight lines
    assert cv["static"]["minFDE"] > cv["moving"]["minFDE"]
    mcv = res["multimodal CV (6 modes)"]
    assert mcv["static"]["minFDE"] < 1e-4  # its stop mode
    for part in ("moving", "static"):
        per = cv[part]["per_class"]
        assert sum(c["count"] for c in per.values()) == cv[part]["count"]
        assert set(per) <= {"vehicle", "pedestrian", "cyclist"}
    veh = cv["per_class"]["vehicle"]  # the all-agents rows are unchanged
    assert veh["count"] == 8 and set(veh) == {"minADE", "minFDE", "MR", "count"}
    table = format_table(res, 6)
    assert "| constant velocity | vehicle | moving |" in table
    assert "| constant velocity | vehicle | static |" in table
