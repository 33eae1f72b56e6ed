"""The CLI at its edges: time windows outside the log, strict JSON, pipes, nothing to view,
and why scoring found nothing to score (issue #15, item 6)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import replaylogs as rl
from mcap.writer import Writer

from replay.cli import EXIT_BROKEN_PIPE, main
from replay.encode.builder import Builder
from replay.msgs import msgdef_text, ros2_typestore
from replay.pipeline.config import RunConfig
from replay.pipeline.summary import RunSummary
from replay.score.results import summary, write_summary

SPEC = rl.LogSpec(duration_s=4.0, agents=3)  # predictions, but no future fully observed
ROOT = Path(__file__).resolve().parents[2]


def _strict(text: str) -> Any:
    """JSON as a strict parser reads it: NaN / Infinity are errors."""

    def bad(name: str) -> None:
        raise AssertionError(f"{name} in JSON output")

    return json.loads(text, parse_constant=bad)


# -- 6a: --start / --end ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("window", "says"),
    [
        (["--start", "10", "--end", "5"], "must be after --start"),
        (["--start", "100"], "after its end"),
        (["--start", "1", "--end", "1"], "must be after --start"),
        (["--start", "-1"], ">= 0"),
    ],
)
def test_window_outside_the_log_is_exit_2_with_no_output(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], window: list[str], says: str
) -> None:
    log = rl.write_mcap(tmp_path / "log.mcap", SPEC)
    out = tmp_path / "out.mcap"
    assert main(["run", str(log), "--model", "cv", "-o", str(out), *window]) == 2
    assert says in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.glob(".*.tmp"))


def test_absolute_end_before_the_log_is_refused(tmp_path: Path) -> None:
    log = rl.write_mcap(tmp_path / "log.mcap", SPEC)
    start_s = rl.T0_NS / 1e9
    cfg = RunConfig(inputs=(log,), end_s=start_s - 5.0)
    with pytest.raises(Exception, match="before its first message"):
        cfg.check_window((rl.T0_NS, rl.T0_NS + 3_900_000_000), str(log))
    RunConfig(inputs=(log,), start_s=1.0, end_s=3.0).check_window(
        (rl.T0_NS, rl.T0_NS + 3_900_000_000), str(log)
    )


# -- 6b: strict JSON ----------------------------------------------------------------------


def test_run_json_is_strict_when_nothing_was_scored(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = rl.write_mcap(tmp_path / "log.mcap", SPEC)
    assert main(["run", str(log), "--model", "cv", "--json", "--no-hash"]) == 0
    d = _strict(capsys.readouterr().out)
    assert d["agents_predicted"] > 0 and d["agents_scored"] == 0
    assert d["metrics"]["overall"]["min_fde_m"] is None


def test_info_json_and_summary_json_are_strict(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    empty = ROOT / "fixtures" / "empty.mcap"
    assert main(["info", str(empty), "--json"]) == 0
    _strict(capsys.readouterr().out)
    path = write_summary(summary([], wall_s=math.nan, totals_note=math.inf), tmp_path)
    d = _strict(path.read_text())
    assert d["wall_s"] is None and d["totals"]["all"]["min_fde_m"] is None


# -- 6c: info piped, closed pipes ---------------------------------------------------------

LONG_TOPIC = "/perception/object_recognition/detection/centerpoint/validation/objects_raw"


def _long_topic_log(path: Path) -> Path:
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        typ = "std_msgs/msg/String"
        sid = w.register_schema(typ, "ros2msg", msgdef_text(typ, 2).encode())
        cid = w.register_channel(LONG_TOPIC + "/and/some/more/segments", "cdr", sid)
        store = ros2_typestore()
        msg = Builder(store).new(typ, data="x")
        w.add_message(cid, rl.T0_NS, bytes(store.serialize_cdr(msg, typ)), rl.T0_NS)
        w.finish()
    return path


def test_info_piped_prints_whole_topic_names(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = _long_topic_log(tmp_path / "long.mcap")
    assert main(["info", str(log)]) == 0  # captured: stdout is no terminal
    assert LONG_TOPIC + "/and/some/more/segments" in capsys.readouterr().out


@pytest.mark.parametrize("args", [["--json"], []])
def test_closed_stdout_exits_141_quietly(args: list[str]) -> None:
    log = ROOT / "fixtures" / "intersection.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-c", "from replay.cli import entry; entry()", "info", str(log), *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # the reader goes away before the first line (as `| head -0`)
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == EXIT_BROKEN_PIPE
    assert "Traceback" not in err and "BrokenPipeError" not in err


# -- 6d: view with no agent ---------------------------------------------------------------

TRACKS = "autoware_perception_msgs/msg/TrackedObjects"


def _silm_log(path: Path, payloads: list[bytes | None]) -> Path:
    """An MCAP with a ``/silm/tracks`` channel: each payload as is, None = an empty message."""
    store = ros2_typestore()
    b = Builder(store)
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        sid = w.register_schema(TRACKS, "ros2msg", msgdef_text(TRACKS, 2).encode())
        cid = w.register_channel("/silm/tracks", "cdr", sid)
        for k, data in enumerate(payloads):
            t_ns = rl.T0_NS + k * 100_000_000
            if data is None:
                stamp = b.new(
                    "builtin_interfaces/msg/Time", sec=t_ns // 10**9, nanosec=t_ns % 10**9
                )
                msg = b.new(
                    TRACKS,
                    header=b.new("std_msgs/msg/Header", stamp=stamp, frame_id="map"),
                    objects=[],
                )
                data = bytes(store.serialize_cdr(msg, TRACKS))
            w.add_message(cid, t_ns, data, t_ns)
        w.finish()
    return path


@pytest.mark.parametrize(
    ("payloads", "says"),
    [
        ([], "are empty"),
        ([b"\x00\x01garbage"] * 3, "could be decoded"),
        ([None] * 3, "hold no agent"),
    ],
)
def test_view_without_agents_says_why_and_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], payloads: list[bytes | None], says: str
) -> None:
    log = _silm_log(tmp_path / "aug.mcap", payloads)
    assert main(["view", str(log), "--save", str(tmp_path / "v.rrd")]) == 2
    err = capsys.readouterr().err
    assert says in err and "0 entities" not in err
    assert not (tmp_path / "v.rrd").exists()


def test_view_of_a_raw_log_suggests_predict(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = rl.write_mcap(tmp_path / "raw.mcap", SPEC)  # ego and ground truth, no /silm/
    assert main(["view", str(log), "--save", str(tmp_path / "v.rrd")]) == 2
    err = capsys.readouterr().err
    assert "no /silm/ channels" in err and "--predict" in err


# -- 6e: why scoring had nothing to score -------------------------------------------------


def test_score_names_why_nothing_was_predicted(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The run summary's counts (as of a ROS 1 KITTI bag before TF placement) become the error."""
    from replay.pipeline import run as run_module
    from replay.score.adapter import ScoreJobError, run_pipeline
    from replay.score.discovery import LogRef
    from replay.score.jobs import LogJob, ScoreConfig

    tracker = {
        "frames": 154,
        "detections": 0,
        "unknown_frame_detections": 711,
        "wrong_frame_poses": 154,
        "tracks_confirmed": 0,
    }
    made = RunSummary(
        inputs=["k.bag"],
        output="o.mcap",
        roles={"detections": "/detections (vision_msgs)", "ego": "/tf (tf2_msgs/msg/TFMessage)"},
        role_notes=[],
        warnings=[],
        log_duration_s=15.4,
        messages_in=309,
        messages_out=309,
        decode_failures={},
        first_failure={},
        scenes=0,
        empty_scenes=27,
        batches=0,
        agents_predicted=0,
        agents_scored=0,
        scoring="tracks",
        metrics={},
        model={},
        tracker=tracker,
        peak_buffered=0,
    )
    monkeypatch.setattr(run_module, "run", lambda cfg: made)
    job = LogJob(
        LogRef("k.bag", (tmp_path / "k.bag",), "ros1", 0), "h", ScoreConfig(model="cv"), "c"
    )
    with pytest.raises(ScoreJobError) as err:
        run_pipeline(job, tmp_path / "out.mcap")
    text = str(err.value)
    assert "711 of 711 detections in a frame neither map nor" in text
    assert "154 ego poses in the wrong frame" in text
