"""``replay run LOG``: track, predict with SILM, write ``LOG.silm.mcap`` with metrics.

Exit codes: 0 done; 2 bad usage or bad input (unreadable/truncated-beyond-use
log, no detections or ego pose, unknown topic or class id, existing output
without ``--force``, model that cannot be loaded) — nothing is written then;
130 interrupted (the partial output is removed).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from replay import ReplayError
from replay.decode.roles import RoleOverrides
from replay.json_safe import dumps
from replay.pipeline.config import DEFAULT_MIN_SCORE, PREDICT_WORKERS, RunConfig
from replay.pipeline.summary import RunSummary
from tracking.types import parse_class_map


class UsageError(ReplayError):
    """A command-line value is invalid."""


EXIT_CODES = (
    "exit codes: 0 done; 2 bad usage or bad input (unreadable log, no detections or ego pose, "
    "unknown topic or class id, existing output without --force, model not loadable) - no "
    "output is left behind; 130 interrupted"
)


def configure(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``replay run``."""
    parser.epilog = EXIT_CODES
    parser.add_argument(
        "log",
        nargs="+",
        type=Path,
        help="MCAP file, rosbag2 directory or .db3, ROS 1 .bag (several: split parts)",
    )
    parser.add_argument("-o", "--output", type=Path, help="output MCAP (default: <log>.silm.mcap)")
    parser.add_argument("--force", action="store_true", help="overwrite an existing output")
    parser.add_argument(
        "--start",
        type=float,
        metavar="S",
        help="start: seconds from the log start, or absolute epoch seconds",
    )
    parser.add_argument("--end", type=float, metavar="S", help="end (as --start)")
    parser.add_argument("--detections-topic", help="detections topic (default: found by type)")
    parser.add_argument("--ego-topic", help="ego pose topic: Odometry or /tf (default: by type)")
    parser.add_argument("--keypoints-topic", help="keypoints topic (default: by type)")
    parser.add_argument(
        "--ground-truth-topic", help="ground-truth topic for scoring (default: by type and name)"
    )
    parser.add_argument(
        "--class-map",
        default="",
        metavar="MAP",
        help="integer class ids, e.g. 1=car,2=pedestrian,3=cyclist",
    )
    parser.add_argument(
        "--rate", type=float, metavar="HZ", help="prediction rate (default: the model's own rate)"
    )
    parser.add_argument(
        "--model",
        choices=("silm", "cv"),
        default="silm",
        help="silm (checkpoint) or cv (constant-velocity baseline)",
    )
    parser.add_argument("--checkpoint", type=Path, help="SILM checkpoint (default: bundled)")
    parser.add_argument("--batch-size", type=int, default=32, help="scenes per forward pass")
    parser.add_argument(
        "--min-score",
        type=float,
        default=DEFAULT_MIN_SCORE,
        metavar="P",
        help="leave out detections scored below P (confidence or existence probability, "
        f"0-1; default {DEFAULT_MIN_SCORE}, 0 keeps all)",
    )
    parser.add_argument(
        "--follow-ids",
        action="store_true",
        help="follow the source's track ids (TrackedObjects detections)",
    )
    parser.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--no-hash", action="store_true", help="skip the input SHA-256")
    parser.add_argument(
        "--record-copy",
        action="store_true",
        help="copy an MCAP input record by record instead of chunk by chunk (slower; the "
        "output's messages are then in log-time order in the file too)",
    )
    parser.add_argument(
        "--predict-worker",
        choices=PREDICT_WORKERS,
        default="auto",
        help="where SILM's forward passes run beside the decoding and tracking: a forked "
        "process (own interpreter; the default where the platform forks), a thread, or none "
        "(inline); the output is the same",
    )


