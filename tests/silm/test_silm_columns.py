"""Scenes as columns (SceneColumns): the same predictions as their histories, bit for bit."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest

from silm import SILMError
from silm.checkpoint import default_checkpoint_path
from silm.features import SceneColumns, scene_from_columns, scene_from_histories
from silm.predictor import Predictor, SceneInput, ScenePrediction
from tracking.types import AgentClass, AgentHistory, EgoPose

Scene = tuple[list[AgentHistory], EgoPose | None]


def _history(
    rng: np.random.Generator, tid: int, steps: int, t_ns: int, dt_s: float
) -> AgentHistory:
    """A track far from the map origin; some steps invalid (zeros), some keypoints absent."""
    start = np.array([4.5e5, 5.4e6]) + rng.normal(0, 40, 2)  # map (m)
    xy = start + np.cumsum(rng.normal(0, 1, (steps, 2)), axis=0)
    valid = rng.random(steps) > 0.25
    if rng.random() < 0.8:
        valid[-1] = True  # else an agent with no current step
    kp = np.concatenate(
        [xy[:, None] + rng.normal(0, 1.5, (steps, 9, 2)), rng.uniform(0, 2, (steps, 9, 1))], axis=-1
    )
    conf = rng.uniform(0.1, 1, (steps, 9)) * (rng.random((steps, 9)) > 0.3)
    return AgentHistory(
        track_id=tid,
        agent_class=AgentClass(int(rng.integers(4))),
        t_ns=t_ns,
        dt_s=dt_s,
        xy_m=xy * valid[:, None],
        vel_mps=rng.normal(0, 3, (steps, 2)) * valid[:, None],
        yaw_rad=rng.uniform(-np.pi, np.pi, steps) * valid,
        valid=valid,
        keypoints_xyz_m=kp * valid[:, None, None],
        keypoints_conf=conf * valid[:, None],
        size_m=rng.uniform(0.5, 5, 3),
        keypoints_derived=bool(rng.random() < 0.5),
    )


def _scenes(seed: int, count: int, dt_s: float = 0.5) -> list[Scene]:
    """Scenes of 0..12 agents, of the model's steps (5), more (cut) or fewer (padded)."""
    rng = np.random.default_rng(seed)
    out: list[Scene] = []
    for i in range(count):
        n, steps = int(rng.integers(0, 13)), int(rng.choice([5, 5, 5, 8, 3, 1]))
        t_ns = 10**9 * (20 + i)
        ego = None
        if rng.random() < 0.6:
            ego = EgoPose(
                t_ns=t_ns,
                x_m=4.5e5 + rng.normal(0, 30),
                y_m=5.4e6 + rng.normal(0, 30),
                z_m=0.0,
                yaw_rad=float(rng.uniform(-np.pi, np.pi)),
            )
        ids = rng.permutation(40)[:n]
        out.append(([_history(rng, int(t), steps, t_ns, dt_s) for t in ids], ego))
    return out


def _columns(hs: list[AgentHistory], ego: EgoPose | None, steps: int = 5) -> SceneColumns:
    """The histories stacked by hand (Fortran-ordered where the scene's first id is odd)."""
    order: Callable[[np.ndarray], np.ndarray] = (
        np.asfortranarray if hs and hs[0].track_id % 2 else np.ascontiguousarray
    )
    steps = hs[0].steps if hs else steps

    def stack(name: str, tail: tuple[int, ...]) -> np.ndarray:
        arrays = [getattr(h, name) for h in hs]
        dtype = bool if name == "valid" else np.float64
        return order(np.stack(arrays)) if hs else np.zeros((0, steps, *tail), dtype)

    return SceneColumns(
        track_ids=np.array([h.track_id for h in hs], np.int64),
        agent_class=np.array([int(h.agent_class) for h in hs], np.int64),
        t_ns=hs[0].t_ns if hs else 0,
        dt_s=hs[0].dt_s if hs else 0.5,
        xy_m=stack("xy_m", (2,)),
        vel_mps=stack("vel_mps", (2,)),
        yaw_rad=stack("yaw_rad", ()),
        valid=stack("valid", ()),
        keypoints_xyz_m=stack("keypoints_xyz_m", (9, 3)),
        keypoints_conf=stack("keypoints_conf", (9,)),
        ego=ego,
    )


