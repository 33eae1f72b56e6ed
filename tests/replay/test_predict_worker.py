"""Forward passes in a worker process or thread: same output as inline, errors still surface."""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import replaylogs as rl
from mcap.reader import make_reader

import replay.pipeline.model as model_mod
import replay.pipeline.stage as stage_mod
import replay.pipeline.worker as worker_mod
from replay.pipeline.config import RunConfig
from replay.pipeline.run import run
from replay.pipeline.stage import PredictionStage, Scene
from replay.pipeline.worker import PredictionWorkerError, ProcessRunner, pack_scenes, unpack_scenes
from tracking.types import AgentHistory


def _all(path: Path) -> list[tuple[str, int, int, bytes]]:
    with path.open("rb") as f:
        return [
            (c.topic, m.log_time, m.sequence, m.data)
            for _, c, m in make_reader(f).iter_messages(log_time_order=True)
        ]


def _tiny_checkpoint(path: Path) -> Path:
    import torch

    from silm.checkpoint import save_checkpoint
    from silm.config import SILMConfig
    from silm.model import SILM

    torch.manual_seed(0)
    save_checkpoint(path, SILM(SILMConfig(hidden_dim=16, si_dim=8, num_heads=2)), meta={})
    return path


def test_same_messages_from_each_worker(tmp_path: Path) -> None:
    import torch

    ckpt = _tiny_checkpoint(tmp_path / "tiny.pt")
    log = rl.write_mcap(
        tmp_path / "s.mcap", rl.LogSpec(duration_s=10.0, agents=3), chunk_size=16 * 1024
    )
    threads = torch.get_num_threads()
    outs = {}
    for worker in ("process", "thread", "none"):
        out = tmp_path / f"s_{worker}.mcap"
        s = run(
            RunConfig(
                inputs=(log,),
                output=out,
                checkpoint=ckpt,
                batch_size=4,
                hash_input=False,
                predict_worker=worker,
            )
        )
        outs[worker] = (s, _all(out))
        assert torch.get_num_threads() == threads  # restored after the run
        if worker == "process" and sys.platform.startswith("linux"):
            assert s.worker_private_mb is not None and s.worker_private_mb > 1.0
        else:
            assert s.worker_private_mb is None
    ref = outs["none"]
    assert ref[0].batches > 2 and any(t == "/silm/predictions" for t, *_ in ref[1])
    for worker in ("process", "thread"):
        assert outs[worker][1] == ref[1], worker
        assert outs[worker][0].metrics == ref[0].metrics
        assert outs[worker][0].batches == ref[0].batches
    assert not multiprocessing.active_children()  # the worker process was reaped


def test_auto_forks_where_it_can(tmp_path: Path) -> None:
    assert RunConfig(inputs=(tmp_path,)).predict_worker == "auto"
    want = "process" if sys.platform.startswith("linux") else "thread"
    assert model_mod.worker_kind(RunConfig(inputs=(tmp_path,))) == want
    assert model_mod.worker_kind(RunConfig(inputs=(tmp_path,), model="cv")) == "none"
    with pytest.raises(ValueError, match="predict_worker"):
        RunConfig(inputs=(tmp_path,), predict_worker="gpu")


class _Failing:
    """The CV predictor whose third forward pass fails."""

    def __init__(self, inner: Any) -> None:
        self.inner, self.calls = inner, 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def predict(self, scenes: Sequence[Any]) -> Any:
        self.calls += 1
        if self.calls == 3:
            raise RuntimeError("forward blew up")
        return self.inner.predict(scenes)


@pytest.mark.parametrize("worker", ["process", "thread", "none"])
def test_a_failing_forward_pass_fails_the_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, worker: str
) -> None:
    from silm.predictor import Predictor

    monkeypatch.setattr(
        model_mod, "load_predictor", lambda cfg: _Failing(Predictor.constant_velocity())
    )
    log = rl.write_mcap(tmp_path / "f.mcap", rl.LogSpec(duration_s=10.0, agents=3))
    out = tmp_path / "f.out.mcap"
    with pytest.raises(RuntimeError, match="forward blew up"):
        run(
            RunConfig(
                inputs=(log,),
                output=out,
                model="silm",
                batch_size=2,
                hash_input=False,
                predict_worker=worker,
            )
        )
    assert not out.exists() and not list(tmp_path.glob(".*.tmp"))
    assert not multiprocessing.active_children()


