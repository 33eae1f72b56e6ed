"""Issue #16: nothing lost, nothing silent, no traceback. Each test here failed on the
code before its fix (the item number of the issue in its name or docstring)."""

from __future__ import annotations

import errno
import hashlib
import json
import math
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import replaylogs as rl
from mcap.reader import make_reader
from mcap.writer import Writer

from replay.cli import main
from replay.msgs import msgdef_text, ros2_typestore

SPEC = rl.LogSpec(duration_s=8.0, agents=3)
ROOT = Path(__file__).resolve().parents[2]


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


# -- helpers: a synthetic log with some messages changed ---------------------------------


def _mutated(path: Path, mutate: Callable[[str, int, Any, int], tuple[Any, int]]) -> Path:
    """:func:`replaylogs.messages` written as MCAP, each (topic, k-th, msg, t) through mutate."""
    store = ros2_typestore()
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        ids: dict[str, int] = {}
        seen: dict[str, int] = {}
        for topic, typ, t_ns, msg in rl.messages(SPEC):
            if topic not in ids:
                sid = w.register_schema(typ, "ros2msg", msgdef_text(typ, 2).encode())
                ids[topic] = w.register_channel(topic, "cdr", sid)
            k = seen[topic] = seen.get(topic, -1) + 1
            msg, log_ns = mutate(topic, k, msg, t_ns)
            w.add_message(ids[topic], log_ns, bytes(store.serialize_cdr(msg, typ)), log_ns)
        w.finish()
    return path


def _run_json(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, dict[str, Any], str]:
    code = main(["run", *args, "--model", "cv", "--json"])
    cap = capsys.readouterr()
    return code, (json.loads(cap.out) if cap.out.strip() else {}), cap.err


# -- items 4, 5, 9: FIFO, Ctrl-C at start-up, unreadable files ---------------------------


def test_a_fifo_is_refused_not_waited_on(tmp_path: Path) -> None:
    """``mkfifo f.mcap; replay run f.mcap`` blocked forever."""
    fifo = tmp_path / "f.mcap"
    os.mkfifo(fifo)
    proc = subprocess.run([sys.executable, "-c", "from replay.cli import entry; entry()", "run",
                           str(fifo), "--model", "cv"],
                          capture_output=True, text=True, timeout=60, cwd=ROOT)  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert "f.mcap" in proc.stderr and "not a regular file" in proc.stderr


def test_ctrl_c_while_the_command_loads_is_130(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    """SIGINT during start-up (the command's imports) gave a traceback and -2."""
    from replay import cli

    def interrupted(name: str) -> Any:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli.importlib, "import_module", interrupted)
    assert cli.main(["run", "x.mcap"]) == 130
    assert "interrupted" in capsys.readouterr().err


@pytest.mark.parametrize("kind", ["mcap", "bag"])
def test_an_unreadable_log_is_exit_2_naming_it(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
        kind: str) -> None:  # fmt: skip
    """EACCES on an .mcap or .bag: PermissionError traceback (emulated: tests may run as root)."""
    log = (rl.write_mcap(tmp_path / "in.mcap", SPEC) if kind == "mcap"
           else rl.write_ros1_bag(tmp_path / "in.bag", SPEC))  # fmt: skip
    real = Path.open

    def denied(self: Path, *a: Any, **k: Any) -> Any:
        if self == log:
            raise PermissionError(13, "Permission denied", str(self))
        return real(self, *a, **k)

    monkeypatch.setattr(Path, "open", denied)
    assert main(["run", str(log), "--model", "cv"]) == 2
    err = capsys.readouterr().err
    assert str(log) in err and "Permission denied" in err


# -- items 7, 10: log time 0, disk full ---------------------------------------------------


@pytest.mark.parametrize("record_copy", [False, True])
def test_log_time_zero_with_real_stamps(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                        record_copy: bool) -> None:  # fmt: skip
    """Log time 0, header stamps of 2023: struct.error (argument out of range)."""
    log = _mutated(tmp_path / "t0.mcap", lambda topic, k, msg, t: (msg, 0))
    extra = ["--record-copy"] if record_copy else []
    code, d, err = _run_json(capsys, str(log), *extra)
    assert code == 0, err
    assert d["agents_predicted"] > 0
    with (tmp_path / "t0.silm.mcap").open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        n = sum(1 for _ in reader.iter_messages(topics=["/silm/tracks"]))
    assert n > 0


def test_disk_full_with_record_copy_is_exit_2_and_no_output(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    """ENOSPC with --record-copy: OSError traceback."""
    from replay.sinks import mcap_out

    log = rl.write_mcap(tmp_path / "in.mcap", SPEC)
    real_init = mcap_out.TempOutput.__init__

    class Full:
        def __init__(self, f: Any) -> None:
            self.f, self.n = f, 0

        def write(self, b: bytes) -> int:
            self.n += len(b)
            if self.n > 200:  # past the header: the metadata, messages or the summary
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            return int(self.f.write(b))

        def __getattr__(self, name: str) -> Any:
            return getattr(self.f, name)

    def init(self: Any, *a: Any, **k: Any) -> None:
        real_init(self, *a, **k)
        self.stream = Full(self.stream)

    monkeypatch.setattr(mcap_out.TempOutput, "__init__", init)
    assert main(["run", str(log), "--model", "cv", "--record-copy"]) == 2
    err = capsys.readouterr().err
    assert "in.silm.mcap" in err and "No space left" in err and "Traceback" not in err
    assert not (tmp_path / "in.silm.mcap").exists()
    _no_temp_left(tmp_path)


# -- items 13, 14: input a run could not use is warned about --------------------------------


def _nan_odometry(topic: str, k: int, msg: Any, t: int) -> tuple[Any, int]:
    if topic == rl.ODOM and k % 10 == 3:
        msg.pose.pose.position.x = float("nan")
    return msg, t


def _bad_nanosec(topic: str, k: int, msg: Any, t: int) -> tuple[Any, int]:
    if topic == rl.DET and k % 10 == 5:
        msg.header.stamp.nanosec = 1_500_000_000
    return msg, t


def _nan_size(topic: str, k: int, msg: Any, t: int) -> tuple[Any, int]:
    if topic == rl.DET and k % 5 == 2 and msg.objects:
        msg.objects[0].shape.dimensions.x = float("nan")
    return msg, t


@pytest.mark.parametrize(("mutate", "says"), [
    (_nan_odometry, "8 ego poses had NaN or infinite values"),
    (_bad_nanosec, "8 messages could not be decoded"),
    (_nan_size, "detections had NaN or infinite values"),
])  # fmt: skip
def test_input_the_run_could_not_use_is_a_warning(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], mutate: Any, says: str) -> None:
    """NaN odometry, nanosec >= 1e9, NaN sizes in some messages: exit 0, no warning."""
    log = _mutated(tmp_path / "m.mcap", mutate)
    code, d, err = _run_json(capsys, str(log))
    assert code == 0, err
    assert d["agents_predicted"] > 0
    assert any(says in w for w in d["warnings"]), d["warnings"]
    assert all(v is None or math.isfinite(v) for v in d["metrics"]["overall"].values())
