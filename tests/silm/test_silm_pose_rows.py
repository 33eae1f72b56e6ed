"""Distinct SI rows of overlapping histories (silm.pose_rows) and the predictor that uses them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from silm import SILMError, pose_rows
from silm.checkpoint import save_checkpoint
from silm.config import SILMConfig
from silm.features import collate, keypoint_features, scene_from_histories
from silm.model import SILM
from silm.pose_rows import distinct_pose_rows, scene_pose
from silm.predictor import Predictor, SceneInput
from tracking.types import AgentClass, AgentHistory

T = 5


def _tracks(seed: int, tracks: int = 6, steps: int = 14) -> dict[int, dict[str, np.ndarray]]:
    """Per track, ``steps`` steps of map-frame arrays (far from the origin, as in a real map);
    some steps invalid, some keypoints missing, one track's class and one step's keypoint
    altered later (same time, other content)."""
    rng = np.random.default_rng(seed)
    out = {}
    for tid in range(tracks):
        xy = np.array([4.5e5, 5.4e6]) + np.cumsum(rng.normal(0.0, 1.0, (steps, 2)), axis=0)
        conf = rng.uniform(0.1, 1.0, (steps, 9)) * (rng.random((steps, 9)) > 0.2)
        conf[rng.integers(steps)] = 0.0  # a step without any keypoint
        valid = rng.random(steps) > 0.1
        kp = np.concatenate(
            [
                xy[:, None] + rng.normal(0.0, 1.5, (steps, 9, 2)),
                rng.uniform(0.0, 2.0, (steps, 9, 1)),
            ],
            axis=-1,
        )
        out[tid] = {
            "xy": xy,
            "yaw": rng.uniform(-np.pi, np.pi, steps),
            "valid": valid,
            "kp": kp * valid[:, None, None],
            "conf": conf * valid[:, None],
        }
    return out


def _window(tid: int, arr: dict[str, np.ndarray], end: int, cls: AgentClass) -> AgentHistory:
    sl = slice(end - T + 1, end + 1)
    valid = arr["valid"][sl].copy()
    valid[-1] = True
    return AgentHistory(
        track_id=tid,
        agent_class=cls,
        t_ns=end * 500_000_000,
        dt_s=0.5,
        xy_m=arr["xy"][sl],
        vel_mps=np.zeros((T, 2)),
        yaw_rad=arr["yaw"][sl],
        valid=valid,
        keypoints_xyz_m=arr["kp"][sl],
        keypoints_conf=arr["conf"][sl],
        size_m=np.ones(3),
    )


def _scenes(seed: int) -> list[list[AgentHistory]]:
    """Consecutive prediction times: windows of the same tracks overlap by T - 1 steps."""
    tracks = _tracks(seed)
    scenes = []
    for end in range(T - 1, 14):
        scene = []
        for tid, arr in tracks.items():
            if (tid + end) % 4 == 0:
                continue  # not every track in every scene
            cls = AgentClass.PEDESTRIAN if tid == 1 and end > 9 else AgentClass(tid % 3 + 1)
            scene.append(_window(tid, arr, end, cls))
        scenes.append(scene)
    return scenes


def _per_scene_pose(model: SILM, scenes: list[list[AgentHistory]]) -> list[torch.Tensor]:
    """The SI output of each scene as the model computes it inside its forward pass."""
    out = []
    for hs in scenes:
        batch = collate([scene_from_histories(hs, None)])
        kp, mask = keypoint_features(batch)
        assert model.si is not None
        out.append(model.si(kp, mask & batch.valid[..., None], batch.agent_class)[0])
    return out


def _gathered(model: SILM, scenes: list[list[AgentHistory]]) -> list[torch.Tensor]:
    flat = [h for hs in scenes for h in hs]
    rows = distinct_pose_rows(flat)
    z = model.pose_rows(*rows.inputs()).numpy()
    out, first = [], 0
    for hs in scenes:
        out.append(scene_pose(z, rows.index, [(first, len(hs))], len(hs))[0])
        first += len(hs)
    return out


@torch.inference_mode()
def test_rows_encoded_once_give_each_scene_its_own_si_output() -> None:
    torch.manual_seed(0)
    model = SILM(SILMConfig()).eval()
    scenes = _scenes(seed=1)
    flat = [h for hs in scenes for h in hs]
    rows = distinct_pose_rows(flat)
    # one row per (track, time, class) with a valid point: far fewer than the steps
    keys = {
        (h.track_id, h.t_ns - (T - 1 - j) * 500_000_000, int(h.agent_class))
        for h in flat
        for j in range(T)
        if h.valid[j] and (h.keypoints_conf[j] > 0).any()
    }
    assert rows.count == len(keys) < len(flat) * T / 3
    empty = rows.index == rows.count
    no_point = np.array(
        [[not (h.valid[j] and (h.keypoints_conf[j] > 0).any()) for j in range(T)] for h in flat]
    )
    assert (empty == no_point).all()
    for want, got in zip(_per_scene_pose(model, scenes), _gathered(model, scenes), strict=True):
        torch.testing.assert_close(got, want, atol=2e-5, rtol=1e-4)


def test_steps_without_a_point_and_padding_are_zero() -> None:
    scenes = _scenes(seed=2)
    flat = [h for hs in scenes for h in hs]
    rows = distinct_pose_rows(flat)
    z = np.random.default_rng(0).normal(size=(rows.count, 8)).astype(np.float32)
    got = scene_pose(z, rows.index, [(0, 3), (3, 2)], n=4)  # [2, 4, T, 8]
    assert got.shape == (2, 4, T, 8)
    assert (got[1, 2:] == 0).all()  # padding agents
    for i, (start, count) in enumerate([(0, 3), (3, 2)]):
        for a in range(count):
            for j in range(T):
                r = rows.index[start + a, j]
                want = z[r] if r < rows.count else np.zeros(8, np.float32)
                assert np.array_equal(got[i, a, j].numpy(), want)


def test_hash_clashes_are_told_apart_in_full(monkeypatch: pytest.MonkeyPatch) -> None:
    scenes = _scenes(seed=3)
    flat = [h for hs in scenes for h in hs]
    want = distinct_pose_rows(flat)
    monkeypatch.setattr(pose_rows, "_MIX", np.zeros(64, np.uint64))  # every row hashes alike
    got = distinct_pose_rows(flat)
    assert got.count == want.count
    # the same partition of the steps into rows, and the same inputs per row
    order: dict[int, int] = {}
    for a, b in zip(want.index.ravel(), got.index.ravel(), strict=True):
        assert order.setdefault(int(a), int(b)) == int(b)
    for a, b in order.items():
        if a < want.count:
            for x, y in zip(want.inputs(), got.inputs(), strict=True):
                assert torch.equal(x[a], y[b])


def test_predictor_with_distinct_rows_predicts_as_per_scene_si(tmp_path: Path) -> None:
    """The predictor encodes each distinct row once; its predictions are the model's own."""
    torch.manual_seed(4)
    save_checkpoint(tmp_path / "m.pt", SILM(SILMConfig()))
    pred = Predictor.from_checkpoint(tmp_path / "m.pt")
    plain = Predictor.from_checkpoint(tmp_path / "m.pt")
    plain._pose_rows = None  # the SI module inside every scene's forward pass
    encoded: list[int] = []
    pose = pred._pose_rows
    assert pose is not None
    pred._pose_rows = lambda *rows: encoded.append(int(rows[1].shape[0])) or pose(*rows)
    scenes = [SceneInput(hs, None) for hs in _scenes(seed=5)] + [SceneInput([], None)]
    a, b = pred.predict(scenes), plain.predict(scenes)
    flat = [h for s in scenes for h in s.histories]
    assert encoded == [distinct_pose_rows(flat).count]  # one SI pass for the whole call
    for pa, pb in zip(a, b, strict=True):
        assert pa.track_ids.tolist() == pb.track_ids.tolist()
        np.testing.assert_allclose(pa.xy_map, pb.xy_map, atol=1e-4)
        np.testing.assert_allclose(pa.probs, pb.probs, atol=1e-5)


