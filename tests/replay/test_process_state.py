"""``run()`` as a library call leaves the process alone; the CLI entry tunes it (and says so).

Checked from the run's progress callback (so, during the run): the collector's frozen
generation, the GIL switch interval and torch's thread count are the caller's, and glibc's
malloc thresholds were never set by a library call.
"""

from __future__ import annotations

import gc
import sys
from pathlib import Path

import pytest
import replaylogs as rl

from replay.pipeline import alloc
from replay.pipeline.config import RunConfig
from replay.pipeline.run import run


@pytest.mark.parametrize("worker", ["thread", "none"])
def test_library_run_changes_nothing_process_wide(
    tmp_path: Path, worker: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    import torch

    monkeypatch.setattr(alloc, "_applied", [])  # as in a fresh process
    log = rl.write_mcap(tmp_path / "l.mcap", rl.LogSpec(duration_s=6.0))
    switch, threads = sys.getswitchinterval(), torch.get_num_threads()
    seen: list[tuple[int, float, int]] = []

    def progress(done_ns: int, total_ns: int, n: int) -> None:
        seen.append((gc.get_freeze_count(), sys.getswitchinterval(), torch.get_num_threads()))

    s = run(RunConfig(inputs=(log,), predict_worker=worker), progress=progress)
    assert s.agents_predicted > 0 and seen
    assert set(seen) == {(0, switch, threads)}
    assert alloc._applied == []  # mallopt never called
    assert "tune_process" not in RunConfig(inputs=(log,)).as_dict()


def test_the_cli_tunes_its_own_process() -> None:
    import argparse

    from replay.commands.run import config_from_args, configure

    p = argparse.ArgumentParser()
    configure(p)
    assert config_from_args(p.parse_args(["x.mcap"])).tune_process is True
    assert RunConfig(inputs=(Path("x.mcap"),)).tune_process is False
