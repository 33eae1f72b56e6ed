"""Small synthetic logs for the replay tests, written with the project's typestores.

Agents move at constant velocity in ``map``; the ego drives along x. Per
step (10 Hz): detections in ``base_link`` (DetectedObjects, or vision_msgs for
ROS 1), keypoints, odometry, ``/tf``, ground truth (TrackedObjects in map),
and a ``/chatter`` string channel that no role uses; ``/tf_static`` once.
"""

from __future__ import annotations

import math
import shutil
import subprocess
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import Writer

from replay.encode.builder import Builder
from replay.msgs import msgdef_text, ros1_typestore, ros2_typestore

T0_NS = 1_700_000_000_000_000_000
DET = "/perception/object_recognition/detection/objects"
KPS = "/perception/object_recognition/detection/keypoints"
ODOM = "/localization/kinematic_state"
GT = "/ground_truth/objects"
GT_OFFSET = (100.0, -50.0, 0.3)  # x, y, yaw of the world in a separate ground-truth frame


@dataclass(frozen=True)
class LogSpec:
    """What to write: duration (s), rate (Hz), agent count, ego speed (m/s), frames.

    ``det_frame``: the detections' frame (``base_link``, or ``lidar``: static TF 1 m
    ahead of it, or one TF does not name); ``world``: the root of TF and of the
    odometry; ``odom_hop``: TF goes world → odom → base_link (odom 5 m off the world);
    ``odometry``: write the odometry channel (else the ego is in TF only); ``gt_frame``:
    the ground truth's frame (default the world; another one hangs off the world by a
    static ``/tf_static`` edge ``gt_frame -> world``, 100 m and 0.3 rad off).
    """

    duration_s: float = 12.0
    rate_hz: float = 10.0
    agents: int = 4
    ego_speed_mps: float = 2.0
    det_frame: str = "base_link"
    world: str = "map"
    odom_hop: bool = False
    odometry: bool = True
    gt_frame: str = ""
    ego: str = "base_link"  # the ego's frame name (the detections' too, for base_link)


def _agents(n: int) -> list[tuple[float, float, float, float, int]]:
    """(x0, y0, vx, vy, autoware label) per agent, in map."""
    out = []
    for i in range(n):
        label = (1, 7, 6)[i % 3]
        speed = (6.0, 1.2, 4.0)[i % 3]
        ang = 0.4 * i
        out.append(
            (
                8.0 + 6.0 * i,
                -6.0 + 4.0 * (i % 4),
                speed * math.cos(ang),
                speed * math.sin(ang),
                label,
            )
        )
    return out


def _q(b: Builder, yaw: float) -> Any:
    return b.new(
        "geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
    )


def _pose(b: Builder, x: float, y: float, yaw: float) -> Any:
    return b.new(
        "geometry_msgs/msg/Pose",
        position=b.new("geometry_msgs/msg/Point", x=x, y=y, z=0.0),
        orientation=_q(b, yaw),
    )


