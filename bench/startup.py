"""Issue #19: ``replay run LOG`` from a fresh interpreter, whole (start-up, imports, the run).

Each round runs every variant (a source tree: ``.`` for this checkout, another commit
with ``git archive REV | tar -x -C DIR``) once per model, one after the other, as a user
types the command: ``python -c "from replay.cli import entry; entry()" run LOG -o OUT
--force --model M``, the tree first on ``PYTHONPATH`` and as the working directory.
Printed per variant and model: median and minimum wall time over the rounds (the
process from start to exit), CPU time (user + system, the child's), peak RSS, and the
ratio to the first variant. Run::

    .venv/bin/python bench/startup.py --variant base=/tmp/base --variant new=. [--rounds 7]
        [--models silm,cv] [LOG]

Default ``LOG``: ``fixtures/intersection.mcap`` (20 s). The targets of the issue: at most
2.0 s wall with SILM and 1.2 s with ``--model cv``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def once(tree: Path, log: Path, model: str, out: Path) -> tuple[float, float, float]:
    """(wall s, CPU s, peak RSS MB) of one fresh ``replay run``."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    cmd = [
        sys.executable,
        "-c",
        "from replay.cli import entry; entry()",
        "run",
        str(log),
        "-o",
        str(out),
        "--force",
        "--model",
        model,
        "--no-progress",
    ]
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        cmd, cwd=tree, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    assert proc.stderr is not None
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)  # this child's own resource use
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{tree} {model}: exit {proc.returncode}: {err[-500:]}")
    return wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", nargs="?", type=Path, default=ROOT / "fixtures" / "intersection.mcap")
    ap.add_argument("--variant", action="append", required=True, metavar="NAME=DIR")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--models", default="silm,cv")
    ns = ap.parse_args()
    variants = [(v.split("=", 1)[0], Path(v.split("=", 1)[1]).resolve()) for v in ns.variant]
    models = ns.models.split(",")
    log = ns.log.resolve()
    rows: dict[tuple[str, str], list[tuple[float, float, float]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for _, tree in variants:  # warm the page cache and the traced-model cache
            for model in models:
                once(tree, log, model, Path(tmp) / "o.mcap")
        for _ in range(ns.rounds):
            for name, tree in variants:
                for model in models:
                    rows.setdefault((name, model), []).append(
                        once(tree, log, model, Path(tmp) / f"{name}.mcap")
                    )
    print(f"log {log.name}, {ns.rounds} rounds (fresh interpreter each run)")
    print(
        f"{'variant':<10}{'model':<7}{'wall med':>10}{'wall min':>10}{'cpu med':>9}"
        f"{'rss MB':>8}{'x first':>9}"
    )
    first = {m: statistics.median(w for w, _, _ in rows[(variants[0][0], m)]) for m in models}
    for model in models:
        for name, _ in variants:
            r = rows[(name, model)]
            wall = statistics.median(w for w, _, _ in r)
            print(
                f"{name:<10}{model:<7}{wall:>10.3f}{min(w for w, _, _ in r):>10.3f}"
                f"{statistics.median(c for _, c, _ in r):>9.3f}{max(m for _, _, m in r):>8.0f}"
                f"{wall / first[model]:>9.3f}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
