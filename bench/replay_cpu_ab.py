"""CPU seconds of ``replay run`` (inline, no worker) on logs, for several code trees, interleaved.

Each tree runs in its own fresh interpreter (``--child``), importing the packages from
that tree; the figure is the fewest process CPU seconds of ``--repeat`` runs after one
warm-up (CPU time, not wall: on a shared 2-core VM the wall clock is noisy), with the
run's overall minFDE and scored count beside (to see an output change). Usage::

    .venv/bin/python bench/replay_cpu_ab.py --trees /tmp/base . --logs LOG [LOG ...]
        [--model cv] [--repeat 3] [--rounds 2]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

CLASS_MAP = {1: "vehicle", 2: "vehicle", 3: "pedestrian", 4: "cyclist"}


def _child(tree: str, logs: list[str], model: str, repeat: int) -> None:
    sys.path.insert(0, tree)
    from replay.pipeline.config import RunConfig
    from replay.pipeline.run import run
    from tracking.types import AgentClass

    cm = {k: AgentClass[v.upper()] for k, v in CLASS_MAP.items()}
    out = {}
    for log in map(Path, logs):
        cfg = RunConfig(
            inputs=(log,),
            output=Path(f"/tmp/cpu_ab_{log.name}.mcap"),
            force=True,
            model=model,
            class_map=cm if log.suffix == ".bag" else {},
            predict_worker="none",
            hash_input=False,
        )
        run(cfg)  # warm-up
        cpu = []
        for _ in range(repeat):
            c0 = time.process_time()
            s = run(cfg)
            cpu.append(time.process_time() - c0)
        out[log.name] = {
            "cpu_s": min(cpu),
            "min_fde_m": s.metrics["overall"]["min_fde_m"],
            "scored": s.agents_scored,
        }
    print(json.dumps(out))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trees", nargs="+", required=True)
    ap.add_argument("--logs", nargs="+", required=True)
    ap.add_argument("--model", default="cv")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ns = ap.parse_args()
    if ns.child:
        _child(ns.trees[0], ns.logs, ns.model, ns.repeat)
        return 0
    best: dict[tuple[str, str], dict[str, float]] = {}
    for _ in range(ns.rounds):
        for tree in ns.trees:
            res = subprocess.run(
                [
                    sys.executable,
                    __file__,
                    "--child",
                    "--trees",
                    tree,
                    "--logs",
                    *ns.logs,
                    "--model",
                    ns.model,
                    "--repeat",
                    str(ns.repeat),
                ],
                capture_output=True,
                text=True,
                check=True,
            )
            for log, r in json.loads(res.stdout.strip().splitlines()[-1]).items():
                key = (tree, log)
                if key not in best or r["cpu_s"] < best[key]["cpu_s"]:
                    best[key] = r
    base = ns.trees[0]
    print("| log | tree | CPU s | vs first tree | minFDE (m) | scored |")
    print("|---|---|---|---|---|---|")
    for (tree, log), r in best.items():
        ratio = r["cpu_s"] / best[(base, log)]["cpu_s"]
        print(
            f"| {log} | {tree} | {r['cpu_s']:.2f} | {ratio:.2f}x | {r['min_fde_m']:.4f} | "
            f"{r['scored']} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
