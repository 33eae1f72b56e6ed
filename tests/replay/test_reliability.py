"""Issue #16: nothing lost, nothing silent, no traceback. Each test here failed on the
code before its fix (the item number of the issue in its name or docstring)."""

from __future__ import annotations

import errno
import hashlib
import json
import math
import os
import signal
import struct
import subprocess
import sys
import time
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
        return hashlib.sha256(
            b"".join(_digest(q).encode() for q in sorted(p.rglob("*")) if q.is_file())
        ).hexdigest()
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _no_temp_left(d: Path) -> None:
    assert not [q for q in d.rglob(".*.tmp")], list(d.rglob(".*.tmp"))


# -- item 1: an output that is an input ---------------------------------------------------


@pytest.mark.parametrize("kind", ["mcap", "dot", "bag", "db3", "into-rosbag2", "symlink"])
def test_an_output_onto_an_input_is_refused_even_with_force(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str
) -> None:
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
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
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
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A failure after the recording started left a partial .rrd (seen: 129 KB)."""
    from replay.view import rerun_out as rerun_view  # write_rrd calls its log_view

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
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    stale = tmp_path / f".in.silm.mcap.{dead}.tmp"
    stale.write_bytes(b"partial")
    other = tmp_path / f".other.mcap.{dead}.tmp"
    other.write_bytes(b"not ours")
    live = tmp_path / f".in.silm.mcap.{os.getppid()}.tmp"  # a live process's file stays
    live.write_bytes(b"in use")
    assert main(["run", str(log), "--model", "cv"]) == 0
    assert not stale.exists() and other.exists() and live.exists()


# -- helpers: a synthetic log with some messages changed ---------------------------------


def _mutated(
    path: Path, mutate: Callable[[str, int, Any, int], tuple[Any, int]], **writer: Any
) -> Path:
    """:func:`replaylogs.messages` written as MCAP, each (topic, k-th, msg, t) through mutate."""
    store = ros2_typestore()
    with path.open("wb") as f:
        w = Writer(f, **writer)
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
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            "from replay.cli import entry; entry()",
            "run",
            str(fifo),
            "--model",
            "cv",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert proc.returncode == 2, proc.stderr
    assert "f.mcap" in proc.stderr and "not a regular file" in proc.stderr


def test_ctrl_c_while_the_command_loads_is_130(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """SIGINT during start-up (the command's imports) gave a traceback and -2."""
    from replay import cli

    def interrupted(name: str) -> Any:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli.importlib, "import_module", interrupted)
    assert cli.main(["run", "x.mcap"]) == 130
    assert "interrupted" in capsys.readouterr().err


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigterm_of_run_cleans_up_and_exits_143(tmp_path: Path) -> None:
    """SIGTERM of replay run ended it with -15 (no cleanup): it must remove its partial
    output as Ctrl-C does, take its prediction worker along and exit 143 (128 + 15)."""
    log = rl.write_mcap(tmp_path / "in.mcap", rl.LogSpec(duration_s=60.0, agents=8))
    out = tmp_path / "out.silm.mcap"
    cmd = [
        sys.executable,
        "-c",
        "from replay.cli import entry; entry()",
        "run",
        str(log),
        "-o",
        str(out),
        "--model",
        "cv",
        "--predict-worker",
        "process",
    ]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not list(tmp_path.glob(".*.tmp")):
            time.sleep(0.02)  # the run is writing its output
        assert list(tmp_path.glob(".*.tmp")), "the run never started writing"
        kids = _children(proc.pid)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err
    assert "Traceback" not in err and "terminated" in err
    assert not out.exists() and not list(tmp_path.glob(".*.tmp"))
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(k) for k in kids):
        time.sleep(0.05)
    assert not [k for k in kids if _alive(k)]


@pytest.mark.parametrize("kind", ["mcap", "bag"])
def test_an_unreadable_log_is_exit_2_naming_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], kind: str
) -> None:
    """EACCES on an .mcap or .bag: PermissionError traceback (emulated: tests may run as root)."""
    log = (
        rl.write_mcap(tmp_path / "in.mcap", SPEC)
        if kind == "mcap"
        else rl.write_ros1_bag(tmp_path / "in.bag", SPEC)
    )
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
def test_log_time_zero_with_real_stamps(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], record_copy: bool
) -> None:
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
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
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


def _bad_tf_nanosec(topic: str, k: int, msg: Any, t: int) -> tuple[Any, int]:
    """(found by bench/fuzz.py: the frame probe raised ValueError, a traceback)"""
    if topic == "/tf" and k % 10 == 4:
        msg.transforms[0].header.stamp.nanosec = 1_500_000_000
    return msg, t


