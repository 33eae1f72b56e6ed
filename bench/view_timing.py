"""Time ``replay view --save`` on the Protocol E benchmark log (60 s, 50 agents, point cloud).

    .venv/bin/python bench/view_timing.py                     # 60 s with the point cloud
    .venv/bin/python bench/view_timing.py --duration-s 600 --no-pointcloud   # a 10-minute log

Generates the log, replays it once (``replay run`` library call, to get the
augmented log the viewer reads), then times decoding the augmented log and
writing the ``.rrd`` separately (median of ``--repeat`` runs) and prints the
sizes. The replay itself is not part of the view time.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from replay.generate.scenario import ScenarioConfig, generate
from replay.generate.writers import write_mcap
from replay.pipeline.config import RunConfig
from replay.pipeline.run import run
from replay.view.reader import read_view_data
from replay.view.rerun_out import write_rrd


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=60.0)
    ap.add_argument("--agents", type=int, default=50)
    ap.add_argument("--no-pointcloud", action="store_true")
    ap.add_argument("--model", default="cv")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="view-timing-") as tmp:
        raw, aug, rrd = Path(tmp) / "bench.mcap", Path(tmp) / "bench.silm.mcap", Path(tmp) / "b.rrd"
        write_mcap(
            generate(
                ScenarioConfig(
                    duration_s=args.duration_s,
                    agents=args.agents,
                    pointcloud=not args.no_pointcloud,
                    seed=0,
                )
            ),
            raw,
        )
        t0 = time.perf_counter()
        summary = run(RunConfig(inputs=(raw,), output=aug, model=args.model))
        run_s = time.perf_counter() - t0
        reads, writes = [], []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            data = read_view_data(aug)
            reads.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            stats = write_rrd(data, rrd)
            writes.append(time.perf_counter() - t0)
        result = {
            "duration_s": args.duration_s,
            "agents": args.agents,
            "pointcloud": not args.no_pointcloud,
            "model": args.model,
            "augmented_mb": aug.stat().st_size / 1e6,
            "rrd_mb": rrd.stat().st_size / 1e6,
            "replay_run_s": run_s,
            "agents_predicted": summary.agents_predicted,
            "decode_s_median": statistics.median(reads),
            "write_rrd_s_median": statistics.median(writes),
            "total_s_median": statistics.median(r + w for r, w in zip(reads, writes, strict=True)),
            "entities": stats.entities,
            "rows": stats.rows,
        }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
