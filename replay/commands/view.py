"""``replay view LOG``: review an augmented log (or a raw log with ``--predict``) in Rerun.

Examples::

    replay view out/intersection.silm.mcap --save out/intersection.rrd   # no viewer (CI)
    replay view out/intersection.silm.mcap                               # spawns a viewer
    replay view out/intersection.silm.mcap --connect                     # running viewer
    replay view fixtures/intersection.mcap --predict --save out/x.rrd    # pipeline in memory

``--save`` follows ``replay run``'s rules for its output: written under a temporary
name and renamed when complete (nothing partial is left), an existing file replaced
only with ``--force``, never the input.

Exit codes: 0 shown or saved; 2 a log it cannot use: unreadable, or without a
tracked agent or prediction to show (the message says why: a raw log without
``/silm/`` channels wants ``--predict``; empty or undecodable ``/silm/``
channels are named); 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from replay import ReplayError
from replay.sinks.outfile import check_not_input, check_target
from replay.view.reader import ViewReadError, read_view_data
from replay.view.rerun_log import ViewConfig
from replay.view.rerun_out import send_to_viewer, write_rrd
from replay.view.usable import no_agents_reason
from tracking.types import parse_class_map

_DEFAULT = "default"


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``view`` arguments."""
    parser.epilog = (
        "exit codes: 0 shown or saved; 2 unreadable log, or no tracked agent or "
        "prediction in it (a raw log: use --predict); 130 interrupted"
    )
    parser.add_argument(
        "log", type=Path, help="augmented log (LOG.silm.mcap), or a raw log with --predict"
    )
    out = parser.add_mutually_exclusive_group()
    out.add_argument(
        "--save", type=Path, metavar="OUT.rrd", help="write a recording instead of opening a viewer"
    )
    out.add_argument(
        "--connect",
        nargs="?",
        const=_DEFAULT,
        default=None,
        metavar="URL",
        help="send to a running viewer (default: Rerun's local gRPC URL)",
    )
    parser.add_argument(
        "--force", action="store_true", help="--save: overwrite an existing recording"
    )
    parser.add_argument(
        "--predict", action="store_true", help="run the pipeline on LOG first (in a temporary file)"
    )
    parser.add_argument(
        "--checkpoint",
        type=Path,
        default=None,
        help="SILM checkpoint for --predict (default: the bundled one)",
    )
    parser.add_argument(
        "--model",
        default=None,
        help="predictor for --predict (e.g. silm, cv); default: the run default",
    )
    parser.add_argument(
        "--class-map",
        default="",
        metavar="MAP",
        help="for --predict on ROS 1 vision_msgs logs, e.g. 1=car,2=pedestrian",
    )
    parser.add_argument("--trail-s", type=float, default=2.0, help="history trail length (s)")


def _predict(log: Path, out: Path, ns: argparse.Namespace) -> None:
    """Run ``replay run``'s library function on ``log`` into ``out``."""
    # deferred: the pipeline (numpy, mcap, rosbags, tracking), only for --predict
    from replay.pipeline.config import RunConfig
    from replay.pipeline.run import run

    try:
        class_map = parse_class_map(ns.class_map)
    except ValueError as err:
        raise ReplayError(f"--class-map: {err}") from None
    run(
        RunConfig(
            inputs=(log,),
            output=out,
            force=True,
            model=ns.model or "silm",
            checkpoint=ns.checkpoint,
            class_map=class_map,
        )
    )


def main(ns: argparse.Namespace) -> int:
    """Decode the log, then save, spawn or connect."""
    cfg = ViewConfig(trail_s=ns.trail_s)
    t0 = time.perf_counter()
    if ns.save is not None:  # before any work: the same rules as run's output
        if ns.save.suffix != ".rrd":
            raise ReplayError(f"{ns.save}: --save needs an .rrd path")
        check_not_input(ns.save, [ns.log])
        check_target(ns.save, ns.force)
    if ns.predict:
        with tempfile.TemporaryDirectory(prefix="replay-view-") as tmp:
            augmented = Path(tmp) / f"{ns.log.name}.silm.mcap"
            _predict(ns.log, augmented, ns)
            data = read_view_data(augmented)
            why = no_agents_reason(augmented, data)
            if why is not None:
                raise ViewReadError(f"{ns.log}: nothing to show after --predict: {why}")
    else:
        data = read_view_data(ns.log)
        why = no_agents_reason(ns.log, data)
        if why is not None:
            raise ViewReadError(f"{ns.log}: nothing to show: {why}")
    t_read = time.perf_counter() - t0
    if ns.save is not None:
        ns.save.parent.mkdir(parents=True, exist_ok=True)
        stats = write_rrd(data, ns.save, cfg)
        where = str(ns.save)
    else:
        url = None if ns.connect in (None, _DEFAULT) else ns.connect
        stats = send_to_viewer(data, spawn=ns.connect is None, url=url, config=cfg)
        where = "spawned viewer" if ns.connect is None else (url or "local viewer")
    total = time.perf_counter() - t0
    for line in data.warnings:
        print(f"replay view: warning: {line}", file=sys.stderr)
    print(
        f"replay view: {stats.entities} entities, {stats.rows} rows -> {where} "
        f"(decode {t_read:.2f} s, total {total:.2f} s; reference: {data.reference_source})",
        file=sys.stderr,
    )
    return 0
