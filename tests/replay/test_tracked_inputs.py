"""Logs whose detections are ``TrackedObjects``: one schema per type name, labels kept.

The log is written here with the project's typestore (agents at constant
velocity in ``map``, a static ego); the real KITTI Autoware log of
``../shared/data`` is used where present (``data`` marker).
"""

from __future__ import annotations

import collections
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_ros2.decoder import DecoderFactory

from replay.encode.builder import Builder
from replay.msgs import msgdef_text, new_typestore, register_log_definitions, ros2_typestore
from replay.pipeline.config import RunConfig
from replay.pipeline.run import run

ROOT = Path(__file__).resolve().parents[2]
KITTI_AW = ROOT / ".." / "shared" / "data" / "kitti_logs" / "kitti_aw_tracks_0000"
KITTI_AW4 = KITTI_AW.with_name("kitti_aw_tracks_0004")  # 0000 has no truck or bus; 0004 both
TRACKED = "autoware_perception_msgs/msg/TrackedObjects"
TOPIC = "/perception/object_recognition/tracking/objects"
ODOM = "/localization/kinematic_state"
T0_NS = 1_700_000_000_000_000_000
# CAR TRUCK BUS TRAILER MOTORCYCLE BICYCLE PEDESTRIAN: (label, length, width, height, speed)
AGENTS = [
    (1, 4.5, 1.9, 1.5, 6.0),
    (2, 8.0, 2.5, 3.2, 5.0),
    (3, 12.0, 2.6, 3.2, 5.0),
    (4, 10.0, 2.5, 3.5, 5.0),
    (5, 2.1, 0.8, 1.4, 5.0),
    (6, 1.8, 0.6, 1.6, 4.0),
    (7, 0.6, 0.6, 1.7, 1.2),
]


def _old_order(text: str) -> str:
    """The definition with ``orientation_availability`` after the pose (the order the project
    used to have, and some recorders' older packages)."""
    head, sep, rest = text.partition("MSG: autoware_perception_msgs/TrackedObjectKinematics\n")
    block, sep2, tail = rest.partition("=" * 80)
    lines = block.splitlines()
    lines.remove("uint8 orientation_availability")
    lines.insert(
        lines.index("geometry_msgs/PoseWithCovariance pose_with_covariance") + 1,
        "uint8 orientation_availability",
    )
    return head + sep + "\n".join(lines) + "\n" + sep2 + tail


