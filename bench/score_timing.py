"""Time ``replay score`` on an archive of generated logs: 1 vs 2 local workers, and Ray.

    .venv/bin/python bench/score_timing.py --logs 8 --duration-s 30 --agents 20

Generates the archive once (seeds 0..N-1) in a temporary directory, then
scores it from scratch (fresh output directory each time, so nothing is
resumed) with: the local pool at 1 and 2 workers (1 math thread each, the
default), 1 worker with 2 threads (torch's own default here), and Ray with a local
2-CPU cluster (its start-up included, as a user sees it). Prints a Markdown
table and the JSON of the numbers. Wall times include worker start-up
(spawned processes import torch).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from replay.generate.scenario import ScenarioConfig, generate
from replay.generate.writers import write_mcap
from replay.score.batch import BatchConfig, run_batch
from replay.score.jobs import ScoreConfig


def _default_model() -> str:
    try:
        from silm.predictor import Predictor

        Predictor.from_checkpoint(None)
    except Exception:  # no bundled checkpoint in this checkout
        return "cv"
    return "silm"


def _time(
    archive: Path, out: Path, model: str, executor: str, workers: int, threads: int | None = None
) -> dict[str, object]:
    cfg = BatchConfig(
        inputs=(archive,),
        out_dir=out,
        score=ScoreConfig(model=model),
        executor=executor,
        workers=workers,
        report=False,
        threads_per_worker=threads,
    )
    t0 = time.perf_counter()
    outcome = run_batch(cfg)
    wall = time.perf_counter() - t0
    ok = [r for r in outcome.results if r.status == "ok"]
    return {
        "executor": executor,
        "workers": workers,
        "threads": threads or 1,
        "wall_s": wall,
        "ok": len(ok),
        "failed": len(outcome.failed),
        "job_s_sum": sum(r.duration_s for r in ok),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", type=int, default=8)
    ap.add_argument("--duration-s", type=float, default=30.0)
    ap.add_argument("--agents", type=int, default=20)
    ap.add_argument(
        "--model",
        default=None,
        help="silm or cv (default: silm if a checkpoint is bundled, else cv)",
    )
    ap.add_argument("--no-ray", action="store_true")
    args = ap.parse_args()
    model = args.model or _default_model()
    with tempfile.TemporaryDirectory(prefix="score-timing-") as tmp:
        archive = Path(tmp) / "archive"
        archive.mkdir()
        t0 = time.perf_counter()
        for seed in range(args.logs):
            write_mcap(
                generate(ScenarioConfig(duration_s=args.duration_s, agents=args.agents, seed=seed)),
                archive / f"drive{seed:02d}.mcap",
            )
        gen_s = time.perf_counter() - t0
        runs = [
            _time(archive, Path(tmp) / "local1", model, "local", 1),
            _time(archive, Path(tmp) / "local2", model, "local", 2),
            _time(archive, Path(tmp) / "local1t2", model, "local", 1, threads=2),
        ]
        if not args.no_ray:
            runs.append(_time(archive, Path(tmp) / "ray2", model, "ray", 2))
    base = float(runs[0]["wall_s"])  # type: ignore[arg-type]
    print(
        f"archive: {args.logs} logs × {args.duration_s:g} s, {args.agents} agents; model "
        f"{model}; generated in {gen_s:.1f} s\n"
    )
    print("| executor | workers | threads/worker | wall (s) | speed-up vs 1 worker | logs ok |")
    print("|---|---|---|---|---|---|")
    for r in runs:
        wall = float(r["wall_s"])  # type: ignore[arg-type]
        print(
            f"| {r['executor']} | {r['workers']} | {r['threads']} | {wall:.1f} "
            f"| {base / wall:.2f}× | {r['ok']} |"
        )
    if len(runs) == 4:
        overhead = float(runs[3]["wall_s"]) - float(runs[1]["wall_s"])  # type: ignore[arg-type]
        print(f"\nRay overhead vs the local pool at 2 workers: {overhead:+.1f} s")
    print(
        "\n"
        + json.dumps(
            {
                "model": model,
                "logs": args.logs,
                "duration_s": args.duration_s,
                "agents": args.agents,
                "runs": runs,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
