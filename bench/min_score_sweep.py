"""Choosing ``replay run``'s default ``--min-score`` on the train drives of ``kitti_logs``.

For each threshold, every PointRCNN log of the selected drives (``kitti_pcnn_SSSS.bag``
and the Autoware ``kitti_aw_SSSS/``) is run with the constant-velocity model (the tracks,
and so the agents, do not depend on the predictor) and its predictions scored against the
GT json as Protocol F does (:mod:`real_logs`). Reported per threshold: agents predicted,
the share that lie on a GT object (precision), GT-scorable objects covered (matched and
scored agents), minFDE6 over all scored and over moving ones. The default is chosen on
the train split (``--split train``) only; report val figures with ``bench/real_logs.py``.

    .venv/bin/python bench/min_score_sweep.py --split train --thresholds 0,0.3,0.5,0.7,0.9
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import real_logs as rl

from replay.pipeline.config import RunConfig
from replay.pipeline.run import run
from tracking.types import AgentClass

CLASS_MAP = {
    1: AgentClass.VEHICLE,
    2: AgentClass.VEHICLE,
    3: AgentClass.PEDESTRIAN,
    4: AgentClass.CYCLIST,
}


def sweep(
    logs: Path, seqs: list[str], kinds: list[str], thresholds: list[float], out: Path
) -> list[dict[str, Any]]:
    """One pooled Protocol F row per (kind, threshold)."""
    rows = []
    for kind in kinds:
        for thr in thresholds:
            pooled: list[rl.AgentRow] = []
            metrics = []
            for seq in seqs:
                gt = rl.load_gt(logs / f"kitti_{seq}_gt.json")
                log = rl.log_path(logs, kind, seq)
                dst = out / f"{kind}_{seq}_{thr}.mcap"
                s = run(
                    RunConfig(
                        inputs=(log,),
                        output=dst,
                        force=True,
                        model="cv",
                        class_map=CLASS_MAP if log.suffix == ".bag" else {},
                        min_score=thr,
                        hash_input=False,
                    )
                )
                pooled.extend(rl.score_output(dst, gt))
                metrics.append(s.metrics)
                dst.unlink()
            agg = rl.aggregate(pooled, metrics)
            rows.append(
                {
                    "kind": kind,
                    "min_score": thr,
                    "predicted": agg["predicted"],
                    "match_share": agg["match_share"],
                    "matched": agg["matched"],
                    "scored": agg["all"]["n"],
                    "min_fde_all": agg["all"]["min_fde_m"],
                    "moving": agg["moving"]["n"],
                    "min_fde_moving": agg["moving"]["min_fde_m"],
                }
            )
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", type=Path, default=rl.DEFAULT_LOGS)
    ap.add_argument("--split", choices=("train", "val"), default="train")
    ap.add_argument("--kinds", default="pcnn,aw")
    ap.add_argument("--thresholds", default="0,0.3,0.5,0.7,0.9")
    ap.add_argument("--json", action="store_true")
    ns = ap.parse_args(argv)
    seqs = list(rl.TRAIN if ns.split == "train" else rl.VAL)
    thresholds = [float(t) for t in ns.thresholds.split(",")]
    with tempfile.TemporaryDirectory(prefix="min-score-") as tmp:
        rows = sweep(ns.logs, seqs, ns.kinds.split(","), thresholds, Path(tmp))
    if ns.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"min-score sweep, {ns.split} drives {','.join(seqs)}, model cv (Protocol F scoring)")
    print(
        "| kind | min score | predicted | on a GT object | scored | minFDE6 all | moving "
        "| minFDE6 moving |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        f = lambda v: "–" if v is None else f"{v:.3f}"  # noqa: E731
        print(
            f"| {r['kind']} | {r['min_score']} | {r['predicted']} | "
            f"{100 * (r['match_share'] or 0):.1f} % | {r['scored']} | {f(r['min_fde_all'])} | "
            f"{r['moving']} | {f(r['min_fde_moving'])} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
