"""Issue #16: nothing lost, nothing silent, no traceback. Each test here failed on the
code before its fix (the item number of the issue in its name or docstring)."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest
import replaylogs as rl

from replay.cli import main

SPEC = rl.LogSpec(duration_s=8.0, agents=3)


def _digest(p: Path) -> str:
    if p.is_dir():
        return hashlib.sha256(b"".join(_digest(q).encode() for q in sorted(p.rglob("*"))
                                       if q.is_file())).hexdigest()  # fmt: skip
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _no_temp_left(d: Path) -> None:
    assert not [q for q in d.rglob(".*.tmp")], list(d.rglob(".*.tmp"))


# -- item 1: an output that is an input ---------------------------------------------------


@pytest.mark.parametrize("kind", ["mcap", "dot", "bag", "db3", "into-rosbag2", "symlink"])
def test_an_output_onto_an_input_is_refused_even_with_force(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str) -> None:  # fmt: skip
    """``replay run IN -o IN --force`` replaced the recording (exit 0)."""
    if kind == "bag":
        log = rl.write_ros1_bag(tmp_path / "in.bag", SPEC)
        inp, out = log, log
    elif kind in ("db3", "into-rosbag2"):
        log = rl.write_rosbag2(tmp_path / "bag2", SPEC)
        db3 = next(log.glob("*.db3"))
        inp = db3 if kind == "db3" else log
        out = db3 if kind == "db3" else log / "x.mcap"
    else:
        log = rl.write_mcap(tmp_path / "in.mcap", SPEC)
        inp, out = log, log
        if kind == "dot":
            out = tmp_path / "." / "in.mcap"
        elif kind == "symlink":
            out = tmp_path / "link.mcap"
            out.symlink_to(log)
    before = _digest(log)
    extra = ["--class-map", "1=car,2=pedestrian,3=cyclist"] if kind == "bag" else []
    code = main(["run", str(inp), "-o", str(out), "--force", "--model", "cv", *extra])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "replace the recording" in err or "inside the input directory" in err
    assert _digest(log) == before
    _no_temp_left(tmp_path)


def test_an_ordinary_output_beside_the_input_still_runs(tmp_path: Path) -> None:
    log = rl.write_mcap(tmp_path / "in.mcap", SPEC)
    assert main(["run", str(log), "-o", str(tmp_path / "in.out.mcap"), "--model", "cv"]) == 0


# -- item 2: view --save: temporary file, --force --------------------------------------


def _augmented(tmp_path: Path) -> Path:
    log = rl.write_mcap(tmp_path / "in.mcap", SPEC)
    out = tmp_path / "in.silm.mcap"
    assert main(["run", str(log), "-o", str(out), "--model", "cv"]) == 0
    return out


def test_view_save_keeps_an_existing_file_without_force(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    aug = _augmented(tmp_path)
    rrd = tmp_path / "v.rrd"
    rrd.write_bytes(b"keep me")
    assert main(["view", str(aug), "--save", str(rrd)]) == 2
    assert "exists" in capsys.readouterr().err and rrd.read_bytes() == b"keep me"
    assert main(["view", str(aug), "--save", str(rrd), "--force"]) == 0
    assert rrd.stat().st_size > 1000
    assert main(["view", str(aug), "--save", str(aug.with_suffix(".rrd")), "--force"]) == 0
    _no_temp_left(tmp_path)


def test_view_save_failing_midway_leaves_nothing_partial(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    """A failure after the recording started left a partial .rrd (seen: 129 KB)."""
    from replay.sinks import rerun_view

    aug = _augmented(tmp_path)
    rrd = tmp_path / "v.rrd"
    rrd.write_bytes(b"old")
    real = rerun_view.log_view

    def broken(data, rec, cfg):  # type: ignore[no-untyped-def]
        real(data, rec, cfg)
        rec.flush()
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(rerun_view, "log_view", broken)
    assert main(["view", str(aug), "--save", str(rrd), "--force"]) == 2
    assert "No space left" in capsys.readouterr().err
    assert rrd.read_bytes() == b"old"
    _no_temp_left(tmp_path)
    rrd.unlink()
    assert main(["view", str(aug), "--save", str(rrd)]) == 2
    assert not rrd.exists()
    _no_temp_left(tmp_path)


def test_stale_temp_files_of_dead_runs_are_removed(tmp_path: Path) -> None:
    """Item 3 (run after SIGKILL): the next output to the same target removes them."""
    log = rl.write_mcap(tmp_path / "in.mcap", SPEC)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()  # fmt: skip
    stale = tmp_path / f".in.silm.mcap.{dead}.tmp"
    stale.write_bytes(b"partial")
    other = tmp_path / f".other.mcap.{dead}.tmp"
    other.write_bytes(b"not ours")
    live = tmp_path / f".in.silm.mcap.{os.getppid()}.tmp"  # a live process's file stays
    live.write_bytes(b"in use")
    assert main(["run", str(log), "--model", "cv"]) == 0
    assert not stale.exists() and other.exists() and live.exists()
