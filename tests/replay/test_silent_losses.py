"""Issue #16: every exit-0 run that could not use part of its input warns, naming what and
how much. Found by bench/fuzz.py (seed 19, family ``message``): a zeroed keypoints message
(stamp 0) left one detections frame without keypoints and was itself dropped, exit 0 and
no warning (the counts were in the JSON only, the dropped message nowhere)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import replaylogs as rl
from mcap.writer import Writer

from replay.cli import main
from replay.msgs import msgdef_text, ros2_typestore

SPEC = rl.LogSpec(duration_s=6.0, agents=3)
KP = "/perception/object_recognition/detection/keypoints"


Raw = Callable[[str, int, bytes, int], tuple[bytes, int]]


def _written(
    path: Path,
    change: Callable[[str, int, Any], int] = lambda t, n, m: 1,
    raw: Raw = lambda t, n, data, t_ns: (data, t_ns),
) -> Path:
    """The synthetic log, each (topic, k-th message, msg) through ``change`` → how many times
    to write it (0, 1, 2; it may edit the message), then its bytes and log time through
    ``raw``."""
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
            times = change(t, n, msg)
            data, log_ns = raw(t, n, bytes(store.serialize_cdr(msg, typ)), t_ns)
            for _ in range(times):
                w.add_message(ids[t], log_ns, data, log_ns)
        w.finish()
    return path


def _zeroed(path: Path, topic: str, k: int) -> Path:
    """The synthetic log with the ``k``-th message of ``topic`` zeroed (its bytes kept)."""
    return _written(
        path,
        raw=lambda t, n, data, t_ns: (bytes(len(data)) if t == topic and n == k else data, t_ns),
    )


def test_a_keypoints_message_that_matches_no_frame_is_a_warning(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = _zeroed(tmp_path / "in.mcap", KP, 20)
    code = main(["run", str(log), "-o", str(tmp_path / "o.mcap"), "--model", "cv", "--json"])
    assert code == 0
    warnings = json.loads(capsys.readouterr().out)["warnings"]
    assert (
        f"{KP}: 1 detection messages had no keypoints message of their stamp: tracked "
        "without keypoints" in warnings
    )
    assert (
        f"{KP}: 1 keypoints messages matched no detections message (by stamp): left out" in warnings
    )


def test_a_zeroed_ground_truth_message_is_a_warning(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """It decoded as an empty message stamped 0 and vanished from the scoring silently."""
    log = _zeroed(tmp_path / "in.mcap", "/ground_truth/objects", 20)
    code = main(["run", str(log), "-o", str(tmp_path / "o.mcap"), "--model", "cv", "--json"])
    assert code == 0
    warnings = json.loads(capsys.readouterr().out)["warnings"]
    assert (
        "/ground_truth/objects: 1 ground-truth messages stamped 0 (empty or zeroed): "
        "left out" in warnings
    )


def _gt_changed(path: Path) -> Path:
    """Ground truth: message 10 has an object at NaN and one at 1e300 m; message 20 twice."""

    def change(t: str, n: int, msg: Any) -> int:
        if t == rl.GT and n == 10:
            msg.objects[0].kinematics.pose_with_covariance.pose.position.x = float("nan")
            msg.objects[1].kinematics.pose_with_covariance.pose.position.y = 1e300
        return 2 if t == rl.GT and n == 20 else 1

    return _written(path, change)


def test_ground_truth_objects_and_messages_left_out_are_warnings(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A NaN or absurd ground-truth position and a repeated stamp were dropped silently (the
    absurd one scored: a minADE of 1e300 m, an OverflowError in the /silm/ writer)."""
    log = _gt_changed(tmp_path / "in.mcap")
    code = main(["run", str(log), "-o", str(tmp_path / "o.mcap"), "--model", "cv", "--json"])
    assert code == 0
    warnings = json.loads(capsys.readouterr().out)["warnings"]
    assert (
        f"{rl.GT}: 2 ground-truth objects without a finite, sane position: left out of "
        "scoring" in warnings
    )
    assert (
        f"{rl.GT}: 1 ground-truth messages repeated a stamp or came after the window "
        "had passed it: left out" in warnings
    )


