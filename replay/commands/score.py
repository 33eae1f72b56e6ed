"""``replay score ARCHIVE... -o DIR``: score every log, write results, summary and report.

Examples::

    replay score archive/ -o results/silm --workers 2
    replay score archive/ -o results/cv --model cv
    replay score archive/ -o results/silm --compare results/cv        # report with deltas
    replay score archive/ -o results/silm --executor ray               # local Ray cluster
    replay score archive/ -o results/silm --executor ray --ray-address ray://head:10001

Re-running with the same ``-o`` skips logs already scored with the same
input, model and config. Exit code 1 when any log failed, 130 on Ctrl-C
(what finished is kept).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from replay import ReplayError
from replay.score.batch import BatchConfig, run_batch
from replay.score.jobs import ScoreConfig
from tracking.types import parse_class_map


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``score`` arguments."""
    parser.add_argument(
        "inputs",
        nargs="+",
        type=Path,
        metavar="ARCHIVE",
        help="directories to search for logs, or single logs",
    )
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        required=True,
        metavar="DIR",
        help="output directory (results.parquet, summary.json, report.html)",
    )
    parser.add_argument(
        "--model", default="silm", choices=("silm", "cv"), help="predictor (default silm)"
    )
    parser.add_argument("--checkpoint", type=Path, default=None, help="SILM checkpoint")
    parser.add_argument(
        "--write-logs",
        type=Path,
        default=None,
        metavar="DIR",
        help="keep each augmented log in DIR (linked from the report)",
    )
    parser.add_argument(
        "--executor",
        default="local",
        choices=("local", "ray"),
        help="local process pool (default) or Ray",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=1,
        help="pool processes, or CPUs of a local Ray cluster (default 1)",
    )
    parser.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDR",
        help="running Ray cluster (default: start a local one)",
    )
    parser.add_argument(
        "--compare",
        type=Path,
        default=None,
        metavar="OTHER_RESULTS_DIR",
        help="add side-by-side deltas against another results directory",
    )
    parser.add_argument(
        "--class-map",
        default="",
        metavar="MAP",
        help="integer class ids of ROS 1 vision_msgs logs, e.g. "
        "1=car,2=pedestrian,3=cyclist (as replay run)",
    )
    parser.add_argument(
        "--min-score",
        type=float,
        default=None,
        metavar="P",
        help="as replay run --min-score (default: replay run's)",
    )
    parser.add_argument("--no-report", action="store_true", help="skip report.html")


def _print_totals(totals: dict[str, dict[str, float | int]]) -> None:
    def f(v: float | int) -> str:
        return "–" if isinstance(v, float) and not math.isfinite(v) else f"{v:.3f}"

    print(f"{'class':<18}{'scored':>8}{'minADE':>9}{'minFDE':>9}{'MR':>8}")
    for name, t in totals.items():
        print(
            f"{name:<18}{t['scored']:>8}{f(t['min_ade_m']):>9}{f(t['min_fde_m']):>9}"
            f"{f(t['miss_rate']):>8}"
        )


def main(ns: argparse.Namespace) -> int:
    """Run the batch; 0 all ok, 1 some log failed, 130 interrupted."""
    from replay.score.results import totals  # deferred: pyarrow (fast --help)

    try:
        class_map = parse_class_map(ns.class_map)
    except ValueError as err:
        raise ReplayError(f"--class-map: {err}") from None
    options: tuple[tuple[str, object], ...] = (("class_map", class_map),) if class_map else ()
    if ns.min_score is not None:  # else RunConfig's default (in the cache key all the same)
        options += (("min_score", ns.min_score),)
    cfg = BatchConfig(
        inputs=tuple(ns.inputs),
        out_dir=ns.output,
        score=ScoreConfig(
            model=ns.model,
            checkpoint=ns.checkpoint,
            write_logs_dir=ns.write_logs,
            run_options=options,
        ),
        executor=ns.executor,
        workers=ns.workers,
        ray_address=ns.ray_address,
        compare=ns.compare,
        report=not ns.no_report,
    )
    outcome = run_batch(cfg)
    _print_totals(totals(outcome.results))
    failed = outcome.failed
    print(
        f"replay score: {len(outcome.results)} logs ({outcome.skipped} reused), "
        f"{len(failed)} failed, {outcome.wall_s:.1f} s -> {outcome.table_path}"
        + (f", {outcome.report_path}" if outcome.report_path else ""),
        file=sys.stderr,
    )
    for r in failed:
        print(f"  failed: {r.name}: {r.error}", file=sys.stderr)
    if outcome.interrupted:
        print(
            "replay score: interrupted; finished logs are kept (re-run to resume)", file=sys.stderr
        )
        return 130
    return 1 if failed else 0