def test_no_si_model_has_no_pose_rows(tmp_path: Path) -> None:
    save_checkpoint(tmp_path / "m.pt", SILM(SILMConfig(use_si=False)))
    pred = Predictor.from_checkpoint(tmp_path / "m.pt")
    assert pred._pose_rows is None
    with pytest.raises(SILMError, match="no subjective intent"):
        SILM(SILMConfig(use_si=False)).pose_rows(
            torch.zeros(1, 2),
            torch.zeros(1),
            torch.zeros(1, 9, 3),
            torch.ones(1, 9),
            torch.zeros(1, dtype=torch.long),
        )


def test_eager_fallback_predicts_as_the_traced_model(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Where tracing fails, the predictor warns and runs the eager copy, pose rows included."""
    import silm.predictor as predictor_mod

    torch.manual_seed(6)
    save_checkpoint(tmp_path / "m.pt", SILM(SILMConfig()))
    traced = Predictor.from_checkpoint(tmp_path / "m.pt")
    traced.prepare()  # traced now, before tracing is made to fail

    def no_tracing(*args: object, **kwargs: object) -> None:
        raise RuntimeError("no tracing here")

    monkeypatch.setattr(predictor_mod, "load_or_trace", no_tracing)
    eager = Predictor.from_checkpoint(tmp_path / "m.pt")
    scenes = [SceneInput(hs, None) for hs in _scenes(seed=7)]
    with pytest.warns(RuntimeWarning, match="runs eagerly"):
        b = eager.predict(scenes)
    assert eager._pose_rows is not None  # the eager copy encodes pose rows too
    for pa, pb in zip(traced.predict(scenes), b, strict=True):
        np.testing.assert_allclose(pb.xy_map, pa.xy_map, atol=1e-5)
        np.testing.assert_allclose(pb.probs, pa.probs, atol=1e-6)
