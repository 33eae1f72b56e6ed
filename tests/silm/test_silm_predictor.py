"""The predictor API: map in, map out; constant velocity; bundled checkpoint."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from silmhelpers import history

from silm.checkpoint import default_checkpoint_path, save_checkpoint
from silm.config import SILMConfig
from silm.features import SceneBatch
from silm.model import SILM
from silm.predictor import Predictor, SceneInput
from tracking.types import EgoPose


def test_constant_velocity_in_map() -> None:
    pred = Predictor.constant_velocity()
    ego = EgoPose(t_ns=2_000_000_000, x_m=3.0, y_m=4.0, z_m=0.0, yaw_rad=1.1)
    out = pred.predict([SceneInput([history(7, 10.0, 20.0, 2.0, -1.0)], ego), SceneInput([], None)])
    assert len(out) == 2 and out[1].xy_map.shape[0] == 0
    p = out[0]
    assert p.track_ids.tolist() == [7]
    assert p.xy_map.shape == (1, 6, 6, 2)
    assert np.allclose(p.probs.sum(-1), 1.0)
    mode0 = p.probs[0].argmax()
    end = np.array([10.0 + 2.0 * 2.0, 20.0 - 1.0 * 2.0])  # position now (t = 2 s)
    expect = end + np.array([2.0, -1.0]) * 0.5 * np.arange(1, 7)[:, None]
    assert np.allclose(p.xy_map[0, mode0], expect, atol=1e-4)
    assert pred.history_steps == 5 and pred.num_modes == 6 and pred.checkpoint_sha256 is None


def test_from_checkpoint_round_trip(tmp_path: Path) -> None:
    torch.manual_seed(0)
    model = SILM(SILMConfig())
    path = tmp_path / "m.pt"
    save_checkpoint(path, model, meta={"epoch": 3})
    pred = Predictor.from_checkpoint(path)
    assert pred.name == "silm" and pred.checkpoint_sha256 is not None
    assert pred.config_dict()["hidden_dim"] == 64
    hs = [
        history(1, 0.0, 0.0, 1.0, 0.0, t=7),
        history(2, 5.0, 5.0, 0.0, 1.0, t=3),
    ]  # cropped / padded
    a = pred.predict([SceneInput(hs, None)])[0]
    assert a.xy_map.shape == (2, 6, 6, 2)
    # the same scene, moved and turned rigidly in map by the ego pose: same relative prediction
    ego = EgoPose(t_ns=0, x_m=100.0, y_m=-50.0, z_m=0.0, yaw_rad=0.0)
    b = pred.predict([SceneInput(hs, ego)])[0]
    assert np.allclose(a.xy_map, b.xy_map, atol=1e-3)  # translation invariant network


def test_rejects_wrong_rate() -> None:
    from silm import SILMError

    h = history(1, 0, 0, 1, 0)
    bad = type(h)(**{**{k: getattr(h, k) for k in h.__dataclass_fields__}, "dt_s": 0.1})
    with pytest.raises(SILMError):
        Predictor.constant_velocity().predict([SceneInput([bad], None)])


def test_bundled_checkpoint_loads() -> None:
    path = default_checkpoint_path()
    if not path.exists():
        pytest.skip(f"bundled checkpoint not yet at {path}")
    pred = Predictor.from_checkpoint()
    out = pred.predict([SceneInput([history(1, 0, 0, 5.0, 0.0)], None)])[0]
    assert math.isclose(float(out.probs.sum()), 1.0, rel_tol=1e-6)


def test_histories_longer_or_shorter_than_the_model_are_aligned() -> None:
    """A longer history is cut to its last T steps; a shorter one is front-padded as invalid."""
    pred = Predictor.constant_velocity()  # T = 5
    long = history(1, 0.0, 0.0, 1.0, 0.5, t=8)  # now at t = 3.5 s
    same = history(1, 1.5, 0.75, 1.0, 0.5, t=5)  # the last 5 steps of `long`
    short = history(1, 0.0, 0.0, 1.0, 0.5, t=2)
    out = pred.predict(
        [SceneInput([long], None), SceneInput([same], None), SceneInput([short], None)]
    )
    assert np.allclose(out[0].xy_map, out[1].xy_map, atol=1e-5)
    assert out[2].xy_map.shape == (1, 6, 6, 2)
    mode0 = out[2].probs[0].argmax()
    expect = np.array([0.5, 0.25]) + np.array([1.0, 0.5]) * 0.5 * np.arange(1, 7)[:, None]
    assert np.allclose(out[2].xy_map[0, mode0], expect, atol=1e-4)


def test_scenes_grouped_by_agent_count_predict_as_one_batch(tmp_path: Path) -> None:
    """Grouping by agent count (less padding) changes no prediction, nor the scene order."""
    torch.manual_seed(0)
    save_checkpoint(tmp_path / "m.pt", SILM(SILMConfig()))
    pred = Predictor.from_checkpoint(tmp_path / "m.pt")
    rng = np.random.default_rng(0)
    scenes = []
    for size in (1, 9, 2, 9, 3, 1, 8, 0, 2):
        hs = [
            history(int(i), *rng.normal(0.0, 10.0, 2), *rng.normal(0.0, 2.0, 2))
            for i in rng.permutation(20)[:size]
        ]
        scenes.append(SceneInput(hs, None))
    calls: list[int] = []
    method = pred._method

    def counted(batch: SceneBatch, z_pose: torch.Tensor | None) -> tuple[torch.Tensor, ...]:
        calls.append(int(batch.agent_mask.shape[0]))
        return method(batch, z_pose)

    pred._method = counted
    pred.group_slack = None
    a = pred.predict(scenes)
    assert calls == [8]  # one forward pass for the 8 non-empty scenes
    pred.group_slack = 1.05
    calls.clear()
    b = pred.predict(scenes)
    assert len(calls) > 2 and sum(calls) == 8
    for pa, pb in zip(a, b, strict=True):
        assert pa.track_ids.tolist() == pb.track_ids.tolist()
        assert np.allclose(pa.xy_map, pb.xy_map, atol=1e-4)
        assert np.allclose(pa.probs, pb.probs, atol=1e-5)


def test_a_forward_pass_stays_within_the_pair_budget() -> None:
    """32 scenes of 140 agents went through one forward pass: [B, T, H, N, N] attention
    tensors of ~50 MB each, a worker of 310 MB on the dense Protocol E log."""
    from silm.predictor import PAIR_BUDGET, _within_budget

    class _Scene:
        def __init__(self, n: int) -> None:
            self.num_agents = n

    big = [_Scene(140) for _ in range(32)]
    parts = _within_budget(big)  # type: ignore[arg-type]  # duck-typed scenes
    assert sum(len(p) for p in parts) == 32 and len(parts) > 1
    assert all(len(p) * 140 * 140 <= PAIR_BUDGET for p in parts)
    assert len(_within_budget([_Scene(50) for _ in range(32)])) == 1  # type: ignore[arg-type]
    small = [_Scene(n) for n in (3, 9, 50, 50)]
    assert len(_within_budget(small)) == 1  # type: ignore[arg-type]
    lone = [_Scene(400)]
    assert _within_budget(lone) == [lone]  # type: ignore[arg-type]  # one scene at least
