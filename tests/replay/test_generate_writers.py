"""Writers of generated scenarios: write -> read (rosbags, mcap) -> equal to the scenario."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from replay.cli import main as cli
from replay.generate.messages import agent_uuid
from replay.generate.messages_ros1 import ROS1_CLASS_MAP
from replay.generate.perception import pointcloud
from replay.generate.scenario import Scenario, ScenarioConfig, generate
from replay.generate.writers import (
    GT_TOPIC,
    MCAP_LIBRARY,
    export_npz,
    write_mcap,
    write_ros1_bag,
    write_rosbag2,
)
from tracking.types import CLASS_TO_AUTOWARE, AgentClass, parse_class_map

CFG = ScenarioConfig(duration_s=3.0, agents=8, seed=5)


@pytest.fixture(scope="module")
def sc() -> Scenario:
    return generate(CFG)


def _read(path: Path) -> dict[str, list[Any]]:
    out: dict[str, list[Any]] = {}
    with AnyReader([path]) as reader:
        for conn, t_ns, raw in reader.messages():
            msg: Any = reader.deserialize(raw, conn.msgtype)
            if hasattr(msg, "header"):
                assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == t_ns
            out.setdefault(conn.topic, []).append(msg)
    return out


def _yaw(q: Any) -> float:
    return 2 * math.atan2(q.z, q.w)


@pytest.mark.parametrize("fmt", ["mcap", "rosbag2"])
def test_ros2_detections_round_trip(sc: Scenario, tmp_path: Path, fmt: str) -> None:
    path = tmp_path / ("log.mcap" if fmt == "mcap" else "log")
    report = write_mcap(sc, path) if fmt == "mcap" else write_rosbag2(sc, path)
    topics = _read(path)
    assert {t: len(v) for t, v in topics.items()} == report.counts
    dets = topics["/perception/object_recognition/detection/objects"]
    kps = topics["/perception/object_recognition/detection/keypoints"]
    for p, msg, kp in zip(sc.perception(), dets, kps, strict=True):
        assert msg.header.frame_id == "base_link" and len(msg.objects) == len(p.frame.detections)
        for det, obj, agent in zip(p.frame.detections, msg.objects, kp.agents, strict=True):
            pose = obj.kinematics.pose_with_covariance.pose
            assert (pose.position.x, pose.position.y) == (det.x_m, det.y_m)
            assert _yaw(pose.orientation) == pytest.approx(det.yaw_rad, abs=1e-9)
            assert obj.shape.dimensions.x == det.length_m
            label = obj.classification[0].label
            assert label == CLASS_TO_AUTOWARE[det.agent_class] or (
                det.agent_class == AgentClass.VEHICLE and label == 2
            )  # trucks
            assert det.keypoints is not None
            assert np.array_equal([[q.x, q.y, q.z] for q in agent.points], det.keypoints.xyz_m)
            assert agent.category == int(det.agent_class)


def test_ground_truth_channel_is_the_scenario(sc: Scenario, tmp_path: Path) -> None:
    write_mcap(sc, tmp_path / "log.mcap")
    gts = _read(tmp_path / "log.mcap")[GT_TOPIC]
    assert len(gts) == sc.steps
    for step, msg in enumerate(gts):
        assert msg.header.frame_id == "map"
        slots = np.flatnonzero(sc.valid[:, step])
        assert len(msg.objects) == len(slots)
        for slot, obj in zip(slots, msg.objects, strict=True):
            agent = int(sc.slot_agent[slot, step])
            assert bytes(obj.object_id.uuid) == bytes(agent_uuid(agent))
            assert int.from_bytes(bytes(obj.object_id.uuid)[8:], "big") == agent
            pose = obj.kinematics.pose_with_covariance.pose
            assert (pose.position.x, pose.position.y) == tuple(sc.xy_m[slot, step])
            assert obj.kinematics.twist_with_covariance.twist.linear.x == sc.speed_mps[slot, step]


def test_odometry_and_tf_agree(sc: Scenario, tmp_path: Path) -> None:
    write_mcap(sc, tmp_path / "log.mcap")
    topics = _read(tmp_path / "log.mcap")
    assert len(topics["/tf_static"]) == 1
    static = topics["/tf_static"][0].transforms[0]
    assert (static.header.frame_id, static.child_frame_id) == ("base_link", "lidar")
    for step, (odom, tf) in enumerate(
        zip(topics["/localization/kinematic_state"], topics["/tf"], strict=True)
    ):
        t = tf.transforms[0]
        assert (t.header.frame_id, t.child_frame_id) == ("map", "base_link")
        assert (odom.header.frame_id, odom.child_frame_id) == ("map", "base_link")
        assert t.transform.translation.x == odom.pose.pose.position.x == sc.ego_xy_m[step, 0]
        assert _yaw(t.transform.rotation) == pytest.approx(sc.ego_yaw_rad[step], abs=1e-9)


def test_vision_flavour_uses_string_class_ids(sc: Scenario, tmp_path: Path) -> None:
    write_mcap(sc, tmp_path / "v.mcap", flavour="vision")
    topics = _read(tmp_path / "v.mcap")
    arrays = topics["/detections"]
    assert all(kp.detections_topic == "/detections" for kp in topics["/keypoints"])
    ids = {d.results[0].hypothesis.class_id for a in arrays for d in a.detections}
    assert ids <= {"car", "truck", "pedestrian", "cyclist"} and "pedestrian" in ids
    assert all(d.id == "" for a in arrays for d in a.detections)  # no track ids


def test_ros1_bag_round_trip(sc: Scenario, tmp_path: Path) -> None:
    write_ros1_bag(sc, tmp_path / "log.bag")
    topics = _read(tmp_path / "log.bag")
    class_map = parse_class_map(ROS1_CLASS_MAP)
    for p, msg, kp in zip(
        sc.perception(), topics["/detections"], topics["/keypoints"], strict=True
    ):
        assert [class_map[d.results[0].id] for d in msg.detections] == [
            d.agent_class for d in p.frame.detections
        ]
        assert [d.bbox.center.position.x for d in msg.detections] == [
            d.x_m for d in p.frame.detections
        ]
        assert len(kp.agents) == len(msg.detections)
    for step, msg in enumerate(topics[GT_TOPIC]):
        ids = sorted(d.header.seq for d in msg.detections)
        assert ids == sorted(int(a) for a in sc.slot_agent[sc.valid[:, step], step])
        assert all(d.header.frame_id == "map" for d in msg.detections)
    assert topics["/odom"][0].child_frame_id == "base_link"


def test_pointcloud_channel(tmp_path: Path) -> None:
    cfg = ScenarioConfig(duration_s=0.5, agents=6, seed=2, pointcloud=True, pointcloud_points=2000)
    sc = generate(cfg)
    write_mcap(sc, tmp_path / "pc.mcap")
    with (tmp_path / "pc.mcap").open("rb") as f:
        clouds = [
            m
            for _, ch, _, m in make_reader(
                f, decoder_factories=[DecoderFactory()]
            ).iter_decoded_messages(topics=["/sensing/lidar/points"])
        ]
    assert len(clouds) == sc.steps
    cloud = clouds[2]
    assert (cloud.width, cloud.height, cloud.point_step, cloud.header.frame_id) == (
        2000,
        1,
        16,
        "lidar",
    )
    assert [f.name for f in cloud.fields] == ["x", "y", "z", "intensity"]
    assert all(f.datatype == 7 for f in cloud.fields)  # FLOAT32
    pts = np.frombuffer(bytes(cloud.data), dtype=np.float32).reshape(-1, 4)
    assert np.array_equal(pts, pointcloud(sc, 2))
    assert np.hypot(pts[:, 0], pts[:, 1]).max() < cfg.sensor_range_m + 10


def test_mcap_is_deterministic_without_wall_clock(sc: Scenario, tmp_path: Path) -> None:
    write_mcap(sc, tmp_path / "a.mcap")
    write_mcap(generate(CFG), tmp_path / "b.mcap")
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()
    with (tmp_path / "a.mcap").open("rb") as f:
        reader = make_reader(f)
        assert reader.get_header().library == MCAP_LIBRARY
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_start_time == CFG.start_time_ns


def test_export_npz(sc: Scenario, tmp_path: Path) -> None:
    data = np.load(export_npz(sc, tmp_path / "gt.npz"))
    n_a, n_s = len(sc.agents), sc.steps
    assert data["xy_m"].shape == (n_a, n_s, 2) and data["keypoints_xyz_m"].shape == (n_a, n_s, 9, 3)
    assert data["keypoints_conf"].shape == (n_a, n_s, 9) and data["size_m"].shape == (n_a, 3)
    assert data["ego_xy_m"].shape == (n_s, 2) and np.array_equal(data["t_ns"], sc.t_ns)
    for j, agent in enumerate(data["agent_id"]):
        slot, steps = np.nonzero(sc.slot_agent == agent)
        assert np.array_equal(np.flatnonzero(data["valid"][j]), steps)
        assert np.array_equal(data["xy_m"][j, steps], sc.xy_m[slot, steps])
        assert data["agent_class"][j] == int(sc.agents[int(agent)].agent_class)


def test_cli_writes_atomically_and_refuses_overwrite(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "gen" / "x.mcap"
    args = [str(out), "--duration-s", "1", "--agents", "4", "--seed", "1"]
    assert cli(["generate", *args]) == 0
    printed = capsys.readouterr().out
    assert f"wrote {out}" in printed and "1 s at 10 Hz, 4 agents" in printed
    first = out.read_bytes()
    assert cli(["generate", *args]) == 2  # exists
    assert "exists" in capsys.readouterr().err
    assert cli(["generate", *args, "--force", "--seed", "2"]) == 0
    assert out.read_bytes() != first
    assert sorted(p.name for p in out.parent.iterdir()) == ["x.mcap"]  # no temp left


def test_cli_formats_and_errors(tmp_path: Path) -> None:
    assert cli(["generate", str(tmp_path / "b.bag"), "--duration-s", "1", "--agents", "3"]) == 0
    assert (
        cli(
            [
                "generate",
                str(tmp_path / "r2"),
                "--duration-s",
                "1",
                "--agents",
                "3",
                "--npz",
                str(tmp_path / "gt.npz"),
                "--compression",
                "message",
            ]
        )
        == 0
    )
    with AnyReader([tmp_path / "b.bag"]) as r1, AnyReader([tmp_path / "r2"]) as r2:
        assert r1.message_count == r2.message_count == 51
    assert (tmp_path / "gt.npz").exists()
    assert cli(["generate", str(tmp_path / "pc.bag"), "--duration-s", "1", "--pointcloud"]) == 2
    assert cli(["generate", str(tmp_path / "c.mcap"), "--compression", "bz2"]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.bag", "gt.npz", "r2"]


def test_cli_output_under_a_file_is_a_clear_error(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert cli(["generate", str(blocker / "x.mcap"), "--duration-s", "1", "--agents", "3"]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]