def config_from_args(ns: argparse.Namespace) -> RunConfig:
    """The run configuration from parsed arguments.

    Raises:
        UsageError: a value is invalid (class map, rate, batch size).
    """
    try:
        class_map = parse_class_map(ns.class_map)
    except ValueError as err:
        raise UsageError(f"--class-map: {err}") from None
    roles = RoleOverrides(
        ns.detections_topic, ns.ego_topic, ns.keypoints_topic, ns.ground_truth_topic
    )
    try:
        return RunConfig(
            inputs=tuple(ns.log),
            output=ns.output,
            force=ns.force,
            start_s=ns.start,
            end_s=ns.end,
            roles=roles,
            class_map=class_map,
            rate_hz=ns.rate,
            model=ns.model,
            checkpoint=ns.checkpoint,
            batch_size=ns.batch_size,
            hash_input=not ns.no_hash,
            follow_ids=ns.follow_ids,
            min_score=ns.min_score,
            tune_process=True,  # the CLI owns its process: tuned for the run (RunConfig doc)
            chunk_copy=not ns.record_copy,
            predict_worker=ns.predict_worker,
        )
    except ValueError as err:
        raise UsageError(str(err)) from None


def _fmt(v: Any) -> str:
    return f"{v:.3f}" if isinstance(v, float) else str(v)


def print_summary(s: RunSummary) -> None:
    """The end-of-run table (stderr)."""
    from rich.console import Console
    from rich.table import Table

    con = Console(stderr=True)
    for line in s.warnings:
        con.print(f"[yellow]warning:[/] {line}")
    for line in s.role_notes:
        con.print(f"note: {line}")
    t = Table(title=f"replay run → {s.output}")
    t.add_column("item")
    t.add_column("value")
    rows = [
        ("model", f"{s.model['name']} ({s.model['prediction_rate_hz']:.2f} Hz)"),
        *((f"role {k}", v or "-") for k, v in s.roles.items()),
        ("log duration (s)", s.log_duration_s),
        ("messages in / out", f"{s.messages_in} / {s.messages_out}"),
        ("decode failures", sum(s.decode_failures.values())),
        ("scenes / batches", f"{s.scenes} / {s.batches}"),
        ("agents predicted / scored", f"{s.agents_predicted} / {s.agents_scored}"),
        ("scored against", s.scoring),
        ("wall (s)", s.wall_s),
        ("messages/s", s.messages_per_s),
        ("real-time factor", s.realtime_factor),
    ]
    for k, v in rows:
        t.add_row(k, _fmt(v))
    con.print(t)
    m = Table(title="metrics (K modes, miss: minFDE > 2 m)")
    for col in ("class", "scored", "minADE (m)", "minFDE (m)", "miss rate"):
        m.add_column(col)
    overall = s.metrics["overall"]
    for name, row in [*s.metrics["per_class"].items(), ("overall", overall)]:
        m.add_row(
            name,
            str(row["scored"]),
            _fmt(row["min_ade_m"]),
            _fmt(row["min_fde_m"]),
            _fmt(row["miss_rate"]),
        )
    con.print(m)


def main(ns: argparse.Namespace) -> int:
    """Run ``replay run``; returns the exit code."""
    from replay.pipeline.run import run  # deferred: numpy, mcap, rosbags (fast --help)

    cfg = config_from_args(ns)
    show = not ns.no_progress and not ns.json and sys.stderr.isatty()
    summary = _run_with_bar(cfg, run) if show else run(cfg)
    if ns.json:
        print(dumps(summary.as_dict(), indent=2, default=str))
    else:
        print_summary(summary)
    return 1 if summary.problems else 0


def _run_with_bar(cfg: RunConfig, run: Any) -> RunSummary:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    cols = (
        TextColumn("[bold]replay run"),
        BarColumn(),
        TextColumn("{task.fields[log_s]:.1f} / {task.fields[dur_s]:.1f} s log"),
        TextColumn("{task.fields[rate]:.0f} msg/s"),
        TimeElapsedColumn(),
    )
    # refreshed from the callback, not by rich's thread: the run forks its prediction worker
    # and no other thread may hold a lock (stderr's) when it does
    with Progress(*cols, transient=True, auto_refresh=False) as bar:
        task = bar.add_task("run", total=1.0, log_s=0.0, dur_s=0.0, rate=0.0)

        def cb(done_ns: int, total_ns: int, n: int) -> None:
            el = bar.tasks[0].elapsed or 1e-9
            bar.update(
                task,
                completed=done_ns / total_ns,
                log_s=done_ns / 1e9,
                dur_s=total_ns / 1e9,
                rate=n / el,
                refresh=True,
            )

        out: RunSummary = run(cfg, progress=cb)
        return out
