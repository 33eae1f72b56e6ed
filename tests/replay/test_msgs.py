"""Project message definitions: typestores, schema text, log definitions winning."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from mcap.records import Schema
from mcap_ros1.decoder import DecoderFactory as Ros1DecoderFactory
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

from replay.msgs import (
    MessageDefinitionError,
    msgdef_text,
    new_typestore,
    project_definitions,
    register_log_definitions,
    ros1_md5sum,
    ros1_typestore,
    ros2_typestore,
)

ROS2_TYPES = [
    "autoware_perception_msgs/msg/DetectedObjects",
    "autoware_perception_msgs/msg/TrackedObjects",
    "autoware_perception_msgs/msg/PredictedObjects",
    "vision_msgs/msg/Detection3DArray",
    "silm_msgs/msg/KeypointsArray",
    "silm_msgs/msg/PredictionMetrics",
    "nav_msgs/msg/Odometry",
    "tf2_msgs/msg/TFMessage",
    "visualization_msgs/msg/MarkerArray",
    "sensor_msgs/msg/PointCloud2",
]
ROS1_TYPES = [
    "vision_msgs/msg/Detection3DArray",
    "tf2_msgs/msg/TFMessage",
    "silm_msgs/msg/KeypointsArray",
    "silm_msgs/msg/PredictionMetrics",
    "nav_msgs/msg/Odometry",
]


def test_every_project_file_is_registered() -> None:
    for version, store in ((2, ros2_typestore()), (1, ros1_typestore())):
        names = project_definitions(version)
        assert len(names) == (22 + 27 if version == 2 else 10)  # ROS 2: project + Humble base
        assert set(names) <= set(store.types)


def test_stores_are_cached() -> None:
    assert ros2_typestore() is ros2_typestore()
    assert ros1_typestore() is ros1_typestore()
    assert new_typestore(2) is not ros2_typestore()


def test_autoware_label_constants() -> None:
    cls = ros2_typestore().types["autoware_perception_msgs/msg/ObjectClassification"]
    labels = {
        n: getattr(cls, n)
        for n in (
            "UNKNOWN",
            "CAR",
            "TRUCK",
            "BUS",
            "TRAILER",
            "MOTORCYCLE",
            "BICYCLE",
            "PEDESTRIAN",
        )
    }
    assert labels == {
        "UNKNOWN": 0,
        "CAR": 1,
        "TRUCK": 2,
        "BUS": 3,
        "TRAILER": 4,
        "MOTORCYCLE": 5,
        "BICYCLE": 6,
        "PEDESTRIAN": 7,
    }


def test_ros1_md5_matches_published_noetic_sums() -> None:
    # md5sums of the released Noetic packages (rosmsg md5).
    assert ros1_md5sum("vision_msgs/msg/Detection3DArray") == "05c51d9aea1fb4cfdc8effb94f197b6f"
    assert ros1_md5sum("tf2_msgs/msg/TFMessage") == "94810edda583a504dfda3829e70d7eec"
    assert ros1_md5sum("nav_msgs/msg/Odometry") == "cd5e73d190d741a2f92e81eda573aca7"


def _keypoints_msg(store: object, ros_version: int) -> object:
    t = store.types  # type: ignore[attr-defined]
    header_fields = {
        "stamp": t["builtin_interfaces/msg/Time"](sec=3, nanosec=5),
        "frame_id": "base_link",
    }
    if ros_version == 1:
        header_fields["seq"] = 0
    pts = [t["geometry_msgs/msg/Point"](x=float(i), y=-1.0, z=0.5) for i in range(9)]
    agent = t["silm_msgs/msg/AgentKeypoints"](
        detection_index=4,
        category=2,
        points=pts,
        confidence=np.linspace(0, 1, 9, dtype=np.float32),
        derived=False,
    )
    return t["silm_msgs/msg/KeypointsArray"](
        header=t["std_msgs/msg/Header"](**header_fields),
        detections_topic="/perception/object_recognition/detection/objects",
        agents=[agent],
    )


def test_ros2_schema_text_decodes_with_mcap_ros2() -> None:
    store = ros2_typestore()
    msg = _keypoints_msg(store, 2)
    raw = bytes(store.serialize_cdr(msg, "silm_msgs/msg/KeypointsArray"))
    schema = Schema(
        id=1,
        name="silm_msgs/msg/KeypointsArray",
        encoding="ros2msg",
        data=msgdef_text("silm_msgs/msg/KeypointsArray", 2).encode(),
    )
    decode = Ros2DecoderFactory().decoder_for("cdr", schema)
    assert decode is not None
    out = decode(raw)
    assert out.detections_topic == "/perception/object_recognition/detection/objects"
    assert out.agents[0].detection_index == 4 and out.agents[0].points[8].x == 8.0
    assert out.header.stamp.nanosec == 5


def test_ros1_schema_text_decodes_with_mcap_ros1() -> None:
    store = ros1_typestore()
    msg = _keypoints_msg(store, 1)
    raw = bytes(store.serialize_ros1(msg, "silm_msgs/msg/KeypointsArray"))
    schema = Schema(
        id=1,
        name="silm_msgs/KeypointsArray",
        encoding="ros1msg",
        data=msgdef_text("silm_msgs/msg/KeypointsArray", 1).encode(),
    )
    decode = Ros1DecoderFactory().decoder_for("ros1", schema)
    assert decode is not None
    out = decode(raw)
    assert out.agents[0].category == 2 and out.header.frame_id == "base_link"


@pytest.mark.parametrize("typename", ROS2_TYPES)
def test_every_ros2_schema_parses_in_mcap_ros2(typename: str) -> None:
    schema = Schema(id=1, name=typename, encoding="ros2msg", data=msgdef_text(typename, 2).encode())
    assert Ros2DecoderFactory().decoder_for("cdr", schema) is not None


@pytest.mark.parametrize("typename", ROS1_TYPES)
def test_every_ros1_schema_parses_in_mcap_ros1(typename: str) -> None:
    schema = Schema(
        id=1,
        name=typename.replace("/msg/", "/"),
        encoding="ros1msg",
        data=msgdef_text(typename, 1).encode(),
    )
    assert Ros1DecoderFactory().decoder_for("ros1", schema) is not None


def test_bounded_predicted_path_round_trips() -> None:
    store = ros2_typestore()
    t = store.types
    pose = t["geometry_msgs/msg/Pose"](
        position=t["geometry_msgs/msg/Point"](x=1.0, y=2.0, z=0.0),
        orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
    )
    path = t["autoware_perception_msgs/msg/PredictedPath"](
        path=[pose] * 30,
        time_step=t["builtin_interfaces/msg/Duration"](sec=0, nanosec=10**8),
        confidence=0.25,
    )
    raw = store.serialize_cdr(path, "autoware_perception_msgs/msg/PredictedPath")
    back: Any = store.deserialize_cdr(raw, "autoware_perception_msgs/msg/PredictedPath")
    assert len(back.path) == 30 and back.confidence == pytest.approx(0.25)


def test_unknown_type_raises_our_error() -> None:
    with pytest.raises(MessageDefinitionError, match="no_pkg/msg/Nope"):
        msgdef_text("no_pkg/msg/Nope", 2)


OLD_KINEMATICS = """geometry_msgs/PoseWithCovariance pose_with_covariance
bool has_position_covariance
uint8 orientation_availability
"""


def test_log_definitions_win() -> None:
    store = new_typestore(2)
    name = "autoware_perception_msgs/msg/DetectedObjectKinematics"
    changed = register_log_definitions(
        store, {"autoware_perception_msgs/DetectedObjectKinematics": OLD_KINEMATICS}
    )
    assert changed == [name]
    assert [f[0] for f in store.fielddefs[name][1]] == [
        "pose_with_covariance",
        "has_position_covariance",
        "orientation_availability",
    ]
    # the cached store keeps the project definition
    assert "has_twist" in [f[0] for f in ros2_typestore().fielddefs[name][1]]


def test_log_definitions_identical_change_nothing() -> None:
    store = new_typestore(2)
    text = msgdef_text("silm_msgs/msg/KeypointsArray", 2)
    assert register_log_definitions(store, {"silm_msgs/msg/KeypointsArray": text}) == []


def test_log_definitions_new_type_registers() -> None:
    store = new_typestore(2)
    register_log_definitions(store, {"acme_msgs/msg/Blob": "float32 mass\nstring name\n"})
    raw = store.serialize_cdr(
        store.types["acme_msgs/msg/Blob"](mass=1.5, name="x"), "acme_msgs/msg/Blob"
    )
    blob: Any = store.deserialize_cdr(raw, "acme_msgs/msg/Blob")
    assert blob.name == "x"


def test_log_definitions_refuse_cached_store_and_bad_text() -> None:
    with pytest.raises(MessageDefinitionError):
        register_log_definitions(ros2_typestore(), {})
    with pytest.raises(MessageDefinitionError, match="acme_msgs"):
        register_log_definitions(new_typestore(2), {"acme_msgs/msg/Bad": "float32 [[ oops"})