@pytest.mark.parametrize(
    ("mutate", "says"),
    [
        (_nan_odometry, "8 ego poses had NaN or infinite values"),
        (_bad_tf_nanosec, "/tf: 8 messages could not be decoded"),
        (_bad_nanosec, "8 messages could not be decoded"),
        (_nan_size, "detections had NaN or infinite values"),
    ],
)
def test_input_the_run_could_not_use_is_a_warning(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], mutate: Any, says: str
) -> None:
    """NaN odometry, nanosec >= 1e9, NaN sizes in some messages: exit 0, no warning."""
    log = _mutated(tmp_path / "m.mcap", mutate)
    code, d, err = _run_json(capsys, str(log))
    assert code == 0, err
    assert d["agents_predicted"] > 0
    assert any(says in w for w in d["warnings"]), d["warnings"]
    assert all(v is None or math.isfinite(v) for v in d["metrics"]["overall"].values())


# -- item 15: the same input twice, an output as input --------------------------------------


def test_the_same_file_twice_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``replay run a.mcap ./a.mcap`` read every message twice (exit 0)."""
    log = rl.write_mcap(tmp_path / "in.mcap", SPEC)
    assert main(["run", str(log), str(tmp_path / "." / "in.mcap"), "--model", "cv"]) == 2
    assert "given twice" in capsys.readouterr().err
    assert not (tmp_path / "in.silm.mcap").exists()


def test_an_augmented_log_as_input_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """An output used as input got every /silm/ channel twice."""
    aug = _augmented(tmp_path)
    assert main(["run", str(aug), "-o", str(tmp_path / "again.mcap"), "--model", "cv"]) == 2
    err = capsys.readouterr().err
    assert "already an output of replay run" in err and "/silm/tracks" in err
    assert not (tmp_path / "again.mcap").exists()


# -- item 16: view of a damaged augmented log -------------------------------------------------


def test_view_of_a_truncated_augmented_log_names_the_damage(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    aug = _augmented(tmp_path)
    capsys.readouterr()
    data = aug.read_bytes()
    early = tmp_path / "early.silm.mcap"
    early.write_bytes(data[: len(data) // 4])  # before any /silm/ chunk
    assert main(["view", str(early), "--save", str(tmp_path / "a.rrd")]) == 2
    err = capsys.readouterr().err
    assert "truncated" in err and "0 entities" not in err and "tracked nothing" not in err
    assert err.count(str(early)) == 1  # "PATH: PATH:" once
    late = tmp_path / "late.silm.mcap"
    late.write_bytes(data[: len(data) * 97 // 100])  # the summary cut off
    assert main(["view", str(late), "--save", str(tmp_path / "b.rrd")]) == 0
    assert "warning" in (err := capsys.readouterr().err) and "truncated" in err


# -- item 17: score's resume key, a torn journal line -------------------------------------


def test_score_rescores_a_log_changed_in_the_middle(tmp_path: Path) -> None:
    """The cache key hashed the first and last MiB only: a changed middle was reused."""
    from replay.score.discovery import LogRef

    p = tmp_path / "big.mcap"
    p.write_bytes(bytes(3 << 20))
    ref = LogRef("big.mcap", (p,), "mcap", p.stat().st_size)
    before = ref.input_hash()
    with p.open("r+b") as f:
        f.seek(3 << 19)
        f.write(b"changed")
    st = p.stat()
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))  # an edit, a second later
    assert ref.input_hash() != before


def test_a_torn_journal_line_does_not_swallow_the_next_record(tmp_path: Path) -> None:
    """A torn last line (a run killed mid-write) took the next record with it."""
    from replay.score.jobs import LogResult
    from replay.score.results import Journal

    journal = Journal(tmp_path)
    journal.append(LogResult("a", (), "h", "cv", "c", "ok"))
    with journal.path.open("a") as f:
        f.write('{"name": "b", "sta')  # killed mid-write
    journal.append(LogResult("c", (), "h", "cv", "c", "ok"))
    loaded = Journal(tmp_path)
    assert [r.name for r in loaded.load()] == ["a", "c"] and loaded.torn_lines == 1


# -- clear errors ---------------------------------------------------------------------------


def test_an_empty_rosbag2_metadata_is_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """An empty metadata.yaml: "'NoneType' object is not subscriptable"."""
    bag = rl.write_rosbag2(tmp_path / "bag2", SPEC)
    (bag / "metadata.yaml").write_text("")
    assert main(["run", str(bag), "--model", "cv"]) == 2
    err = capsys.readouterr().err
    assert "metadata.yaml" in err and "not a rosbag2 metadata file" in err
    assert "NoneType" not in err


def test_library_texts_become_the_users_words() -> None:
    import struct

    from replay.sources.base import plain_error

    cases: list[tuple[BaseException, str]] = [
        (struct.error("unpack requires a buffer of 8 bytes"), "ends inside a record"),
        (OverflowError("cannot fit 'int' into an offset-sized integer"), "out of range"),
        (MemoryError(), "out of range"),
        (UnicodeDecodeError("utf-8", b"\xff", 0, 1, "invalid start byte"), "not UTF-8"),
    ]
    for err, says in cases:
        assert says in plain_error(err)


def test_a_class_code_no_class_has_draws_no_skeleton() -> None:
    """``np.int64(101) is not a valid AgentClass`` from a damaged keypoints message."""
    import numpy as np

    from replay.view.rerun_log import _skeleton_segments

    pts, per_row = _skeleton_segments(np.zeros((2, 9, 3)), np.array([101, 1]))
    assert per_row[0] == 0 and per_row[1] > 0 and len(pts) == 2 * per_row[1]


# -- item 3: killing replay score ----------------------------------------------------------


def _children(pid: int) -> set[int]:
    """Every process whose parent is ``pid`` (from /proc)."""
    out = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.add(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_killing_score_takes_its_workers_along(tmp_path: Path, sig: signal.Signals) -> None:
    """SIGKILL/SIGTERM of replay score left its pool worker and the resource tracker
    running (orphaned), and the worker's /tmp/replay-score-* directory behind."""
    archive = tmp_path / "archive"
    archive.mkdir()
    for i in range(3):
        rl.write_mcap(archive / f"log{i}.mcap", rl.LogSpec(duration_s=30.0, agents=6))
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp)}
    cmd = [
        sys.executable,
        "-c",
        "from replay.cli import entry; entry()",
        "score",
        str(archive),
        "-o",
        str(tmp_path / "out"),
        "--model",
        "cv",
        "--workers",
        "1",
        "--no-report",
    ]
    proc = subprocess.Popen(
        cmd, env=env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not list(tmp.glob("replay-score-*")):
            time.sleep(0.05)  # a worker is inside a job
        kids = _children(proc.pid)
        assert kids and list(tmp.glob("replay-score-*"))
        proc.send_signal(sig)
        proc.wait(timeout=30)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and any(_alive(k) for k in kids):
            time.sleep(0.1)
        assert not [k for k in kids if _alive(k)]
    finally:
        if proc.poll() is None:
            proc.kill()
    # a later run removes what a worker killed outright could not
    subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, timeout=300, check=False)
    assert not list(tmp.glob("replay-score-*"))


