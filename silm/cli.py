"""``silm`` command line: train, eval, bench latency. Thin: the work is in library functions.

Exit codes: 0 success, 2 bad usage or input (a SILMError), 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from silm import SILMError

if TYPE_CHECKING:
    from silm.datasets.mixture import Mixture
    from silm.features import SceneArrays


def _add_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train SILM on a dataset's training split")
    p.add_argument(
        "--dataset",
        required=True,
        help="apolloscape | kitti | ethucy | generated, or several comma-separated with the "
        "same timing (e.g. apolloscape,kitti): a mixture whose epochs draw windows by "
        "--dataset-weights",
    )
    p.add_argument(
        "--dataset-weights",
        type=_float_list,
        default=None,
        help="one weight per --dataset (default: all 1): each epoch holds as many windows as "
        "all training splits together, each dataset's share proportional to its weight "
        "(a small dataset given a large share repeats windows); validation is every "
        "dataset's val split, unweighted",
    )
    p.add_argument(
        "--data",
        type=Path,
        action="append",
        required=True,
        help="dataset folder; with several datasets give one --data per dataset, in order, or "
        "one root holding their folders (apolloscape/, kitti_tracking/, ethucy/)",
    )
    p.add_argument(
        "--out", type=Path, required=True, help="best checkpoint (resume state: OUT.last)"
    )
    p.add_argument("--epochs", type=int, default=None, help="default: 128 (Table I)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--modes", type=int, default=None, help="M (default 6; ETH/UCY best-of-20: 20)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--no-si", action="store_true", help="switch the SI module off (ablation)")
    p.add_argument("--learned-gate", action="store_true", help="HiVT-style gate instead of alpha")
    p.add_argument(
        "--scene-frame",
        action="store_true",
        help="features and outputs in the scene frame, not each agent's heading frame (ablation)",
    )
    p.add_argument(
        "--scene-frame-classes",
        type=_class_list,
        default=(2,),
        help="AgentClass ints kept in the scene frame (default 2 = pedestrian; '' for none)",
    )
    p.add_argument(
        "--class-weights",
        type=_float_list,
        default=(),
        help="loss weight per AgentClass: UNKNOWN,VEHICLE,PEDESTRIAN,CYCLIST (default: all 1)",
    )
    p.add_argument("--lr", type=float, default=None, help="Adam learning rate (default 5e-4)")
    p.add_argument("--si-dim", type=int, default=None, help="SI token width (default 32)")
    p.add_argument("--si-heads", type=int, default=None, help="SI attention heads (default 1)")
    p.add_argument(
        "--init",
        type=Path,
        default=None,
        help="start from this checkpoint's weights (those whose name and shape match)",
    )
    p.add_argument(
        "--select-by",
        choices=("minFDE", "WSFDE"),
        default="minFDE",
        help="validation figure that picks the best checkpoint (WSFDE: ApolloScape weights)",
    )
    p.add_argument("--resume", action="store_true", help="continue from OUT.last if present")
    p.add_argument(
        "--reschedule",
        action="store_true",
        help="with --resume: accept a new --epochs (re-fit cosine)",
    )
    p.add_argument(
        "--test-scene", default=None, help="ethucy: the held-out scene (eth, hotel, ...)"
    )
    p.add_argument(
        "--stride", type=int, default=1, help="keep every STRIDE-th window (train and val)"
    )
    p.add_argument("--max-batches", type=int, default=None, help="cap batches per epoch (smoke)")
    p.add_argument("--log-jsonl", type=Path, default=None, help="append one JSON row per epoch")
    p.set_defaults(_run=_run_train)


def _float_list(text: str) -> tuple[float, ...]:
    return tuple(float(x) for x in text.split(",") if x.strip())


def _class_list(text: str) -> tuple[int, ...]:
    return tuple(int(x) for x in text.split(",") if x.strip())


def _sources(ns: argparse.Namespace) -> tuple[list[str], list[Path], list[float]]:
    """(dataset names, their folders, their weights) from --dataset, --data, --dataset-weights."""
    from silm.datasets.registry import resolve_data_dir, spec  # deferred: numpy (fast --help)

    names = [n.strip() for n in ns.dataset.split(",") if n.strip()]
    if not names or len(set(names)) != len(names):
        raise SILMError(f"--dataset: expected distinct names, got {ns.dataset!r}")
    timing = {n: spec(n) for n in names}
    if len(set(timing.values())) > 1:
        raise SILMError(f"--dataset: datasets of a mixture need the same timing, got {timing}")
    if len(ns.data) == 1:
        dirs = [resolve_data_dir(n, ns.data[0]) for n in names]
    elif len(ns.data) == len(names):
        dirs = list(ns.data)
    else:
        raise SILMError(f"--data: give one root or one folder per dataset ({len(names)})")
    weights = list(ns.dataset_weights) if ns.dataset_weights is not None else [1.0] * len(names)
    if len(weights) != len(names):
        raise SILMError(f"--dataset-weights: {len(weights)} weights for {len(names)} datasets")
    return names, dirs, weights


def _training_windows(
    ns: argparse.Namespace,
) -> tuple[Sequence[SceneArrays] | Mixture, list[SceneArrays], tuple[dict[str, Any], ...]]:
    """(training windows or their mixture, validation windows, the mixture's sources)."""
    # deferred: numpy and the dataset readers (fast --help)
    from silm.datasets.mixture import Mixture, Source
    from silm.datasets.registry import load_windows

    if ns.stride < 1:
        raise SILMError("--stride must be >= 1")
    names, dirs, weights = _sources(ns)
    loaded = [
        (load_windows(n, d, "train", ns.test_scene), load_windows(n, d, "val", ns.test_scene))
        for n, d in zip(names, dirs, strict=True)
    ]
    loaded = [(tr[:: ns.stride], va[:: ns.stride]) for tr, va in loaded]
    va = [w for _, v in loaded for w in v]
    if len(names) == 1:
        return loaded[0][0], va, ()
    mix = Mixture([Source(n, tr, w) for n, (tr, _), w in zip(names, loaded, weights, strict=True)])
    info = tuple(
        {
            "name": n,
            "data": str(d),
            "weight": w,
            "train_windows": len(tr),
            "val_windows": len(v),
            "drawn_per_epoch": c,
        }
        for n, d, w, (tr, v), c in zip(names, dirs, weights, loaded, mix.counts(), strict=True)
    )
    for row in info:
        print(f"  {row}", flush=True)
    return mix, va, info


def _run_train(ns: argparse.Namespace) -> int:
    # deferred: torch (fast --help)
    from silm.config import SILMConfig
    from silm.datasets.registry import spec
    from silm.train import TrainOptions, train

    s = spec(ns.dataset.split(",")[0])
    cfg = SILMConfig(
        history_steps=s.history_steps,
        future_steps=s.future_steps,
        dt_s=s.dt_s,
        use_si=not ns.no_si,
        learned_gate=ns.learned_gate,
        agent_frame=not ns.scene_frame,
        scene_frame_classes=tuple(ns.scene_frame_classes),
        loss_class_weights=tuple(ns.class_weights),
        seed=ns.seed,
    )
    if ns.epochs is not None:
        cfg = cfg.replace(epochs=ns.epochs)
    if ns.modes is not None:
        cfg = cfg.replace(num_modes=ns.modes)
    if ns.lr is not None:
        cfg = cfg.replace(lr=ns.lr)
    if ns.si_dim is not None:
        cfg = cfg.replace(si_dim=ns.si_dim)
    if ns.si_heads is not None:
        cfg = cfg.replace(si_heads=ns.si_heads)
    train_set, va, info = _training_windows(ns)
    print(
        f"{ns.dataset}: {len(train_set)} training and {len(va)} validation windows; "
        f"config {cfg.to_dict()}",
        flush=True,
    )
    tag = ns.dataset if ns.test_scene is None else f"{ns.dataset}:{ns.test_scene}"
    result = train(
        cfg,
        train_set,
        va,
        TrainOptions(
            out=ns.out,
            resume=ns.resume,
            reschedule=ns.reschedule,
            threads=ns.threads,
            max_batches_per_epoch=ns.max_batches,
            log_jsonl=ns.log_jsonl,
            dataset=tag,
            init_from=ns.init,
            select_by=ns.select_by,
            sources=info,
        ),
        log=lambda line: print(line, flush=True),
    )
    print(
        f"best val {ns.select_by} {result['best_minFDE']:.3f} after {result['train_time_s']:.0f} s "
        f"-> {ns.out}"
    )
    return 0


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="silm", description="SILM joint trajectory prediction")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    _add_train(sub)
    try:
        import silm.cli_eval as cli_eval  # deferred: its commands' modules

        cli_eval.add_commands(sub)
    except ModuleNotFoundError as err:
        if err.name != "silm.cli_eval":
            raise
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code."""
    ns = _parser().parse_args(argv)
    try:
        return int(ns._run(ns))
    except SILMError as err:
        print(f"silm: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


def entry() -> None:
    """Console-script entry point."""
    sys.exit(main())
