"""Protocol E, fresh processes: ``replay run`` of one log by several code trees, interleaved.

Each round runs every variant once, in a new Python process (as a user's ``replay
run`` runs: the first run of a process pays its start-up), one after the other:
the replay child of ``bench/replay_throughput.py``, timed after the imports. A
variant is a source tree (``.`` = this checkout; another commit with ``git
archive REV | tar -x -C DIR``), imported first on ``sys.path``. Printed per
variant: wall, CPU and main-thread CPU time, median and minimum over the rounds
(the machine's speed drifts; the median of interleaved rounds is the fairer
comparison), and minFDE as a check that the variants did the same work. Run::

    .venv/bin/python bench/replay_fresh_ab.py [LOG] --variant NAME=DIR ... [--rounds 8]
        [--model silm|cv]

Without ``LOG`` the 60 s / 10 Hz / 50-agent Protocol E log with the point cloud is
generated into a temporary directory.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from replay_throughput import _generate, _run_child  # the same child processes


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", nargs="?", type=Path, help="log to replay (default: generated)")
    ap.add_argument(
        "--variant",
        action="append",
        required=True,
        metavar="NAME=DIR",
        help="a code tree to time ('.' for this checkout); repeat",
    )
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--model", choices=("silm", "cv"), default="silm")
    ns = ap.parse_args()
    variants = []
    for v in ns.variant:
        name, _, d = v.partition("=")
        variants.append((name, Path(d or ".").resolve()))
    with tempfile.TemporaryDirectory() as tmp:
        log = ns.log
        if log is None:
            log = Path(tmp) / "e_60s_pc.mcap"
            _generate(log, 60.0, 50, True)
        rows: dict[str, list[dict[str, Any]]] = {name: [] for name, _ in variants}
        out = Path(tmp) / "out.mcap"
        for _ in range(ns.rounds):
            for name, src in variants:
                out.unlink(missing_ok=True)  # no earlier output to replace inside the timing
                rows[name].append(_run_child("replay", log, out, ns.model, src))
    print(f"{ns.rounds} rounds, {log}, model {ns.model}")
    print(
        "| variant | wall median (min) s | CPU median (min) s | main-thread CPU median s | minFDE |"
    )
    print("|---|---|---|---|---|")
    for name, rs in rows.items():
        w, c, m = ([r[k] for r in rs] for k in ("wall_s", "cpu_s", "main_cpu_s"))
        med = statistics.median
        print(
            f"| {name} | {med(w):.3f} ({min(w):.3f}) | {med(c):.3f} ({min(c):.3f}) "
            f"| {med(m):.3f} | {rs[0]['min_fde_m']:.5f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
