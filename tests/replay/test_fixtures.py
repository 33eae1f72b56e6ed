"""The committed fixtures: regenerated identically, readable by rosbags and by mcap's ROS
decoders, broken ones broken, and all small."""

from __future__ import annotations

import importlib.util
import struct
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
from mcap.exceptions import InvalidMagic, McapError
from mcap.reader import make_reader
from mcap.records import Message, Schema
from mcap.stream_reader import StreamReader
from mcap_ros1.decoder import DecoderFactory as Ros1Decoders
from mcap_ros2.decoder import DecoderFactory as Ros2Decoders
from rosbags.highlevel import AnyReader, AnyReaderError

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures"
GOOD = [
    "intersection.mcap",
    "intersection_vision_msgs.mcap",
    "intersection_ros2",
    "intersection_ros1.bag",
]
EMPTY = ["empty.mcap", "empty_ros2", "empty.bag"]


def _load_script() -> ModuleType:
    spec = importlib.util.spec_from_file_location("make_fixtures", FIXTURES / "make_fixtures.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["make_fixtures"] = module
    spec.loader.exec_module(module)
    return module


make_fixtures = _load_script()


def _raw_records(path: Path) -> Iterator[tuple[str, str, int, bytes]]:
    """(topic, type, log time, raw message bytes) of any log, via rosbags."""
    with AnyReader([path]) as reader:
        for conn, t_ns, raw in reader.messages():
            yield conn.topic, conn.msgtype, t_ns, bytes(raw)


def _mcap_raw(path: Path) -> list[tuple[str, int, bytes]]:
    with path.open("rb") as f:
        return [(ch.topic, msg.log_time, msg.data) for _, ch, msg in make_reader(f).iter_messages()]


@pytest.mark.parametrize("name", sorted(make_fixtures.FIXTURES))
def test_fixture_regenerates_identically(name: str, tmp_path: Path) -> None:
    committed = FIXTURES / name
    assert committed.exists(), f"run fixtures/make_fixtures.py: {name} missing"
    fresh = make_fixtures.make(name, tmp_path)
    if committed.is_dir():
        assert sorted(p.name for p in fresh.iterdir()) == sorted(
            p.name for p in committed.iterdir()
        )
        assert (fresh / "metadata.yaml").read_text() == (committed / "metadata.yaml").read_text()
        assert list(_raw_records(fresh)) == list(_raw_records(committed))
        return
    if fresh.read_bytes() == committed.read_bytes():
        return
    # byte differences are allowed only where a compressor differs: messages must not
    assert name.endswith(".mcap") and name.startswith("intersection"), name
    assert _mcap_raw(fresh) == _mcap_raw(committed)


def test_fixtures_are_small() -> None:
    total = sum(p.stat().st_size for p in FIXTURES.rglob("*") if p.is_file())
    assert total < 1.6 * 1024 * 1024


@pytest.mark.parametrize("name", GOOD)
def test_good_fixture_reads_with_rosbags(name: str) -> None:
    with AnyReader([FIXTURES / name]) as reader:
        n = sum(1 for c, _, raw in reader.messages() if reader.deserialize(raw, c.msgtype))
        assert n == reader.message_count > 100
        assert {c.topic for c in reader.connections} >= {
            "/tf",
            "/tf_static",
            "/ground_truth/objects",
        }


@pytest.mark.parametrize("name", ["intersection.mcap", "intersection_vision_msgs.mcap"])
def test_good_mcap_decodes_with_mcap_ros2(name: str) -> None:
    with (FIXTURES / name).open("rb") as f:
        reader = make_reader(f, decoder_factories=[Ros2Decoders()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        header = reader.get_header()
        assert header.profile == "ros2"
        n = sum(1 for _ in reader.iter_decoded_messages())
    assert n == summary.statistics.message_count


def _tree(x: Any) -> Any:
    """A message as plain nested values, whichever library decoded it."""
    if isinstance(x, bytes | bytearray):
        return list(x)
    if hasattr(x, "tolist"):
        return x.tolist()
    if isinstance(x, list | tuple):
        return [_tree(v) for v in x]
    slots = getattr(x, "__dataclass_fields__", None) or getattr(x, "__slots__", None)
    if not slots:
        return x
    names = [n for n in slots if not n.startswith("_") and not n.isupper()]  # no constants
    if names in (["sec", "nanosec"], ["secs", "nsecs"]):  # rosbags vs genpy time
        return (getattr(x, names[0]), getattr(x, names[1]))
    return {n: _tree(getattr(x, n)) for n in names}


@pytest.mark.parametrize("name", ["intersection_ros2", "intersection_ros1.bag"])
def test_bag_messages_decode_with_mcap_decoders(name: str) -> None:
    """The definitions a bag carries drive mcap's ROS 1 / ROS 2 decoders to the same values."""
    ros1 = name.endswith(".bag")
    with AnyReader([FIXTURES / name]) as reader:
        decoders: dict[int, Any] = {}
        for conn in reader.connections:
            schema = Schema(
                id=conn.id,
                data=conn.msgdef.data.encode(),
                name=conn.msgtype.replace("/msg/", "/") if ros1 else conn.msgtype,
                encoding="ros1msg" if ros1 else "ros2msg",
            )
            factory = Ros1Decoders() if ros1 else Ros2Decoders()
            decoders[conn.id] = factory.decoder_for("ros1" if ros1 else "cdr", schema)
        n = 0
        for conn, _, raw in reader.messages():
            ours = _tree(reader.deserialize(raw, conn.msgtype))
            assert _tree(decoders[conn.id](bytes(raw))) == ours
            n += 1
    assert n > 100


def test_keypoints_link_to_detections() -> None:
    with AnyReader([FIXTURES / "intersection.mcap"]) as reader:
        dets: dict[int, Any] = {}
        kps: list[Any] = []
        for conn, _, raw in reader.messages():
            msg: Any = reader.deserialize(raw, conn.msgtype)
            if conn.topic.endswith("detection/objects"):
                dets[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = msg
            elif conn.topic.endswith("keypoints"):
                kps.append(msg)
    assert len(kps) == len(dets) == 200
    for kp in kps:
        det = dets[kp.header.stamp.sec * 10**9 + kp.header.stamp.nanosec]
        assert kp.detections_topic == "/perception/object_recognition/detection/objects"
        assert kp.header.frame_id == det.header.frame_id == "base_link"
        assert sorted(a.detection_index for a in kp.agents) == list(range(len(det.objects)))
        for agent in kp.agents:
            obj = det.objects[agent.detection_index].kinematics.pose_with_covariance.pose
            seen = [p for p, c in zip(agent.points, agent.confidence, strict=True) if c > 0]
            assert len(agent.points) == len(agent.confidence) == 9
            assert all(
                abs(p.x - obj.position.x) < 6 and abs(p.y - obj.position.y) < 6 for p in seen
            )


def test_truncated_mcap_is_broken_but_starts_valid() -> None:
    path = FIXTURES / "truncated.mcap"
    with pytest.raises(AnyReaderError), AnyReader([path]):
        pass
    with path.open("rb") as f, pytest.raises((McapError, struct.error)):
        list(make_reader(f).iter_messages())
    good = 0
    with path.open("rb") as f, pytest.raises((McapError, struct.error)):  # torn chunk
        for record in StreamReader(f).records:
            good += isinstance(record, Message)
    assert good > 10


def test_not_a_log_is_rejected() -> None:
    path = FIXTURES / "not_a_log.mcap"
    with pytest.raises(AnyReaderError), AnyReader([path]):
        pass
    with path.open("rb") as f, pytest.raises(InvalidMagic):
        make_reader(f).get_header()


@pytest.mark.parametrize("name", EMPTY)
def test_empty_logs_are_valid_and_empty(name: str) -> None:
    with AnyReader([FIXTURES / name]) as reader:
        assert reader.message_count == 0
        assert len(reader.connections) == 6
        assert list(reader.messages()) == []
