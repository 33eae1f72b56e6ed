"""Forward passes in a background thread: same output as inline, errors still surface."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import replaylogs as rl
from mcap.reader import make_reader

import replay.pipeline.run as run_mod
from replay.pipeline.config import RunConfig
from replay.pipeline.run import run
from replay.pipeline.stage import PredictionStage, Scene


def _all(path: Path) -> list[tuple[str, int, int, bytes]]:
    with path.open("rb") as f:
        return [(c.topic, m.log_time, m.sequence, m.data)
                for _, c, m in make_reader(f).iter_messages(log_time_order=True)]  # fmt: skip


def _tiny_checkpoint(path: Path) -> Path:
    import torch

    from silm.checkpoint import save_checkpoint
    from silm.config import SILMConfig
    from silm.model import SILM

    torch.manual_seed(0)
    save_checkpoint(path, SILM(SILMConfig(hidden_dim=16, si_dim=8, num_heads=2)), meta={})
    return path


def test_same_messages_with_and_without_the_thread(tmp_path: Path) -> None:
    import torch

    ckpt = _tiny_checkpoint(tmp_path / "tiny.pt")
    log = rl.write_mcap(tmp_path / "s.mcap", rl.LogSpec(duration_s=10.0, agents=3),
                        chunk_size=16 * 1024)  # fmt: skip
    threads = torch.get_num_threads()
    outs = {}
    for bg in (True, False):
        out = tmp_path / f"s{bg}.mcap"
        s = run(RunConfig(inputs=(log,), output=out, checkpoint=ckpt, batch_size=4,
                          hash_input=False, predict_thread=bg))  # fmt: skip
        outs[bg] = (s, _all(out))
    assert torch.get_num_threads() == threads  # restored after the run
    assert outs[True][1] == outs[False][1]
    assert outs[True][0].metrics == outs[False][0].metrics
    assert outs[True][0].batches == outs[False][0].batches > 2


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


def test_a_failing_forward_pass_fails_the_run(tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    from silm.predictor import Predictor

    monkeypatch.setattr(run_mod, "load_predictor",
                        lambda cfg: _Failing(Predictor.constant_velocity()))  # fmt: skip
    log = rl.write_mcap(tmp_path / "f.mcap", rl.LogSpec(duration_s=10.0, agents=3))
    out = tmp_path / "f.out.mcap"
    with pytest.raises(RuntimeError, match="forward blew up"):
        run(RunConfig(inputs=(log,), output=out, model="silm", batch_size=2, hash_input=False))
    assert not out.exists() and not list(tmp_path.glob(".*.tmp"))


def test_stage_releases_the_same_scenes_in_the_background() -> None:
    def slow(scenes: Sequence[Scene]) -> list[tuple[Any, Any]]:
        time.sleep(0.01)
        return [(np.full((1, 1, 1, 2), s.t_ns, float), np.ones((1, 1))) for s in scenes]

    released: dict[bool, list[int]] = {}
    for bg in (False, True):
        stage = PredictionStage(slow, batch_size=3, max_wait_ns=5, ready_after_ns=4,
                                background=bg)  # fmt: skip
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
        released[bg] = got
    assert released[True] == released[False] == list(range(30))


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
        stage = PredictionStage(predict, batch_size=1, max_wait_ns=1, ready_after_ns=0,
                                background=bg)  # fmt: skip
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
