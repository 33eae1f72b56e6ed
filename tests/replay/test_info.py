"""``replay info``: topics, types, counts, duration, roles."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import replaylogs as rl

from replay.cli import main
from replay.commands.info import log_info


def test_info_lists_topics_counts_duration_and_roles(tmp_path: Path) -> None:
    log = rl.write_mcap(tmp_path / "log.mcap", rl.LogSpec(duration_s=3.0, agents=2))
    info = log_info([log])
    assert info["format"] == "mcap" and info["profile"] == "ros2"
    assert info["duration_s"] == pytest.approx(2.9, abs=0.01)
    counts = {t["topic"]: t["count"] for t in info["topics"]}
    assert counts[rl.DET] == 30 and counts["/tf_static"] == 1
    assert info["roles"]["detections"].startswith(rl.DET)
    assert info["roles"]["ground_truth"].startswith(rl.GT)
    assert info["run_problem"] is None


def test_info_cli_json_and_problem(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = rl.write_ros1_bag(tmp_path / "log.bag", rl.LogSpec(duration_s=2.0, agents=1))
    assert main(["info", str(bag), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["format"] == "ros1" and d["roles"]["ego"].startswith("/odom")
    assert main(["info", str(bag)]) == 0
    assert "/detections" in capsys.readouterr().out
    assert main(["info", str(bag), "--ego-topic", "/missing"]) == 2
    assert "/missing" in capsys.readouterr().err
    junk = tmp_path / "x.mcap"
    junk.write_bytes(b"nope")
    assert main(["info", str(junk)]) == 2


def test_info_reports_what_run_would_miss(tmp_path: Path) -> None:
    from rosbags.rosbag2 import Writer

    empty = tmp_path / "empty_ros2"
    with Writer(empty, version=8):
        pass
    info = log_info([empty])
    assert info["topics"] == [] and "no detections" in info["run_problem"]