class _Dying(_Failing):
    """The CV predictor whose process ends during its third forward pass."""

    def predict(self, scenes: Sequence[Any]) -> Any:
        self.calls += 1
        if self.calls == 3:
            os._exit(3)
        return self.inner.predict(scenes)


def test_a_worker_process_that_dies_fails_the_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from silm.predictor import Predictor

    monkeypatch.setattr(
        model_mod, "load_predictor", lambda cfg: _Dying(Predictor.constant_velocity())
    )
    log = rl.write_mcap(tmp_path / "d.mcap", rl.LogSpec(duration_s=10.0, agents=3))
    out = tmp_path / "d.out.mcap"
    with pytest.raises(PredictionWorkerError, match=r"ended without an answer \(exit code 3\)"):
        run(
            RunConfig(
                inputs=(log,),
                output=out,
                model="silm",
                batch_size=2,
                hash_input=False,
                predict_worker="process",
            )
        )
    assert not out.exists() and not list(tmp_path.glob(".*.tmp"))
    assert not multiprocessing.active_children()


class _NoFork:
    def __init__(self, *args: Any) -> None:
        raise OSError("Resource temporarily unavailable")


def test_no_fork_falls_back_to_a_thread(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(worker_mod, "ProcessRunner", _NoFork)
    stage = PredictionStage(
        lambda scenes: [], batch_size=1, max_wait_ns=1, ready_after_ns=0, worker="process"
    )
    with pytest.warns(RuntimeWarning, match="could not fork a worker"):
        stage.start()
    assert stage.worker == "thread" and stage.background
    stage.close()
    # a run: the same output from a thread
    log = rl.write_mcap(tmp_path / "n.mcap", rl.LogSpec(duration_s=6.0, agents=2))
    ref = run(
        RunConfig(
            inputs=(log,),
            output=tmp_path / "ref.mcap",
            model="silm",
            hash_input=False,
            predict_worker="thread",
        )
    )
    with pytest.warns(RuntimeWarning, match="could not fork a worker"):
        got = run(
            RunConfig(
                inputs=(log,),
                output=tmp_path / "got.mcap",
                model="silm",
                hash_input=False,
                predict_worker="process",
            )
        )
    assert _all(tmp_path / "got.mcap") == _all(tmp_path / "ref.mcap")
    assert got.metrics == ref.metrics


def test_a_model_that_does_not_load_in_the_worker_fails_the_run_cleanly(tmp_path: Path) -> None:
    log = rl.write_mcap(tmp_path / "m.mcap", rl.LogSpec(duration_s=4.0, agents=2))
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    out = tmp_path / "m.out.mcap"
    for worker in ("process", "thread"):
        with pytest.raises(model_mod.ModelLoadError, match=r"bad\.pt: could not load the model"):
            run(
                RunConfig(
                    inputs=(log,),
                    output=out,
                    checkpoint=bad,
                    hash_input=False,
                    predict_worker=worker,
                )
            )
        assert not out.exists() and not list(tmp_path.glob(".*.tmp"))
        assert not multiprocessing.active_children()


def test_stage_releases_the_same_scenes_from_each_worker() -> None:
    def slow(scenes: Sequence[Scene]) -> list[tuple[Any, Any]]:
        time.sleep(0.01)
        return [(np.full((1, 1, 1, 2), s.t_ns, float), np.ones((1, 1))) for s in scenes]

    released: dict[str, list[int]] = {}
    for worker in ("none", "thread", "process"):
        stage = PredictionStage(slow, batch_size=3, max_wait_ns=5, ready_after_ns=4, worker=worker)
        got = []
        for t in range(30):
            stage.add(Scene(t, t, [], None))
            for s in stage.advance(t):
                s.resolve()
                assert s.xy_map is not None and s.xy_map[0, 0, 0, 0] == s.t_ns
                got.append(s.t_ns)
        for s in stage.drain():
            s.resolve()
            got.append(s.t_ns)
        stage.close()
        released[worker] = got
    assert released["process"] == released["thread"] == released["none"] == list(range(30))


def test_the_predictor_is_prepared_in_the_worker_before_the_first_batch() -> None:
    import threading

    calls: list[tuple[str, str]] = []

    def prepare() -> None:
        time.sleep(0.02)  # the main thread goes on meanwhile
        calls.append(("prepare", threading.current_thread().name))

    def predict(scenes: Sequence[Scene]) -> list[tuple[Any, Any]]:
        calls.append(("predict", threading.current_thread().name))
        return [(np.zeros((0, 1, 1, 2)), np.zeros((0, 1))) for _ in scenes]

    for bg in (True, False):
        calls.clear()
        stage = PredictionStage(
            predict,
            batch_size=1,
            max_wait_ns=1,
            ready_after_ns=0,
            worker="thread" if bg else "none",
        )
        t0 = time.perf_counter()
        stage.start(prepare)
        assert time.perf_counter() - t0 < 0.015  # not waited for
        stage.add(Scene(0, 0, [], None))
        for s in stage.advance(0) + stage.drain():
            s.resolve()
        stage.close()
        if bg:
            assert [c[0] for c in calls] == ["prepare", "predict"]
            assert calls[0][1] == calls[1][1] != threading.main_thread().name
        else:  # inline: the first predict call prepares itself
            assert calls == [("predict", threading.main_thread().name)]


_CHILD: dict[str, int] = {}


def test_the_worker_process_prepares_inits_and_predicts_in_the_child() -> None:
    def init() -> None:
        _CHILD["init"] = os.getpid()

    def prepare() -> None:
        time.sleep(0.3)  # the parent goes on meanwhile
        _CHILD["prepared"] = os.getpid()
        warnings.warn("traced on first use", RuntimeWarning, stacklevel=1)

    def predict(scenes: Sequence[Scene]) -> list[tuple[Any, Any]]:
        ids = [_CHILD.get("init", -1), _CHILD.get("prepared", -1), os.getpid()]
        return [(np.array(ids, float).reshape(1, 1, 3, 1), np.ones((1, 1))) for _ in scenes]

    stage = PredictionStage(
        predict, batch_size=1, max_wait_ns=1, ready_after_ns=0, worker="process", worker_init=init
    )
    t0 = time.perf_counter()
    stage.start(prepare)
    assert time.perf_counter() - t0 < 0.2  # the fork, not the set-up, is waited for
    assert isinstance(stage.runner, ProcessRunner)
    pid = stage.runner.pid
    stage.add(Scene(0, 0, [], None))
    with pytest.warns(RuntimeWarning, match="traced on first use"):  # handed back
        (scene,) = stage.advance(0) + stage.drain()
        scene.resolve()
    stage.close()
    assert scene.xy_map is not None
    assert scene.xy_map.ravel().tolist() == [pid, pid, pid] and pid != os.getpid()
    assert "prepared" not in _CHILD and not multiprocessing.active_children()


def _hist(rng: np.random.Generator, tid: int, steps: int, t_ns: int = 10**9) -> AgentHistory:
    from tracking.types import AgentClass

    return AgentHistory(
        track_id=tid,
        agent_class=AgentClass(tid % 3),
        t_ns=t_ns,
        dt_s=0.5,
        xy_m=rng.normal(size=(steps, 2)),
        vel_mps=rng.normal(size=(steps, 2)),
        yaw_rad=rng.normal(size=steps),
        valid=rng.random(steps) > 0.3,
        keypoints_xyz_m=rng.normal(size=(steps, 9, 3)),
        keypoints_conf=rng.random((steps, 9)),
        size_m=rng.random(3),
        keypoints_derived=bool(tid % 2),
    )


def _scenes(seed: int) -> list[Scene]:
    """Scenes sent as columns (the model's 5 steps, 8 steps) and as histories (steps that
    differ, stamps that differ, none)."""
    from tracking.types import EgoPose

    rng = np.random.default_rng(seed)
    ego = EgoPose(t_ns=10**9, x_m=1.0, y_m=2.0, z_m=0.0, yaw_rad=0.3)
    return [
        Scene(5, 7, [_hist(rng, i, 5) for i in (4, 0, 2, 1)], ego),
        Scene(6, 8, [_hist(rng, i, 8) for i in range(6)], None),
        Scene(7, 9, [_hist(rng, 9, 5), _hist(rng, 10, 3)], None),  # steps differ
        Scene(8, 10, [_hist(rng, 3, 5), _hist(rng, 4, 5, t_ns=10**9 + 1)], ego),  # stamps
        Scene(9, 11, [], None),
    ]


def test_scenes_cross_to_the_worker_unchanged() -> None:
    scenes = _scenes(seed=0)
    back = unpack_scenes(pack_scenes(scenes))
    assert [(s.t_ns, s.log_time_ns, s.ego) for s in back] == [
        (s.t_ns, s.log_time_ns, s.ego) for s in scenes
    ]
    # as columns where the histories share their length, stamp and step
    assert [s.columns is not None for s in back] == [True, True, False, False, False]
    fields = [f for f in AgentHistory.__dataclass_fields__]
    for a, b in zip(scenes, back, strict=True):
        if b.columns is not None:
            assert b.columns.track_ids == [h.track_id for h in a.histories]
            assert b.columns.classes == [int(h.agent_class) for h in a.histories]
            assert (b.columns.stamps_ns[0], b.columns.dts_s[0]) == (10**9, 0.5)
            assert "histories" not in vars(b)  # not built unless asked for
            for f in (
                "xy_m",
                "vel_mps",
                "yaw_rad",
                "valid",
                "keypoints_xyz_m",
                "keypoints_conf",
                "size_m",
            ):
                assert np.array_equal(
                    getattr(b.columns, f), np.stack([getattr(h, f) for h in a.histories])
                )
        assert len(a.histories) == len(b.histories)
        for ha, hb in zip(a.histories, b.histories, strict=True):
            for f in fields:
                va, vb = getattr(ha, f), getattr(hb, f)
                if isinstance(va, np.ndarray):
                    assert va.dtype == vb.dtype and np.array_equal(va, vb), f
                    assert not vb.flags.writeable
                else:
                    assert va == vb and type(va) is type(vb), f


def _predictors() -> list[Any]:
    from silm.checkpoint import default_checkpoint_path
    from silm.predictor import Predictor

    out = [Predictor.constant_velocity()]
    return out + ([Predictor.from_checkpoint()] if default_checkpoint_path().exists() else [])


class _Reversing:
    """A predictor that answers in the reverse of the agents' order (and notes its inputs)."""

    def __init__(self, inner: Any) -> None:
        self.inner, self.inputs = inner, list[str]()

    def predict(self, scenes: Sequence[Any]) -> Any:
        from silm.predictor import ScenePrediction

        self.inputs.extend(type(s).__name__ for s in scenes)
        return [
            ScenePrediction(p.track_ids[::-1], p.xy_map[::-1], p.probs[::-1], p.dt_s, p.t_ns)
            for p in self.inner.predict(scenes)
        ]


def test_the_worker_predicts_from_the_columns_as_from_the_histories() -> None:
    """The worker's scenes reach the predictor as columns (no history rebuilt) or, where
    they cannot, as histories; the predictions are those of the histories, bit for bit,
    in history order (also from a predictor that answers in another order)."""
    from silm.predictor import SceneInput

    for pred in _predictors():
        for seed in range(3):
            scenes = _scenes(seed)
            want = stage_mod.predictor_fn(pred, SceneInput)(scenes)
            cases = ((pred, True), (_Reversing(pred), True), (_Reversing(pred), False))
            for inner, packed in cases:
                batch: Any = unpack_scenes(pack_scenes(scenes)) if packed else scenes
                got = stage_mod.predictor_fn(inner, SceneInput)(batch)
                if packed:  # the worker's PackedScenes
                    assert not any("histories" in vars(s) for s in batch if s.columns is not None)
                if isinstance(inner, _Reversing):
                    cols = 2 if packed else 0  # the first two scenes of _scenes
                    assert inner.inputs == ["SceneColumns"] * cols + ["SceneInput"] * (5 - cols)
                assert len(got) == len(want)
                for (xa, pa), (xb, pb) in zip(got, want, strict=True):
                    assert xa.dtype == xb.dtype == pa.dtype == pb.dtype == np.float64
                    assert xa.shape == xb.shape and xa.tobytes() == xb.tobytes()
                    assert pa.shape == pb.shape and pa.tobytes() == pb.tobytes()
