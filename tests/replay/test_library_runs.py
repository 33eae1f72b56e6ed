"""Issue #16 item 19: one process calling ``replay.cli.main`` for ~700 runs was reported to
grow from 310 to 860 MB. Measured on 54875d2 and on e0b74db^ (100 runs of
``fixtures/intersection_vision_msgs.mcap``, cv): 312 MB after the 10th run, 312 MB after
the 100th; this keeps it so: no Python object, thread or descriptor accumulates across
library runs and the RSS stays flat after warm-up."""

from __future__ import annotations

import contextlib
import gc
import io
import os
import threading
from pathlib import Path

from replay.cli import main

ROOT = Path(__file__).resolve().parents[2]
LOG = ROOT / "fixtures" / "intersection_vision_msgs.mcap"


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return 0.0


def _run(out: Path) -> None:
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert main(["run", str(LOG), "--model", "cv", "-o", str(out), "--force"]) == 0


def test_library_runs_leave_nothing_behind(tmp_path: Path) -> None:
    out = tmp_path / "o.mcap"
    for _ in range(5):  # warm-up: imports, typestores, caches filled once
        _run(out)
    gc.collect()
    objects, rss = len(gc.get_objects()), _rss_mb()
    threads, fds = threading.active_count(), len(os.listdir("/proc/self/fd"))
    for _ in range(30):
        _run(out)
    gc.collect()
    assert len(gc.get_objects()) - objects < 2000
    assert threading.active_count() == threads
    assert len(os.listdir("/proc/self/fd")) <= fds
    assert _rss_mb() - rss < 40.0, (rss, _rss_mb())
