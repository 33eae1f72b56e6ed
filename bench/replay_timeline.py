"""Where a replay's wall time goes: each worker's activity in 50 ms steps of one ``replay run``.

Wraps the pipeline's units of work (a chunk read and decompressed, a write job, the
input's hash, the predictor's set-up and each ``predict`` call) and the main thread's
waits (for a batch's prediction, for the writer's queue, for other futures), runs the
log ``--runs`` times in this process and prints the last run's timeline: per 50 ms,
the fraction of it each was busy (a busy worker may still wait for the GIL or a
core). Run::

    .venv/bin/python bench/replay_timeline.py LOG [--runs 2] [--step-ms 50]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from collections import defaultdict
from collections.abc import Callable
from concurrent.futures import Future
from pathlib import Path
from typing import Any

_LABELS = ("chunk", "write", "sha", "prepare", "predict", "W:batch", "W:writer", "W:other")


def _instrument(iv: dict[str, list[tuple[float, float]]]) -> None:
    import silm.predictor as predictor
    from replay.pipeline import output, stage
    from replay.sinks import mcap_copy
    from replay.sources import mcap_chunks

    main = threading.main_thread()

    def wrap(owner: Any, name: str, label: str, main_only: bool = False) -> None:
        fn: Callable[..., Any] = getattr(owner, name)

        def timed(*args: Any, **kwargs: Any) -> Any:
            if main_only and threading.current_thread() is not main:
                return fn(*args, **kwargs)
            t = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                iv[label].append((t, time.perf_counter()))

        setattr(owner, name, timed)

    wrap(mcap_chunks, "_load", "chunk")
    for name in ("_copy_chunk", "_write_silm_chunk", "_metadata", "_put", "_emit"):
        wrap(mcap_copy.ChunkCopyWriter, name, "write")
    wrap(output.BackgroundHash, "_work", "sha")
    wrap(predictor.Predictor, "prepare", "prepare")
    wrap(predictor.Predictor, "predict", "predict")
    wrap(stage.Job, "assign", "W:batch", main_only=True)
    wrap(mcap_copy.ChunkCopyWriter, "_check", "W:writer", main_only=True)
    wrap(Future, "result", "W:future", main_only=True)


def _busy(iv: list[tuple[float, float]], a: float, b: float) -> float:
    return sum(max(0.0, min(b, y) - max(a, x)) for x, y in iv)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", type=Path)
    ap.add_argument("--runs", type=int, default=2, help="runs in this process; the last is shown")
    ap.add_argument("--step-ms", type=float, default=50.0)
    ap.add_argument("--model", choices=("silm", "cv"), default="silm")
    ns = ap.parse_args()
    import torch  # noqa: F401  (imported before the timing, as in the other benches)

    from replay.pipeline.config import RunConfig
    from replay.pipeline.run import run

    iv: dict[str, list[tuple[float, float]]] = defaultdict(list)
    _instrument(iv)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.mcap"
        for _ in range(ns.runs):
            iv.clear()
            out.unlink(missing_ok=True)
            t0 = time.perf_counter()
            run(RunConfig(inputs=(ns.log,), output=out, force=True, model=ns.model))
            t1 = time.perf_counter()
    step = ns.step_ms / 1000.0
    print(f"wall {t1 - t0:.3f} s (run {ns.runs} in this process)")
    print("| t (s) | " + " | ".join(_LABELS) + " |")
    print("|---" * (len(_LABELS) + 1) + "|")
    for i in range(int((t1 - t0) / step) + 1):
        a, b = t0 + i * step, t0 + (i + 1) * step
        row = []
        for label in _LABELS:
            if label == "W:other":  # futures other than a batch's: chunks, the hash
                busy = _busy(iv["W:future"], a, b) - _busy(iv["W:batch"], a, b)
            else:
                busy = _busy(iv[label], a, b)
            row.append(f"{max(busy, 0.0) / step:.2f}")
        print(f"| {i * step:.2f} | " + " | ".join(row) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