def _warnings(capsys: pytest.CaptureFixture[str], log: Path, out: Path) -> list[str]:
    code = main(["run", str(log), "-o", str(out), "--model", "cv", "--json"])
    cap = capsys.readouterr()
    assert code == 0, cap.err
    return list(json.loads(cap.out)["warnings"])


def test_a_garbled_rotation_is_skipped_and_warned_not_used(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Found by bench/fuzz.py (seeds 31, 32, family ``message``): a garbled quaternion (norm
    1e299) in a detection, an odometry pose or a TF transform still decoded, was normalised
    or turned into a heading, and was used as a real rotation; a keypoint 1e21 m from its
    box went into SILM's input: exit 0, no warning."""

    def garble(topic: str, n: int, msg: Any) -> int:
        if topic == rl.DET and n == 12:
            msg.objects[0].kinematics.pose_with_covariance.pose.orientation.w = 5e299
        if topic == rl.DET and n == 13:  # all zero: "no orientation", kept as before
            q = msg.objects[0].kinematics.pose_with_covariance.pose.orientation
            q.x = q.y = q.z = q.w = 0.0
        if topic == rl.ODOM and n == 15:
            msg.pose.pose.orientation.z = 7.7e155
        if topic == "/tf" and n == 17:
            msg.transforms[0].transform.rotation.y = 3.0
        if topic == KP and n == 19:  # seed 32 case 73: a body point 1.9e21 m away
            msg.agents[0].points[3].x = 1.9e21
        return 1

    warnings = _warnings(capsys, _written(tmp_path / "in.mcap", garble), tmp_path / "o.mcap")
    text = "\n".join(warnings)
    assert (
        "1 of " in text
        and "detections had NaN or infinite values (or a quaternion that is no rotation): skipped"
        in text
    )
    assert (
        "1 ego poses had NaN or infinite values (or a quaternion that is no rotation): "
        "skipped" in warnings
    )
    assert (
        "1 detections had keypoints that were NaN or far outside their box: tracked "
        "without keypoints" in warnings
    )
    assert (
        "/tf_static, /tf: 1 transforms were unusable (NaN, no frame name, or a quaternion "
        "that is not a rotation): skipped" in warnings
    )


def test_an_unchanged_log_has_no_rotation_warnings(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The check is no false alarm on the generator's (normalised) rotations."""
    warnings = _warnings(capsys, _written(tmp_path / "in.mcap"), tmp_path / "o.mcap")
    assert warnings == []


def test_a_repeated_odometry_message_is_a_warning(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Found by bench/fuzz.py (seed 31): an odometry message written twice was skipped as a
    duplicate pose with nothing said (detection messages repeated were already warned)."""
    log = _written(tmp_path / "in.mcap", lambda t, n, m: 2 if t == rl.ODOM and n in (4, 9) else 1)
    warnings = _warnings(capsys, log, tmp_path / "o.mcap")
    assert "2 ego poses repeated the previous stamp: skipped" in warnings


def _log_time_zero(path: Path, topics: set[str], ks: set[int]) -> Path:
    """The synthetic log with the ``ks``-th messages of ``topics`` at log time 0."""
    return _written(
        path, raw=lambda t, n, data, t_ns: (data, 0 if t in topics and n in ks else t_ns)
    )


def test_messages_at_log_time_zero_are_used_in_stamp_order(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Found by bench/fuzz.py (seed 31): three odometry messages at log time 0 are read
    first, and every pose older than them was refused as out of order (18 of 60, with 17 of
    23 agents lost); the same for ground truth. Each is a late message, put in its place."""
    clean = _log_time_zero(tmp_path / "clean.mcap", set(), set())
    moved = _log_time_zero(tmp_path / "moved.mcap", {rl.ODOM, rl.GT}, {3, 10, 20})
    runs = []
    for log in (clean, moved):
        assert (
            main(
                [
                    "run",
                    str(log),
                    "-o",
                    str(tmp_path / f"{log.stem}.o.mcap"),
                    "--model",
                    "cv",
                    "--json",
                ]
            )
            == 0
        )
        runs.append(json.loads(capsys.readouterr().out))
    assert runs[1]["warnings"] == []
    assert runs[1]["agents_predicted"] == runs[0]["agents_predicted"] > 0
    assert runs[1]["metrics"] == runs[0]["metrics"]
