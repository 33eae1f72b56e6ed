"""The predictor with and without pose rows on the scenes of a real replay, one process.

Runs ``replay run`` on LOG once with a recording predictor (the ``predict`` calls and
their scenes, as the pipeline makes them), then replays those calls through two
predictors of the bundled checkpoint, one thread: one encoding each distinct
(agent, step) row of a call once (``silm.pose_rows``, as ``replay run`` does) and
one running the SI module inside every scene's forward pass. Calls interleaved;
printed: the minimum CPU time of each over the repeats, the rows encoded against
the rows in the batches, and the largest difference of their predictions. Run::

    .venv/bin/python bench/pose_rows.py LOG [--repeat 4]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np


def _captured_calls(log: Path) -> list[list[Any]]:
    """The scene lists of every ``predict`` call of one replay of ``log``."""
    from replay.pipeline.config import RunConfig
    from replay.pipeline.run import run
    from silm.predictor import Predictor

    calls: list[list[Any]] = []
    original = Predictor.predict

    def recording(self: Predictor, scenes: Sequence[Any]) -> Any:
        calls.append(list(scenes))
        return original(self, scenes)

    Predictor.predict = recording  # type: ignore[method-assign]
    try:
        with tempfile.TemporaryDirectory() as tmp:
            run(RunConfig(inputs=(log,), output=Path(tmp) / "out.mcap", force=True))
    finally:
        Predictor.predict = original  # type: ignore[method-assign]
    return calls


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", type=Path)
    ap.add_argument("--repeat", type=int, default=4)
    ns = ap.parse_args()
    import torch

    from silm.pose_rows import distinct_pose_rows
    from silm.predictor import Predictor

    calls = _captured_calls(ns.log)
    torch.set_num_threads(1)
    rows = Predictor.from_checkpoint(None)
    per_scene = Predictor.from_checkpoint(None)
    per_scene._pose_rows = None  # the SI module inside every scene's forward pass
    for p in (rows, per_scene):
        p.prepare()
        for scenes in calls:
            p.predict(scenes)  # warm-up: every shape once
    diff = 0.0
    for scenes in calls:
        for a, b in zip(rows.predict(scenes), per_scene.predict(scenes), strict=True):
            if a.xy_map.size:
                diff = max(diff, float(np.abs(a.xy_map - b.xy_map).max()))
    cpu: dict[str, list[float]] = {"pose rows": [], "per scene": []}
    for _ in range(ns.repeat):
        for name, p in (("pose rows", rows), ("per scene", per_scene)):
            t = time.thread_time()
            for scenes in calls:
                p.predict(scenes)
            cpu[name].append(time.thread_time() - t)
    encoded = sum(
        distinct_pose_rows([rows._align(h) for s in scenes for h in s.histories]).count
        for scenes in calls
    )
    in_batches = sum(len(s.histories) * rows.history_steps for scenes in calls for s in scenes)
    print(f"{len(calls)} predict calls, {sum(len(c) for c in calls)} scenes")
    for name, v in cpu.items():
        print(f"{name:10s} CPU min {min(v):.4f} s over {ns.repeat} repeats")
    print(f"rows encoded {encoded} (pose rows) against {in_batches} agent steps in the scenes")
    print(f"largest difference of the predicted positions: {diff:.2e} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
