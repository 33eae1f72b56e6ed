"""``silm`` command line: train, eval, bench latency. Thin: the work is in library functions.

Exit codes: 0 success, 2 bad usage or input (a SILMError), 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from silm import SILMError


def _add_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train SILM on a dataset's training split")
    p.add_argument("--dataset", required=True, help="apolloscape | ethucy | generated")
    p.add_argument("--data", type=Path, required=True, help="dataset folder")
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


def _run_train(ns: argparse.Namespace) -> int:
    from silm.config import SILMConfig
    from silm.datasets.registry import load_windows, spec
    from silm.train import TrainOptions, train

    s = spec(ns.dataset)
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
    tr = load_windows(ns.dataset, ns.data, "train", ns.test_scene)
    va = load_windows(ns.dataset, ns.data, "val", ns.test_scene)
    if ns.stride < 1:
        raise SILMError("--stride must be >= 1")
    tr, va = tr[:: ns.stride], va[:: ns.stride]
    print(
        f"{ns.dataset}: {len(tr)} training and {len(va)} validation windows; "
        f"config {cfg.to_dict()}",
        flush=True,
    )
    tag = ns.dataset if ns.test_scene is None else f"{ns.dataset}:{ns.test_scene}"
    result = train(
        cfg,
        tr,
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
        import silm.cli_eval as cli_eval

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
