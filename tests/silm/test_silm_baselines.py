"""Baselines on straight-line motion, and the evaluation table over them."""

from __future__ import annotations

import torch
from silmhelpers import history, random_batch

from silm.baselines import constant_velocity, kalman_cv, multimodal_constant_velocity
from silm.evaluate import baseline_methods, evaluate, format_table
from silm.features import collate, scene_from_histories


def test_constant_velocity_exact_on_a_line() -> None:
    batch = random_batch(b=1, n=3)
    fut = batch.fut_xy - batch.xy[:, :, -1:]
    loc, probs = constant_velocity(batch, 6, 0.5)
    assert loc.shape == (1, 3, 1, 6, 2) and torch.allclose(probs, torch.ones(1, 3, 1))
    assert torch.allclose(loc[:, :, 0], fut, atol=1e-4)


def test_multimodal_cv_mode0_is_cv_and_has_stop_mode() -> None:
    batch = random_batch(b=1, n=2)
    loc, probs = multimodal_constant_velocity(batch, 6, 0.5)
    cv, _ = constant_velocity(batch, 6, 0.5)
    assert loc.shape == (1, 2, 6, 6, 2)
    assert torch.allclose(loc[:, :, 0], cv[:, :, 0], atol=1e-5)
    assert torch.allclose(loc[:, :, 5], torch.zeros_like(loc[:, :, 5]))
    assert torch.allclose(probs.sum(-1), torch.ones(1, 2))


def test_kalman_cv_close_on_a_line() -> None:
    batch = random_batch(b=1, n=3)
    fut = batch.fut_xy - batch.xy[:, :, -1:]
    loc, _ = kalman_cv(batch, 6, 0.5)
    assert float((loc[:, :, 0] - fut).norm(dim=-1).max()) < 0.5


def test_cv_speed_is_clipped() -> None:
    scene = scene_from_histories([history(1, 0.0, 0.0, 145.0, 0.0)], None)
    loc, _ = constant_velocity(collate([scene], 6), 6, 0.5)
    assert float(loc[0, 0, 0, -1].norm()) <= 40.0 * 3.0 + 1e-3


def test_evaluate_rows_and_table() -> None:
    scenes = []
    for i in range(3):
        s = scene_from_histories(
            [history(i, 0.0, 0.0, 2.0, 0.0), history(10 + i, 5, 5, 0, 1)], None
        )
        fut = (
            s.xy[:, -1:]
            + torch.tensor([[2.0, 0.0], [0.0, 1.0]]).numpy()[:, None]
            * 0.5
            * (torch.arange(1, 7).numpy()[None, :, None])
        )
        scenes.append(
            type(s)(
                **{
                    **s.__dict__,
                    "fut_xy": fut.astype("float32"),
                    "fut_valid": (fut[..., 0] == fut[..., 0]),
                }
            )
        )
    res = evaluate(scenes, baseline_methods(6, 0.5, 6), k=6)
    cv = res["constant velocity"]
    assert cv["count"] == 6 and cv["minFDE"] < 1e-4 and cv["MR"] == 0.0
    assert cv["per_class"]["vehicle"]["count"] == 6
    assert "minFDE6" in format_table(res, 6)
