"""Issue #16: every exit-0 run that could not use part of its input warns, naming what and
how much. Found by bench/fuzz.py (seed 19, family ``message``): a zeroed keypoints message
(stamp 0) left one detections frame without keypoints and was itself dropped, exit 0 and
no warning (the counts were in the JSON only, the dropped message nowhere)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import replaylogs as rl
from mcap.writer import Writer

from replay.cli import main
from replay.msgs import msgdef_text, ros2_typestore

SPEC = rl.LogSpec(duration_s=6.0, agents=3)
KP = "/perception/object_recognition/detection/keypoints"


def _zeroed(path: Path, topic: str, k: int) -> Path:
    """The synthetic log with the ``k``-th message of ``topic`` zeroed (its bytes kept)."""
    store = ros2_typestore()
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        ids: dict[str, int] = {}
        seen: dict[str, int] = {}
        for t, typ, t_ns, msg in rl.messages(SPEC):
            if t not in ids:
                sid = w.register_schema(typ, "ros2msg", msgdef_text(typ, 2).encode())
                ids[t] = w.register_channel(t, "cdr", sid)
            data = bytes(store.serialize_cdr(msg, typ))
            n = seen[t] = seen.get(t, -1) + 1
            if t == topic and n == k:
                data = bytes(len(data))
            w.add_message(ids[t], t_ns, data, t_ns)
        w.finish()
    return path


def test_a_keypoints_message_that_matches_no_frame_is_a_warning(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    log = _zeroed(tmp_path / "in.mcap", KP, 20)
    code = main(["run", str(log), "-o", str(tmp_path / "o.mcap"), "--model", "cv", "--json"])
    assert code == 0
    warnings = json.loads(capsys.readouterr().out)["warnings"]
    assert f"{KP}: 1 detection messages had no keypoints message of their stamp: tracked " \
        "without keypoints" in warnings  # fmt: skip
    assert f"{KP}: 1 keypoints messages matched no detections message (by stamp): left out" \
        in warnings  # fmt: skip


def test_a_zeroed_ground_truth_message_is_a_warning(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    """It decoded as an empty message stamped 0 and vanished from the scoring silently."""
    log = _zeroed(tmp_path / "in.mcap", "/ground_truth/objects", 20)
    code = main(["run", str(log), "-o", str(tmp_path / "o.mcap"), "--model", "cv", "--json"])
    assert code == 0
    warnings = json.loads(capsys.readouterr().out)["warnings"]
    assert "/ground_truth/objects: 1 ground-truth messages stamped 0 (empty or zeroed): " \
        "left out" in warnings  # fmt: skip


def _gt_changed(path: Path) -> Path:
    """Ground truth: message 10 has an object at NaN and one at 1e300 m; message 20 twice."""
    store = ros2_typestore()
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        ids: dict[str, int] = {}
        seen: dict[str, int] = {}
        for t, typ, t_ns, msg in rl.messages(SPEC):
            if t not in ids:
                sid = w.register_schema(typ, "ros2msg", msgdef_text(typ, 2).encode())
                ids[t] = w.register_channel(t, "cdr", sid)
            n = seen[t] = seen.get(t, -1) + 1
            if t == rl.GT and n == 10:
                msg.objects[0].kinematics.pose_with_covariance.pose.position.x = float("nan")
                msg.objects[1].kinematics.pose_with_covariance.pose.position.y = 1e300
            data = bytes(store.serialize_cdr(msg, typ))
            for _ in range(2 if t == rl.GT and n == 20 else 1):
                w.add_message(ids[t], t_ns, data, t_ns)
        w.finish()
    return path


def test_ground_truth_objects_and_messages_left_out_are_warnings(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    """A NaN or absurd ground-truth position and a repeated stamp were dropped silently (the
    absurd one scored: a minADE of 1e300 m, an OverflowError in the /silm/ writer)."""
    log = _gt_changed(tmp_path / "in.mcap")
    code = main(["run", str(log), "-o", str(tmp_path / "o.mcap"), "--model", "cv", "--json"])
    assert code == 0
    warnings = json.loads(capsys.readouterr().out)["warnings"]
    assert f"{rl.GT}: 2 ground-truth objects without a finite, sane position: left out of " \
        "scoring" in warnings  # fmt: skip
    assert f"{rl.GT}: 1 ground-truth messages stamped at or before the one before them: " \
        "left out" in warnings  # fmt: skip