# -- items 8, 11: damaged chunks --------------------------------------------------------------


def _plain_log(path: Path) -> tuple[Path, list[Any]]:
    """An uncompressed log of small chunks and its chunk indexes."""
    from mcap.writer import CompressionType

    _mutated(
        path, lambda topic, k, msg, t: (msg, t), chunk_size=16_000, compression=CompressionType.NONE
    )
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and len(summary.chunk_indexes) > 4
    return path, sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)


@pytest.mark.parametrize("record_copy", [False, True])
@pytest.mark.parametrize("damage", ["crc", "size", "index"])
def test_a_damaged_chunk_is_named_and_never_copied(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], damage: str, record_copy: bool
) -> None:
    """A chunk failing its CRC was copied as it was (or laundered with a fresh CRC by
    --record-copy); a huge size field gave MemoryError / OverflowError, or an output the
    mcap library could not read."""
    log, chunks = _plain_log(tmp_path / "in.mcap")
    ci = chunks[len(chunks) // 2]
    data = bytearray(log.read_bytes())
    if damage == "crc":
        data[ci.chunk_start_offset + 49 + 200] ^= 0x55  # a byte of a message
    elif damage == "size":
        struct.pack_into("<Q", data, ci.chunk_start_offset + 25, 2**62)  # uncompressed size
    else:
        off = ci.chunk_start_offset + ci.chunk_length  # its first MessageIndex record
        struct.pack_into("<I", data, off + 11, 2**31)
    log.write_bytes(bytes(data))
    extra = ["--record-copy"] if record_copy else []
    code = main(["run", str(log), "--model", "cv", *extra])
    err = capsys.readouterr().err
    out = tmp_path / "in.silm.mcap"
    if code == 0:  # only where the damage lies outside what is read and copied
        assert damage in ("index", "size") and record_copy, err
        with out.open("rb") as f:
            list(make_reader(f, validate_crcs=True).iter_messages())
        return
    assert code == 2, err
    assert "Traceback" not in err and "in.mcap" in err
    assert ("CRC" in err) if damage == "crc" else ("range" in err or "damaged" in err)
    assert not out.exists()
    _no_temp_left(tmp_path)
