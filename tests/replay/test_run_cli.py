"""``replay run`` through the CLI: exit codes, --json, bad input, no output left behind."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import replaylogs as rl
from mcap.writer import Writer

from replay.cli import main
from replay.msgs import msgdef_text, ros2_typestore
from replay.pipeline.worker import fork_available

SPEC = rl.LogSpec(duration_s=8.0, agents=3)


def _no_output_left(d: Path) -> None:
    assert not list(d.glob("*.silm.mcap"))
    assert not list(d.glob(".*.tmp"))


def _json(capsys: pytest.CaptureFixture[str]) -> dict:
    return json.loads(capsys.readouterr().out)


def _write(path: Path, keep: set[str], corrupt_every: int = 0) -> Path:
    """A synthetic MCAP with only the ``keep`` topics; every n-th detection garbled if asked."""
    store = ros2_typestore()
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        ids: dict[str, int] = {}
        n = 0
        for topic, typ, t_ns, msg in rl.messages(SPEC):
            if topic not in keep:
                continue
            if topic not in ids:
                sid = w.register_schema(typ, "ros2msg", msgdef_text(typ, 2).encode())
                ids[topic] = w.register_channel(topic, "cdr", sid)
            data = bytes(store.serialize_cdr(msg, typ))
            if topic == rl.DET and corrupt_every:
                n += 1
                if n % corrupt_every == 0:
                    data = data[:12]
            w.add_message(ids[topic], t_ns, data, t_ns)
        w.finish()
    return path


def test_run_json_and_force(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = rl.write_mcap(tmp_path / "log.mcap", SPEC)
    assert main(["run", str(log), "--model", "cv", "--json"]) == 0
    d = _json(capsys)
    assert d["output"] == str(tmp_path / "log.silm.mcap") and d["scenes"] > 0
    assert d["realtime_factor"] > 0 and d["messages_per_s"] > 0
    mtime = (tmp_path / "log.silm.mcap").stat().st_mtime_ns
    assert main(["run", str(log), "--model", "cv"]) == 2  # exists
    assert "exists" in capsys.readouterr().err
    assert (tmp_path / "log.silm.mcap").stat().st_mtime_ns == mtime
    assert main(["run", str(log), "--model", "cv", "--force", "-o", str(tmp_path / "x.mcap")]) == 0
    assert (tmp_path / "x.mcap").exists()


def test_not_a_log_and_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    junk = tmp_path / "not_a_log.mcap"
    junk.write_text("plain text\n")
    assert main(["run", str(junk), "--model", "cv"]) == 2
    err = capsys.readouterr().err
    assert "not_a_log.mcap" in err and "unknown log format" in err
    assert main(["run", str(tmp_path / "nope.mcap"), "--model", "cv"]) == 2
    assert "no such file" in capsys.readouterr().err
    _no_output_left(tmp_path)


def test_truncated_log_runs_with_a_warning(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    full = rl.write_mcap(tmp_path / "full.mcap", SPEC, chunk_size=8192)
    cut = tmp_path / "truncated.mcap"
    data = full.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.7)])
    assert main(["run", str(cut), "--model", "cv", "--json"]) == 0
    d = _json(capsys)
    assert any("truncated" in w for w in d["warnings"])
    assert 0 < d["messages_in"] < 6 * 80 + 1
    assert (tmp_path / "truncated.silm.mcap").exists()


@pytest.mark.parametrize(
    ("keep", "needle"),
    [({"/chatter", rl.ODOM}, "no detections"), ({rl.DET, "/chatter"}, "no ego pose")],
)
def test_missing_roles_exit_2_listing_topics(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], keep: set[str], needle: str
) -> None:
    log = _write(tmp_path / "partial.mcap", keep)
    assert main(["run", str(log), "--model", "cv"]) == 2
    err = capsys.readouterr().err
    assert needle in err and "partial.mcap" in err and "/chatter" in err
    _no_output_left(tmp_path)


def test_unknown_topic_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = rl.write_mcap(tmp_path / "log.mcap", SPEC)
    assert main(["run", str(log), "--model", "cv", "--detections-topic", "/nope"]) == 2
    err = capsys.readouterr().err
    assert "/nope" in err and "/chatter" in err and rl.DET in err
    _no_output_left(tmp_path)


def test_unknown_class_id_exit_2_no_output(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = rl.write_ros1_bag(tmp_path / "log.bag", SPEC)
    assert main(["run", str(bag), "--model", "cv"]) == 2
    assert "class id 1 is not mapped" in capsys.readouterr().err
    _no_output_left(tmp_path)
    assert main(["run", str(bag), "--model", "cv", "--class-map", "1=car,2=pedestrian"]) == 2
    assert "integer class id 3" in capsys.readouterr().err
    _no_output_left(tmp_path)
    assert main(["run", str(bag), "--model", "cv", "--class-map", "1=car,2=dragon"]) == 2
    assert "unknown class" in capsys.readouterr().err
    assert (
        main(
            [
                "run",
                str(bag),
                "--model",
                "cv",
                "--class-map",
                "1=car,2=pedestrian,3=cyclist",
                "--json",
            ]
        )
        == 0
    )
    assert _json(capsys)["agents_scored"] > 0


def test_decode_failures_counted_not_fatal(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    keep = {rl.DET, rl.ODOM, rl.GT, "/chatter"}
    log = _write(tmp_path / "bad_msgs.mcap", keep, corrupt_every=10)
    assert main(["run", str(log), "--model", "cv", "--json"]) == 0
    d = _json(capsys)
    assert d["decode_failures"] == {rl.DET: 8}
    assert rl.DET in d["first_failure"]
    assert d["scenes"] > 0


def test_missing_checkpoint_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = rl.write_mcap(tmp_path / "log.mcap", SPEC)
    assert main(["run", str(log), "--checkpoint", str(tmp_path / "none.pt")]) == 2
    assert "none.pt" in capsys.readouterr().err
    _no_output_left(tmp_path)


def test_bad_usage_values(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = rl.write_mcap(tmp_path / "log.mcap", SPEC)
    assert main(["run", str(log), "--model", "cv", "--rate", "0"]) == 2
    assert "rate_hz" in capsys.readouterr().err
    assert main(["run", str(log), "--model", "cv", "--class-map", "car"]) == 2
    assert "--class-map" in capsys.readouterr().err


def test_corrupt_chunk_mid_file_exit_2_no_output(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = rl.write_mcap(tmp_path / "corrupt.mcap", SPEC, chunk_size=8192)
    data = bytearray(log.read_bytes())
    for i in range(len(data) // 3, len(data) // 3 + 200):
        data[i] ^= 0x5A
    log.write_bytes(bytes(data))
    assert main(["run", str(log), "--model", "cv"]) == 2
    err = capsys.readouterr().err
    assert "corrupt.mcap" in err and "could not read" in err
    _no_output_left(tmp_path)


def test_missing_output_directory_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = rl.write_mcap(tmp_path / "log.mcap", SPEC)
    out = tmp_path / "no" / "such" / "dir" / "out.mcap"
    assert main(["run", str(log), "--model", "cv", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "output directory" in err and str(out.parent) in err
    _no_output_left(tmp_path)


def _file_order_log_times(path: Path) -> list[int]:
    from mcap.reader import make_reader

    with path.open("rb") as f:
        return [m.log_time for _, _, m in make_reader(f).iter_messages(log_time_order=False)]


def test_record_copy_writes_the_file_in_log_time_order(tmp_path: Path) -> None:
    """The chunk copy interleaves /silm/ chunks that overlap the input's; --record-copy does not."""
    fixture = Path(__file__).resolve().parents[2] / "fixtures" / "intersection.mcap"
    chunked, records = tmp_path / "chunked.mcap", tmp_path / "records.mcap"
    assert main(["run", str(fixture), "--model", "cv", "-o", str(chunked)]) == 0
    assert main(["run", str(fixture), "--model", "cv", "-o", str(records), "--record-copy"]) == 0
    in_chunks, in_records = _file_order_log_times(chunked), _file_order_log_times(records)
    assert sorted(in_chunks) == in_records  # the same messages
    assert in_chunks != in_records  # the chunk copy's file order is not log-time order