def _hdr(b: Builder, t_ns: int, frame: str) -> Any:
    stamp = b.new("builtin_interfaces/msg/Time", sec=t_ns // 10**9, nanosec=t_ns % 10**9)
    return b.new("std_msgs/msg/Header", stamp=stamp, frame_id=frame)


def _tf(b: Builder, t_ns: int, parent: str, child: str, x: float, y: float, yaw: float) -> Any:
    tr = b.new(
        "geometry_msgs/msg/Transform",
        translation=b.new("geometry_msgs/msg/Vector3", x=x, y=y, z=0.0),
        rotation=_q(b, yaw),
    )
    return b.new(
        "geometry_msgs/msg/TransformStamped",
        header=_hdr(b, t_ns, parent),
        child_frame_id=child,
        transform=tr,
    )


def _dims(label: int) -> tuple[float, float, float]:
    return {1: (4.5, 1.9, 1.5), 7: (0.6, 0.6, 1.7), 6: (1.8, 0.6, 1.6)}[label]


def messages(spec: LogSpec, ros1: bool = False) -> Iterator[tuple[str, str, int, Any]]:
    """(topic, type, log time ns, message object) in time order."""
    store = ros1_typestore() if ros1 else ros2_typestore()
    b = Builder(store)
    agents = _agents(spec.agents)
    yield (
        "/tf_static",
        "tf2_msgs/msg/TFMessage",
        T0_NS,
        b.new(
            "tf2_msgs/msg/TFMessage",
            transforms=[_tf(b, T0_NS, spec.ego, "lidar", 1.0, 0.0, 0.0)]
            + (
                [_tf(b, T0_NS, spec.gt_frame, spec.world, *GT_OFFSET)]
                if spec.gt_frame not in ("", spec.world)
                else []
            ),
        ),
    )
    steps = round(spec.duration_s * spec.rate_hz)
    for k in range(steps):
        t_ns = T0_NS + round(k * 1e9 / spec.rate_hz)
        ts = k / spec.rate_hz
        ex, ey = spec.ego_speed_mps * ts, 0.0
        if spec.odometry:
            odo = b.new(
                "nav_msgs/msg/Odometry",
                header=_hdr(b, t_ns, spec.world),
                child_frame_id=spec.ego,
                pose=b.new("geometry_msgs/msg/PoseWithCovariance", pose=_pose(b, ex, ey, 0.0)),
            )
            yield (ODOM if not ros1 else "/odom"), "nav_msgs/msg/Odometry", t_ns, odo
        if spec.odom_hop:  # world -> odom (5 m off, turned a quarter) -> base_link
            edges = [
                _tf(b, t_ns, spec.world, "odom", 5.0, 0.0, math.pi / 2),
                _tf(b, t_ns, "odom", spec.ego, ey, -(ex - 5.0), -math.pi / 2),
            ]
        else:
            edges = [_tf(b, t_ns, spec.world, spec.ego, ex, ey, 0.0)]
        yield (
            "/tf",
            "tf2_msgs/msg/TFMessage",
            t_ns,
            b.new("tf2_msgs/msg/TFMessage", transforms=edges),
        )
        objs, gts, kps = [], [], []
        for i, (x0, y0, vx, vy, label) in enumerate(agents):
            x, y, yaw = x0 + vx * ts, y0 + vy * ts, math.atan2(vy, vx)
            lx, ly = x - ex, y - ey  # map -> base_link (ego yaw 0)
            if spec.det_frame != "base_link":
                lx -= 1.0  # base_link -> lidar (1 m ahead, see /tf_static)
            objs.append(_detection(b, ros1, lx, ly, yaw, label))
            if not ros1:
                gx, gy, gyaw = x, y, yaw
                if spec.gt_frame not in ("", spec.world):  # world -> gt_frame
                    ox, oy, oyaw = GT_OFFSET
                    c, s = math.cos(oyaw), math.sin(oyaw)
                    gx, gy, gyaw = ox + c * x - s * y, oy + s * x + c * y, yaw + oyaw
                gts.append(_gt(b, i, gx, gy, gyaw, label))
            kps.append(_keypoints(b, len(objs) - 1, lx, ly, label))
        det_type = (
            "vision_msgs/msg/Detection3DArray"
            if ros1
            else "autoware_perception_msgs/msg/DetectedObjects"
        )
        det_frame = spec.ego if spec.det_frame == "base_link" else spec.det_frame
        if ros1:
            det = b.new(det_type, header=_hdr(b, t_ns, det_frame), detections=objs)
        else:
            det = b.new(det_type, header=_hdr(b, t_ns, det_frame), objects=objs)
        yield (DET if not ros1 else "/detections"), det_type, t_ns + 1000, det
        yield (
            (KPS if not ros1 else "/keypoints"),
            "silm_msgs/msg/KeypointsArray",
            t_ns + 2000,
            b.new(
                "silm_msgs/msg/KeypointsArray",
                header=_hdr(b, t_ns, "base_link"),
                detections_topic=DET if not ros1 else "/detections",
                agents=kps,
            ),
        )
        if not ros1:
            yield (
                GT,
                "autoware_perception_msgs/msg/TrackedObjects",
                t_ns + 3000,
                b.new(
                    "autoware_perception_msgs/msg/TrackedObjects",
                    header=_hdr(b, t_ns, spec.gt_frame or spec.world),
                    objects=gts,
                ),
            )
        yield (
            "/chatter",
            "std_msgs/msg/String",
            t_ns + 4000,
            b.new("std_msgs/msg/String", data=f"step {k}"),
        )


def _detection(b: Builder, ros1: bool, x: float, y: float, yaw: float, label: int) -> Any:
    l, w, h = _dims(label)
    if ros1:
        cls_id = {1: 1, 7: 2, 6: 3}[label]
        hyp = b.new("vision_msgs/msg/ObjectHypothesisWithPose", id=cls_id, score=0.9)
        box = b.new(
            "vision_msgs/msg/BoundingBox3D",
            center=_pose(b, x, y, yaw),
            size=b.new("geometry_msgs/msg/Vector3", x=l, y=w, z=h),
        )
        return b.new("vision_msgs/msg/Detection3D", results=[hyp], bbox=box)
    cls = b.new("autoware_perception_msgs/msg/ObjectClassification", label=label, probability=0.9)
    kin = b.new(
        "autoware_perception_msgs/msg/DetectedObjectKinematics",
        pose_with_covariance=b.new(
            "geometry_msgs/msg/PoseWithCovariance", pose=_pose(b, x, y, yaw)
        ),
    )
    shape = b.new(
        "autoware_perception_msgs/msg/Shape",
        dimensions=b.new("geometry_msgs/msg/Vector3", x=l, y=w, z=h),
    )
    return b.new(
        "autoware_perception_msgs/msg/DetectedObject",
        existence_probability=0.9,
        classification=[cls],
        kinematics=kin,
        shape=shape,
    )


def _gt(b: Builder, i: int, x: float, y: float, yaw: float, label: int) -> Any:
    uuid = b.new(
        "unique_identifier_msgs/msg/UUID",
        uuid=np.frombuffer(b"gt" + i.to_bytes(14, "big"), np.uint8),
    )
    cls = b.new("autoware_perception_msgs/msg/ObjectClassification", label=label, probability=1.0)
    kin = b.new(
        "autoware_perception_msgs/msg/TrackedObjectKinematics",
        pose_with_covariance=b.new(
            "geometry_msgs/msg/PoseWithCovariance", pose=_pose(b, x, y, yaw)
        ),
    )
    return b.new(
        "autoware_perception_msgs/msg/TrackedObject",
        object_id=uuid,
        existence_probability=1.0,
        classification=[cls],
        kinematics=kin,
    )


def _keypoints(b: Builder, index: int, x: float, y: float, label: int) -> Any:
    pts = [b.new("geometry_msgs/msg/Point", x=x + 0.1 * j, y=y, z=0.5) for j in range(9)]
    return b.new(
        "silm_msgs/msg/AgentKeypoints",
        detection_index=index,
        category={1: 1, 7: 2, 6: 3}[label],
        points=pts,
        confidence=np.full(9, 0.8, np.float32),
        derived=True,
    )


def write_mcap(
    path: Path,
    spec: LogSpec = LogSpec(),
    ros1: bool = False,
    metadata: bool = True,
    chunk_size: int = 1024 * 1024,
    keep: Callable[[str, int], bool] | None = None,
) -> Path:
    """Write a synthetic MCAP (ROS 2 CDR, or ROS 1 encoding); returns ``path``."""
    store = ros1_typestore() if ros1 else ros2_typestore()
    ver = 1 if ros1 else 2
    with path.open("wb") as f:
        w = Writer(f, chunk_size=chunk_size)
        w.start(profile="ros1" if ros1 else "ros2", library="silm-replay tests")
        chans: dict[str, int] = {}
        for topic, typ, t_ns, msg in messages(spec, ros1):
            if keep is not None and not keep(topic, t_ns):
                continue
            if topic not in chans:
                name = typ.replace("/msg/", "/") if ros1 else typ
                sid = w.register_schema(
                    name, "ros1msg" if ros1 else "ros2msg", msgdef_text(typ, ver).encode()
                )
                chans[topic] = w.register_channel(topic, "ros1" if ros1 else "cdr", sid)
            data = store.serialize_ros1(msg, typ) if ros1 else store.serialize_cdr(msg, typ)
            w.add_message(chans[topic], t_ns, bytes(data), t_ns)
        if metadata:
            w.add_metadata("recorder", {"vehicle": "test-car", "note": "synthetic"})
            w.add_attachment(T0_NS, T0_NS, "calibration.yaml", "text/yaml", b"lidar: {x: 1.0}\n")
        w.finish()
    return path


def write_rosbag2(path: Path, spec: LogSpec = LogSpec()) -> Path:
    """Write a rosbag2 directory (sqlite3) with the same content; returns ``path``."""
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Bag2Writer

    store = ros2_typestore()
    conns: dict[str, Any] = {}
    with Bag2Writer(path, version=8, storage_plugin=StoragePlugin.SQLITE3) as w:
        for topic, typ, t_ns, msg in messages(spec):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=store)
            w.write(conns[topic], t_ns, bytes(store.serialize_cdr(msg, typ)))
    return path


