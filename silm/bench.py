"""Protocol C: model latency, one scene per call, eval mode, no grad, CPU.

Legend: N agents, T history steps, F future steps, K keypoints.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch

from silm.baselines import constant_velocity
from silm.checkpoint import default_checkpoint_path, load_payload
from silm.config import SILMConfig
from silm.features import SceneBatch
from silm.model import SILM, compile_for_inference
from silm.traced import trace_for_inference

SETTINGS: dict[str, tuple[int, int, float]] = {  # name -> (T, F, dt_s)
    "2Hz": (5, 6, 0.5),
    "10Hz": (20, 30, 0.1),
}


def synthetic_scene(n: int, t: int, f: int, dt_s: float, seed: int = 0) -> SceneBatch:
    """One scene of ``n`` moving agents in a 120 m square, every step valid, keypoints present."""
    g = torch.Generator().manual_seed(seed)
    xy0 = (torch.rand(1, n, 1, 2, generator=g) - 0.5) * 120.0
    vel = torch.randn(1, n, 1, 2, generator=g) * 4.0
    xy = xy0 + vel * (torch.arange(t, dtype=torch.float32) * dt_s).view(1, 1, t, 1)
    kp = torch.cat(
        [
            xy.unsqueeze(-2) + torch.randn(1, n, t, 9, 2, generator=g),
            torch.rand(1, n, t, 9, 1, generator=g),
        ],
        dim=-1,
    )
    return SceneBatch(
        agent_class=torch.randint(0, 4, (1, n), generator=g),
        xy=xy,
        vel=vel.expand(1, n, t, 2).clone(),
        yaw=torch.atan2(vel[..., 1], vel[..., 0]).expand(1, n, t).clone(),
        valid=torch.ones(1, n, t, dtype=torch.bool),
        kp_xyz=kp,
        kp_conf=torch.rand(1, n, t, 9, generator=g),
        fut_xy=torch.zeros(1, n, f, 2),
        fut_valid=torch.zeros(1, n, f, dtype=torch.bool),
        scored=torch.ones(1, n, dtype=torch.bool),
        agent_mask=torch.ones(1, n, dtype=torch.bool),
    )


def time_calls(fn: Callable[[], object], calls: int, warmup: int) -> dict[str, float]:
    """Median and p95 wall time (ms) of ``calls`` calls after ``warmup``, and median CPU time.

    The CPU time (``time.thread_time``) of a one-thread call excludes the time
    the thread waited for a core, so it is the steadier figure on a shared
    machine; the wall time is the protocol's figure.
    """
    for _ in range(warmup):
        fn()
    wall, cpu = np.empty(calls), np.empty(calls)
    for i in range(calls):
        c0, t0 = time.thread_time(), time.perf_counter()
        fn()
        wall[i], cpu[i] = time.perf_counter() - t0, time.thread_time() - c0
    return {
        "median_ms": float(np.median(wall) * 1e3),
        "p95_ms": float(np.percentile(wall, 95) * 1e3),
        "cpu_median_ms": float(np.median(cpu) * 1e3),
    }


def latency_table(
    agents: Sequence[int] = (8, 32, 64, 128),
    threads: Sequence[int] = (1, 2),
    settings: Sequence[str] = ("2Hz", "10Hz"),
    calls: int = 100,
    warmup: int = 10,
    base: SILMConfig | None = None,
    compile_models: bool = False,
) -> list[dict[str, Any]]:
    """Rows (setting, threads, N, method, median_ms, p95_ms, params) for SILM, no-SI and CV.

    The architecture is ``base`` (default: the bundled checkpoint's) with the
    setting's timing, seeded random weights, each model's :meth:`SILM.for_inference` copy
    eager and traced (:func:`silm.traced.trace_for_inference`, as ``replay run`` runs it).

    With ``compile_models`` each SILM model is also timed through
    :func:`silm.model.compile_for_inference` (static shapes: one compilation per
    agent count, timed as ``compile_s`` and excluded from the calls).
    """
    rows: list[dict[str, Any]] = []
    base = bundled_config() if base is None else base
    old_threads = torch.get_num_threads()
    try:
        for setting in settings:
            t, f, dt = SETTINGS[setting]
            cfg = base.replace(history_steps=t, future_steps=f, dt_s=dt)
            torch.manual_seed(0)
            raw = {"SILM": SILM(cfg), "SILM without SI": SILM(cfg.replace(use_si=False))}
            models: dict[str, Any] = {name: m.for_inference() for name, m in raw.items()}
            for name, m in raw.items():  # as the predictor runs them: traced
                models[f"{name} (traced)"] = _WithParams(trace_for_inference(m), models[name])
            if compile_models:
                for name, m in raw.items():
                    models[f"{name} (torch.compile)"] = compile_for_inference(m)
            for n_threads in threads:
                torch.set_num_threads(n_threads)
                for n in agents:
                    scene = synthetic_scene(n, t, f, dt)
                    methods: dict[str, tuple[Callable[[], object], int]] = {
                        name: (_bound(m, scene), _params(m)) for name, m in models.items()
                    }
                    methods["constant velocity"] = (_cv(scene, f, dt), 0)
                    for name, (fn, params) in methods.items():
                        extra: dict[str, float] = {}
                        with torch.inference_mode():
                            if name.endswith("(torch.compile)"):
                                t0 = time.perf_counter()
                                fn()  # compiles for this shape
                                extra["compile_s"] = time.perf_counter() - t0
                            stats = {**time_calls(fn, calls, warmup), **extra}
                        rows.append(
                            {
                                "setting": setting,
                                "threads": n_threads,
                                "agents": n,
                                "method": name,
                                "params": params,
                                **stats,
                            }
                        )
    finally:
        torch.set_num_threads(old_threads)
    return rows


def bundled_config() -> SILMConfig:
    """The architecture of the bundled checkpoint (the defaults if it is missing)."""
    path = default_checkpoint_path()
    if not path.exists():
        return SILMConfig()
    return SILMConfig.from_dict(load_payload(path)["config"])


def _cv(scene: SceneBatch, future_steps: int, dt_s: float) -> Callable[[], object]:
    return lambda: constant_velocity(scene, future_steps, dt_s)


class _WithParams:
    """A callable model (traced) that counts the parameters of the module it came from."""

    def __init__(self, fn: Callable[[SceneBatch], object], module: torch.nn.Module) -> None:
        self.fn, self.module = fn, module

    def __call__(self, batch: SceneBatch) -> object:
        return self.fn(batch)

    def parameters(self) -> Any:
        return self.module.parameters()


def _bound(model: Any, scene: SceneBatch) -> Callable[[], object]:
    return lambda: model(scene)


def _params(model: Any) -> int:
    return sum(p.numel() for p in model.parameters())


def format_latency(rows: Sequence[dict[str, Any]]) -> str:
    lines = [
        "| setting | threads | N | method | median ms | p95 ms | CPU median ms | params |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        method = r["method"] + (f", compiled in {r['compile_s']:.0f} s" if "compile_s" in r else "")
        lines.append(
            f"| {r['setting']} | {r['threads']} | {r['agents']} | {method} | "
            f"{r['median_ms']:.2f} | {r['p95_ms']:.2f} | {r['cpu_median_ms']:.2f} | {r['params']} |"
        )
    return "\n".join(lines)