def test_predict_worker_flag(tmp_path: Path) -> None:
    """--predict-worker reaches the run (recorded in its metadata); the output is the same."""
    from mcap.reader import make_reader

    fixture = Path(__file__).resolve().parents[2] / "fixtures" / "intersection.mcap"
    outs = {}
    for worker in ("process", "thread"):
        out = tmp_path / f"{worker}.mcap"
        assert (
            main(
                [
                    "run",
                    str(fixture),
                    "-o",
                    str(out),
                    "--no-progress",
                    "--no-hash",
                    "--predict-worker",
                    worker,
                ]
            )
            == 0
        )
        with out.open("rb") as f:
            reader = make_reader(f)
            (meta,) = [m for m in reader.iter_metadata() if m.name == "silm_replay_run"]
            assert json.loads(meta.metadata["config"])["predict_worker"] == worker
        outs[worker] = _silm_messages(out)
    assert outs["process"] == outs["thread"] and outs["process"]
    with pytest.raises(SystemExit):
        main(["run", str(fixture), "--predict-worker", "gpu"])


def _silm_messages(path: Path) -> list[tuple[str, int, bytes]]:
    from mcap.reader import make_reader

    with path.open("rb") as f:
        return [
            (c.topic, m.log_time, m.data)
            for _, c, m in make_reader(f).iter_messages()
            if c.topic.startswith("/silm/")
        ]


@pytest.mark.skipif(not fork_available(), reason="the worker process needs fork")
def test_the_run_loads_torch_only_in_its_worker_process(tmp_path: Path) -> None:
    """With the forked worker the replaying process never imports torch (the worker does,
    while the log is read): a fresh interpreter, as a user's ``replay run`` is."""
    fixture = Path(__file__).resolve().parents[2] / "fixtures" / "intersection.mcap"
    code = (
        "import sys; from pathlib import Path\n"
        "from replay.pipeline.config import RunConfig\n"
        "from replay.pipeline.run import run\n"
        f"s = run(RunConfig(inputs=(Path({str(fixture)!r}),), "
        f"output=Path({str(tmp_path / 'o.mcap')!r}), hash_input=False))\n"
        "print('torch' in sys.modules, s.agents_predicted)\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=300
    )
    assert res.returncode == 0, res.stderr[-2000:]
    imported, predicted = res.stdout.split()
    assert imported == "False" and int(predicted) > 0


def test_the_progress_bar_starts_no_thread_before_the_run_forks(tmp_path: Path) -> None:
    """The run forks its prediction worker: the bar is refreshed from the run's callback."""
    import threading

    from replay.commands.run import _run_with_bar
    from replay.pipeline.config import RunConfig

    seen: list[int] = []

    def fake_run(cfg: RunConfig, progress: Any) -> str:
        seen.append(threading.active_count())
        progress(5, 10, 100)
        progress(10, 10, 200)
        return "done"

    before = threading.active_count()
    assert _run_with_bar(RunConfig(inputs=(tmp_path,)), fake_run) == "done"
    assert seen == [before]