def write_ros1_bag(
    path: Path, spec: LogSpec = LogSpec(), keep: Callable[[str, int], bool] | None = None
) -> Path:
    """Write a ROS 1 bag (vision_msgs Noetic, int class ids 1=car,2=pedestrian,3=cyclist).

    ``keep(topic, t_ns)`` picks the messages written (all by default), e.g. one split part.
    """
    from rosbags.rosbag1 import Writer as Bag1Writer

    store = ros1_typestore()
    conns: dict[str, Any] = {}
    with Bag1Writer(path) as w:
        for topic, typ, t_ns, msg in messages(spec, ros1=True):
            if keep is not None and not keep(topic, t_ns):
                continue
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=store)
            w.write(conns[topic], t_ns, bytes(store.serialize_ros1(msg, typ)))
    return path


RERUN_EXE = shutil.which("rerun") or str(Path(".venv/bin/rerun").resolve())
HAVE_RERUN_CLI = shutil.which("rerun") is not None or Path(".venv/bin/rerun").exists()


def rerun_chunks(mcap: Path, tmp_path: Path) -> Iterator[Any]:
    """The chunks that `rerun mcap convert` (ROS 2 reflection) makes of ``mcap``."""
    from rerun.chunk import RrdReader

    rrd = tmp_path / f"{mcap.stem}.rrd"
    subprocess.run(
        [
            RERUN_EXE,
            "mcap",
            "convert",
            str(mcap),
            "-d",
            "ros2_reflection",
            "--disable-raw-fallback",
            "-o",
            str(rrd),
        ],
        check=True,
        capture_output=True,
        timeout=120,
    )
    yield from RrdReader(rrd).stream().to_chunks()