def _same(a: list[ScenePrediction], b: list[ScenePrediction]) -> None:
    assert len(a) == len(b)
    for pa, pb in zip(a, b, strict=True):
        assert pa.track_ids.tolist() == pb.track_ids.tolist()
        assert (pa.t_ns, pa.dt_s) == (pb.t_ns, pb.dt_s)
        assert pa.xy_map.shape == pb.xy_map.shape and pa.xy_map.dtype == pb.xy_map.dtype
        assert pa.xy_map.tobytes() == pb.xy_map.tobytes()
        assert pa.probs.shape == pb.probs.shape and pa.probs.tobytes() == pb.probs.tobytes()


def _predictors() -> list[Predictor]:
    out = [Predictor.constant_velocity()]
    if default_checkpoint_path().exists():
        out.append(Predictor.from_checkpoint())
    return out


@pytest.mark.parametrize("which", [0, 1], ids=["constant-velocity", "bundled-checkpoint"])
def test_columns_predict_as_histories_bit_for_bit(which: int) -> None:
    preds = _predictors()
    if which >= len(preds):
        pytest.skip(f"bundled checkpoint not at {default_checkpoint_path()}")
    pred = preds[which]
    for call, count in enumerate((1, 7, 16, 30)):  # several calls, as the batches of a run
        scenes = _scenes(seed=call, count=count)
        want = pred.predict([SceneInput(hs, ego) for hs, ego in scenes])
        assert any(p.xy_map.shape[0] for p in want)
        _same(pred.predict([_columns(hs, ego) for hs, ego in scenes]), want)
        mixed = [
            SceneInput(hs, ego) if i % 3 == 1 else _columns(hs, ego)
            for i, (hs, ego) in enumerate(scenes)
        ]
        _same(pred.predict(mixed), want)


def test_histories_of_other_lengths_in_one_scene_and_columns_in_one_call() -> None:
    """A scene whose histories differ in length (only as histories) beside columns."""
    pred = Predictor.from_checkpoint() if default_checkpoint_path().exists() else None
    pred = pred or Predictor.constant_velocity()
    scenes = _scenes(seed=11, count=6)
    rng = np.random.default_rng(12)
    ragged = [_history(rng, 50 + i, steps, 10**9 * 21, 0.5) for i, steps in enumerate((3, 5, 9))]
    want = pred.predict([SceneInput(ragged, None)] + [SceneInput(hs, e) for hs, e in scenes])
    got = pred.predict([SceneInput(ragged, None)] + [_columns(hs, e) for hs, e in scenes])
    _same(got, want)


def test_scene_arrays_of_columns_are_those_of_histories() -> None:
    for hs, ego in _scenes(seed=3, count=12):
        if not hs:
            with pytest.raises(SILMError, match="at least one agent"):
                scene_from_columns(_columns(hs, ego))
            continue
        a, b = scene_from_histories(hs, ego), scene_from_columns(_columns(hs, ego))
        for name in (
            "track_ids",
            "agent_class",
            "xy",
            "vel",
            "yaw",
            "valid",
            "kp_xyz",
            "kp_conf",
            "origin_xy",
        ):
            x, y = getattr(a, name), getattr(b, name)
            assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), name
        assert (a.yaw_ref, a.t_ns) == (b.yaw_ref, b.t_ns)


def test_columns_rate_check_raises_as_histories() -> None:
    pred = Predictor.constant_velocity()  # dt 0.5 s
    for hs, ego in _scenes(seed=4, count=8, dt_s=0.1):
        if not hs:
            continue
        with pytest.raises(SILMError) as from_histories:
            pred.predict([SceneInput(hs, ego)])
        with pytest.raises(SILMError) as from_columns:
            pred.predict([_columns(hs, ego)])
        assert str(from_columns.value) == str(from_histories.value)
        assert f"track {hs[0].track_id}: history dt 0.1 s" in str(from_columns.value)
    # a scene without agents has no rate to check, in either form
    empty = _columns([], None)
    assert pred.predict([replace(empty, dt_s=0.1)])[0].xy_map.shape[0] == 0


def test_columns_of_wrong_shapes_are_refused() -> None:
    hs, ego = next(s for s in _scenes(seed=5, count=10) if len(s[0]) > 1)
    good = _columns(hs, ego)
    with pytest.raises(SILMError, match="yaw_rad must have shape"):
        replace(good, yaw_rad=good.yaw_rad[:, 1:])
    with pytest.raises(SILMError, match="track_ids must have shape"):
        replace(good, track_ids=good.track_ids[1:])
    with pytest.raises(SILMError, match=r"valid must have shape \[N, T\]"):
        replace(good, valid=good.valid[0])
    with pytest.raises(SILMError, match="same number of steps"):
        SceneColumns.of([hs[0], _history(np.random.default_rng(0), 99, hs[0].steps + 1, 0, 0.5)])
