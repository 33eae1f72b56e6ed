"""Scene frames, padding, rotation augmentation, derived keypoints."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from silmhelpers import history

from silm.config import SILMConfig
from silm.features import (
    collate,
    derived_keypoint_arrays,
    keypoint_features,
    map_to_scene_xy,
    node_features,
    rotate_batch,
    scene_from_histories,
    scene_to_map_xy,
)
from tracking.types import AgentClass, EgoPose


def test_frame_round_trip() -> None:
    pts = np.random.default_rng(0).normal(size=(7, 2)) * 30
    back = scene_to_map_xy(map_to_scene_xy(pts, [3.0, -2.0], 0.7), [3.0, -2.0], 0.7)
    assert np.allclose(back, pts, atol=1e-4)


def test_ego_at_origin_facing_x() -> None:
    ego = EgoPose(t_ns=2_000_000_000, x_m=10.0, y_m=5.0, z_m=0.0, yaw_rad=math.pi / 2)
    scene = scene_from_histories([history(1, 10.0, 5.0, 0.0, 1.0)], ego)
    # the agent ends 2 m north of the ego, which faces north: 2 m straight ahead
    assert scene.xy[0, -1] == pytest.approx([2.0, 0.0], abs=1e-5)
    assert scene.vel[0, -1] == pytest.approx([1.0, 0.0], abs=1e-5)  # moving along the ego's +x
    assert scene.yaw[0, -1] == pytest.approx(0.0, abs=1e-6)


def test_collate_pads_and_masks() -> None:
    a = scene_from_histories([history(1, 0, 0, 1, 0), history(2, 5, 0, 0, 1)], None)
    b = scene_from_histories([history(3, 0, 0, 1, 0)], None)
    batch = collate([a, b], future_steps=6)
    assert batch.xy.shape == (2, 2, 5, 2)
    assert batch.agent_mask.tolist() == [[True, True], [True, False]]
    assert not bool(batch.valid[1, 1].any())


def test_rotation_keeps_rotation_invariant_features() -> None:
    cfg = SILMConfig()
    a = collate([scene_from_histories([history(1, 0, 0, 3, 1), history(2, 8, 2, -1, 2)], None)], 6)
    r = rotate_batch(a, torch.tensor([0.9]))
    na, nr = node_features(a, cfg), node_features(r, cfg)
    assert torch.allclose(na[..., :4].norm(dim=-1), nr[..., :4].norm(dim=-1), atol=1e-5)
    ka, kr = keypoint_features(a)[0], keypoint_features(r)[0]
    assert torch.allclose(ka, kr, atol=1e-4)  # keypoints are in the agent's own frame


def test_node_features_clip_speed_outliers() -> None:
    cfg = SILMConfig()
    a = collate([scene_from_histories([history(1, 0, 0, 145.0, 0.0)], None)], 6)
    feats = node_features(a, cfg)
    assert float(feats[..., 2:4].norm(dim=-1).max()) <= cfg.max_speed_mps / cfg.vel_scale_mps + 1e-5


def test_derived_keypoints_follow_heading() -> None:
    kp = derived_keypoint_arrays(
        [int(AgentClass.VEHICLE)],
        np.zeros((1, 1, 2)),
        np.array([[math.pi / 2]]),
        np.array([[4.0, 2.0, 1.5]]),
    )
    assert kp.shape == (1, 1, 9, 3)
    assert kp[0, 0, 1, :2] == pytest.approx([-1.0, 2.0], abs=1e-5)  # front-left corner, facing +y
