"""``silm eval`` and ``silm bench latency`` subcommands (thin wrappers over library calls)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from silm import SILMError

NOSI_NAME = "silm_nosi_apolloscape.pt"
BUNDLED_FOR = ("apolloscape", "kitti")  # datasets the bundled 2 Hz, 5 -> 6 step models fit


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "eval",
        help="Table II: baselines, SILM without SI and SILM on a split; per class all, "
        "moving (true future moves >= 1 m) and static agents",
    )
    p.add_argument("--dataset", required=True, help="apolloscape | kitti | ethucy | generated")
    p.add_argument(
        "--data",
        type=Path,
        required=True,
        help="dataset folder, or a root holding it (apolloscape/, kitti_tracking/, ethucy/)",
    )
    p.add_argument(
        "--split",
        choices=("val", "all", "train", "test"),
        default="val",
        help="val (default) or all: every file in DATA",
    )
    p.add_argument("--checkpoint", type=Path, default=None, help="SILM (default: the bundled one)")
    p.add_argument(
        "--nosi-checkpoint",
        type=Path,
        default=None,
        help="SILM without SI (default: the bundled one, if present)",
    )
    p.add_argument("--k", type=int, default=6, help="modes scored (default 6)")
    p.add_argument("--test-scene", default=None, help="ethucy: the held-out scene")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", action="store_true", help="print JSON instead of tables")
    p.set_defaults(_run=_run_eval)
    b = sub.add_parser("bench", help="benchmarks")
    bsub = b.add_subparsers(dest="bench", metavar="BENCH", required=True)
    lat = bsub.add_parser("latency", help="Protocol C: SILM vs no-SI vs CV, one scene per call")
    lat.add_argument("--agents", default="8,32,64,128")
    lat.add_argument("--threads", default="1,2")
    lat.add_argument("--settings", default="2Hz,10Hz")
    lat.add_argument("--calls", type=int, default=100)
    lat.add_argument("--warmup", type=int, default=10)
    lat.add_argument("--json", action="store_true")
    lat.add_argument(
        "--compile",
        action="store_true",
        help="also time the models through torch.compile (half a minute per model and shape)",
    )
    lat.set_defaults(_run=_run_latency)


def _ints(text: str) -> list[int]:
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise SILMError(f"expected comma-separated integers, got {text!r}") from None


def _run_eval(ns: argparse.Namespace) -> int:
    # deferred: torch (fast --help)
    import torch

    from silm.checkpoint import default_checkpoint_path, load_checkpoint
    from silm.datasets.registry import load_windows, spec
    from silm.evaluate import baseline_methods, evaluate, format_table, model_method

    torch.set_num_threads(ns.threads)
    s = spec(ns.dataset)
    scenes = load_windows(ns.dataset, ns.data, ns.split, ns.test_scene)
    methods = baseline_methods(s.future_steps, s.dt_s, ns.k)
    bundled = ns.dataset in BUNDLED_FOR
    nosi = ns.nosi_checkpoint or (
        default_checkpoint_path().with_name(NOSI_NAME) if bundled else None
    )
    full = ns.checkpoint or (default_checkpoint_path() if bundled else None)
    info: dict[str, Any] = {}
    for label, path in (("SILM without SI", nosi), ("SILM", full)):
        if path is None or not Path(path).exists():
            continue
        model, meta = load_checkpoint(Path(path))
        if (model.cfg.history_steps, model.cfg.future_steps) != (s.history_steps, s.future_steps):
            raise SILMError(
                f"{path}: trained for {model.cfg.history_steps}->{model.cfg.future_steps} "
                f"steps, {ns.dataset} needs {s.history_steps}->{s.future_steps}"
            )
        methods[label] = model_method(model)
        info[label] = {"checkpoint": str(path), "meta": meta}
    weights = (
        None if ns.dataset == "ethucy" else {"vehicle": 0.20, "pedestrian": 0.58, "cyclist": 0.22}
    )
    results = evaluate(scenes, methods, ns.k, class_weights=weights)
    header = {
        "dataset": ns.dataset,
        "split": ns.split,
        "windows": len(scenes),
        "k": ns.k,
        "threads": ns.threads,
        "test_scene": ns.test_scene,
        "models": info,
    }
    if ns.json:
        print(json.dumps({**header, "results": results}, indent=2))
    else:
        print(f"{ns.dataset} {ns.split}: {len(scenes)} windows, K={ns.k}, {ns.threads} thread(s)")
        print(format_table(results, ns.k))
    return 0


def _run_latency(ns: argparse.Namespace) -> int:
    from silm.bench import format_latency, latency_table  # deferred: torch (fast --help)

    settings = [x.strip() for x in ns.settings.split(",") if x.strip()]
    rows = latency_table(
        agents=_ints(ns.agents),
        threads=_ints(ns.threads),
        settings=settings,
        calls=ns.calls,
        warmup=ns.warmup,
        compile_models=ns.compile,
    )
    print(json.dumps(rows, indent=2) if ns.json else format_latency(rows))
    return 0