def write_tracked_log(path: Path, seconds: float = 8.0, old_definition: bool = False) -> Path:
    """An MCAP of ``TrackedObjects`` in ``map`` (one agent per label of :data:`AGENTS`)."""
    schema = msgdef_text(TRACKED)
    store = ros2_typestore()
    if old_definition:
        schema = _old_order(schema)
        store = new_typestore(2)
        register_log_definitions(store, {TRACKED: schema})
    b = Builder(store)

    def hdr(t_ns: int, frame: str) -> Any:
        stamp = b.new("builtin_interfaces/msg/Time", sec=t_ns // 10**9, nanosec=t_ns % 10**9)
        return b.new("std_msgs/msg/Header", stamp=stamp, frame_id=frame)

    def pose(x: float, y: float, yaw: float) -> Any:
        q = b.new("geometry_msgs/msg/Quaternion", z=math.sin(yaw / 2), w=math.cos(yaw / 2))
        p = b.new("geometry_msgs/msg/Point", x=x, y=y, z=0.0)
        return b.new("geometry_msgs/msg/Pose", position=p, orientation=q)

    def obj(
        i: int,
        label: int,
        dims: tuple[float, float, float],
        x: float,
        y: float,
        yaw: float,
        speed: float,
    ) -> Any:
        twist = b.new("geometry_msgs/msg/Twist", linear=b.new("geometry_msgs/msg/Vector3", x=speed))
        kin = b.new(
            "autoware_perception_msgs/msg/TrackedObjectKinematics",
            pose_with_covariance=b.new(
                "geometry_msgs/msg/PoseWithCovariance", pose=pose(x, y, yaw)
            ),
            twist_with_covariance=b.new("geometry_msgs/msg/TwistWithCovariance", twist=twist),
            orientation_availability=2,
        )
        size = b.new("geometry_msgs/msg/Vector3", x=dims[0], y=dims[1], z=dims[2])
        return b.new(
            "autoware_perception_msgs/msg/TrackedObject",
            object_id=b.new("unique_identifier_msgs/msg/UUID", uuid=np.full(16, i + 1, np.uint8)),
            existence_probability=1.0,
            classification=[
                b.new(
                    "autoware_perception_msgs/msg/ObjectClassification",
                    label=label,
                    probability=0.9,
                )
            ],
            kinematics=kin,
            shape=b.new("autoware_perception_msgs/msg/Shape", dimensions=size),
        )

    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        sid = w.register_schema(TRACKED, "ros2msg", schema.encode())
        oid = w.register_schema(
            "nav_msgs/msg/Odometry", "ros2msg", msgdef_text("nav_msgs/msg/Odometry").encode()
        )
        det = w.register_channel(TOPIC, "cdr", sid)
        odo = w.register_channel(ODOM, "cdr", oid)
        for k in range(round(seconds * 10)):
            t_ns, ts = T0_NS + k * 100_000_000, k / 10
            odom = b.new(
                "nav_msgs/msg/Odometry",
                header=hdr(t_ns, "map"),
                child_frame_id="base_link",
                pose=b.new("geometry_msgs/msg/PoseWithCovariance", pose=pose(0.0, 0.0, 0.0)),
            )
            w.add_message(odo, t_ns, store.serialize_cdr(odom, "nav_msgs/msg/Odometry"), t_ns)
            objs = []
            for i, (label, ln, wd, ht, speed) in enumerate(AGENTS):
                yaw = 0.5 * i
                x = 10.0 * i + speed * ts * math.cos(yaw)
                y = -20.0 + 6.0 * i + speed * ts * math.sin(yaw)
                objs.append(obj(i, label, (ln, wd, ht), x, y, yaw, speed))
            msg = b.new(TRACKED, header=hdr(t_ns, "map"), objects=objs)
            w.add_message(det, t_ns + 1000, store.serialize_cdr(msg, TRACKED), t_ns)
        w.finish()
    return path


Labels = dict[str, collections.Counter[int]]


def _schemas_and_labels(out: Path) -> tuple[dict[str, list[int]], Labels]:
    """Schema ids by name, and the labels of every decoded ``/silm/`` tracks/predictions object
    (each message decoded with its channel's schema)."""
    labels: Labels = collections.defaultdict(collections.Counter)
    with out.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        by_name: dict[str, list[int]] = collections.defaultdict(list)
        for sid, sc in reader.get_summary().schemas.items():
            by_name[sc.name].append(sid)
        for _, ch, _, msg in reader.iter_decoded_messages(
            topics=["/silm/tracks", "/silm/predictions"]
        ):
            for o in msg.objects:
                labels[ch.topic][o.classification[0].label] += 1
    return dict(by_name), dict(labels)


def test_silm_tracks_share_the_input_schema_and_decode(tmp_path: Path) -> None:
    log = write_tracked_log(tmp_path / "tracked.mcap")
    s = run(RunConfig(inputs=(log,), output=tmp_path / "out.mcap", model="cv"))
    by_name, labels = _schemas_and_labels(tmp_path / "out.mcap")
    assert all(len(ids) == 1 for ids in by_name.values()), by_name
    assert labels["/silm/tracks"] and labels["/silm/predictions"]
    assert not s.warnings and not any(s.decode_failures.values())


def test_a_log_definition_with_other_fields_is_reported(tmp_path: Path) -> None:
    log = write_tracked_log(tmp_path / "old.mcap", seconds=5.0, old_definition=True)
    s = run(RunConfig(inputs=(log,), output=tmp_path / "out.mcap", model="cv"))
    assert not any(s.decode_failures.values())  # the log's own definition reads it
    assert any("other fields" in w and "/silm/tracks" in w for w in s.warnings), s.warnings
    _, labels = _schemas_and_labels(tmp_path / "out.mcap")  # each channel's own schema
    assert sum(labels["/silm/tracks"].values()) > 0


@pytest.mark.data
@pytest.mark.skipif(not KITTI_AW.is_dir(), reason=f"KITTI Autoware logs not found at {KITTI_AW}")
def test_kitti_autoware_tracks_one_schema_per_name(tmp_path: Path) -> None:
    out = tmp_path / "kitti.mcap"
    s = run(RunConfig(inputs=(KITTI_AW,), output=out, model="cv"))
    assert not s.warnings and not any(s.decode_failures.values())
    by_name, labels = _schemas_and_labels(out)
    assert all(len(ids) == 1 for ids in by_name.values()), by_name
    assert sum(labels["/silm/tracks"].values()) > 0
    from replay.view.reader import read_view_data

    data = read_view_data(out)
    assert not data.decode_failures and data.agents is not None and len(data.agents.t_ns)


def test_fine_labels_kept_in_tracks_and_predictions(tmp_path: Path) -> None:
    log = write_tracked_log(tmp_path / "labels.mcap")
    run(RunConfig(inputs=(log,), output=tmp_path / "out.mcap", model="cv"))
    _, labels = _schemas_and_labels(tmp_path / "out.mcap")
    want = {label for label, *_ in AGENTS}  # TRUCK, BUS, TRAILER, MOTORCYCLE … as they came
    assert set(labels["/silm/tracks"]) == want
    assert set(labels["/silm/predictions"]) == want


def test_class_map_names_decide_the_label() -> None:
    from replay.decode.objects import DecodeContext, detection3d_array
    from tracking.types import ObjectLabel, class_labels, parse_class_map

    cm = parse_class_map("1=car,2=truck,3=motorcycle,4=pedestrian")
    labels = class_labels(cm)
    assert labels == {
        1: ObjectLabel.CAR,
        2: ObjectLabel.TRUCK,
        3: ObjectLabel.MOTORCYCLE,
        4: ObjectLabel.PEDESTRIAN,
    }
    assert class_labels(dict(cm))[2] == ObjectLabel.CAR  # a plain class map: the class's
    b = Builder(ros2_typestore())

    def det(class_id: str) -> Any:
        hyp = b.new("vision_msgs/msg/ObjectHypothesis", class_id=class_id, score=0.9)
        return b.new(
            "vision_msgs/msg/Detection3D",
            results=[b.new("vision_msgs/msg/ObjectHypothesisWithPose", hypothesis=hyp)],
        )

    msg = b.new("vision_msgs/msg/Detection3DArray", detections=[det("2"), det("bus"), det("1")])
    frame = detection3d_array(msg, DecodeContext("/d", dict(cm), labels=labels))
    assert [d.label for d in frame.detections] == [
        ObjectLabel.TRUCK,
        ObjectLabel.BUS,
        ObjectLabel.CAR,
    ]


@pytest.mark.data
@pytest.mark.skipif(not KITTI_AW4.is_dir(), reason=f"KITTI Autoware logs not found at {KITTI_AW4}")
def test_kitti_autoware_truck_and_bus_keep_their_label(tmp_path: Path) -> None:
    out = tmp_path / "kitti4.mcap"
    run(RunConfig(inputs=(KITTI_AW4,), output=out, model="cv"))
    _, labels = _schemas_and_labels(out)
    assert {2, 3} <= set(labels["/silm/tracks"])  # TRUCK, BUS (the drive has both)
    assert {2, 3} <= set(labels["/silm/predictions"])
