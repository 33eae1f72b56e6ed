"""Writers of generated scenarios: MCAP (ROS 2 profile, CDR), rosbag2 (sqlite3), ROS 1 bag,
and an npz export of the ground truth.

Logs are streamed step by step (nothing but the current step's messages is held
in memory) and are deterministic: fixed stamps from the config, fixed MCAP
options and library string, no wall-clock time anywhere in the file.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from mcap.writer import CompressionType, Writer
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
from rosbags.interfaces import QosTime as _QosTime
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import CompressionFormat, CompressionMode
from rosbags.rosbag2 import Writer as Ros2Writer

from replay import ReplayError
from replay.generate import messages as m2
from replay.generate import messages_ros1 as m1
from replay.generate.scenario import PerceptionStep, Scenario, ScenarioConfig
from replay.msgs import msgdef_text, ros1_typestore, ros2_typestore

Flavour = Literal["autoware", "vision"]
MCAP_LIBRARY = "silm-replay generate"
DETECTIONS_TOPIC = "/perception/object_recognition/detection/objects"
KEYPOINTS_TOPIC = "/perception/object_recognition/detection/keypoints"
VISION_DETECTIONS_TOPIC = "/detections"
VISION_KEYPOINTS_TOPIC = "/keypoints"
ODOM_TOPIC = "/localization/kinematic_state"
GT_TOPIC = "/ground_truth/objects"
POINTS_TOPIC = "/sensing/lidar/points"
TF_TOPIC, TF_STATIC_TOPIC = "/tf", "/tf_static"
_ZERO = _QosTime(sec=0, nsec=0)
_MAX = _QosTime(sec=2147483647, nsec=4294967295)
LATCHED_QOS = Qos(
    QosHistory.KEEP_LAST,
    1,
    QosReliability.RELIABLE,
    QosDurability.TRANSIENT_LOCAL,
    _MAX,
    _MAX,
    QosLiveliness.AUTOMATIC,
    _MAX,
    False,
)
LATCHED_QOS_YAML = (
    "- history: 1\n  depth: 1\n  reliability: 1\n  durability: 1\n"
    "  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n"
    "  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n"
    "  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n"
    "  avoid_ros_namespace_conventions: false"
)
_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}


@dataclass(frozen=True)
class Channel:
    """A topic a writer creates: its type (``pkg/msg/Type``) and whether it is latched."""

    topic: str
    typename: str
    latched: bool = False


@dataclass
class WriteReport:
    """What a writer wrote: messages per topic, bytes on disk and wall time."""

    path: Path
    counts: dict[str, int] = field(default_factory=dict)
    bytes: int = 0
    seconds: float = 0.0

    @property
    def messages(self) -> int:
        return sum(self.counts.values())


Builder = Callable[[Scenario, int, PerceptionStep], Any]


def _ros2_plan(cfg: ScenarioConfig, flavour: Flavour) -> list[tuple[Channel, Builder]]:
    det_topic = DETECTIONS_TOPIC if flavour == "autoware" else VISION_DETECTIONS_TOPIC
    kp_topic = KEYPOINTS_TOPIC if flavour == "autoware" else VISION_KEYPOINTS_TOPIC
    det: tuple[Channel, Builder] = (
        (
            Channel(det_topic, "autoware_perception_msgs/msg/DetectedObjects"),
            lambda s, i, p: m2.detected_objects(p, cfg.pos_sigma_m, cfg.yaw_sigma_rad),
        )
        if flavour == "autoware"
        else (
            Channel(det_topic, "vision_msgs/msg/Detection3DArray"),
            lambda s, i, p: m2.detection3d_array(p),
        )
    )
    plan: list[tuple[Channel, Builder]] = [
        (
            Channel(TF_STATIC_TOPIC, "tf2_msgs/msg/TFMessage", latched=True),
            lambda s, i, p: m2.tf_static(int(s.t_ns[0])) if i == 0 else None,
        ),
        (Channel(TF_TOPIC, "tf2_msgs/msg/TFMessage"), lambda s, i, p: m2.tf(s, i)),
        (Channel(ODOM_TOPIC, "nav_msgs/msg/Odometry"), lambda s, i, p: m2.odometry(s, i)),
        det,
        (
            Channel(kp_topic, "silm_msgs/msg/KeypointsArray"),
            lambda s, i, p: m2.keypoints_array(p, det_topic),
        ),
        (
            Channel(GT_TOPIC, "autoware_perception_msgs/msg/TrackedObjects"),
            lambda s, i, p: m2.tracked_objects(s, i),
        ),
    ]
    if cfg.pointcloud:
        plan.append(
            (
                Channel(POINTS_TOPIC, "sensor_msgs/msg/PointCloud2"),
                lambda s, i, p: m2.pointcloud2(s, i),
            )
        )
    return plan


def _ros1_plan(cfg: ScenarioConfig) -> list[tuple[Channel, Builder]]:
    plan: list[tuple[Channel, Builder]] = [
        (
            Channel(TF_STATIC_TOPIC, "tf2_msgs/msg/TFMessage", latched=True),
            lambda s, i, p: m1.tf_static_ros1(int(s.t_ns[0])) if i == 0 else None,
        ),
        (Channel(TF_TOPIC, "tf2_msgs/msg/TFMessage"), lambda s, i, p: m1.tf(s, i)),
        (Channel("/odom", "nav_msgs/msg/Odometry"), lambda s, i, p: m1.odometry(s, i)),
        (
            Channel("/detections", "vision_msgs/msg/Detection3DArray"),
            lambda s, i, p: m1.detection3d_array(p),
        ),
        (
            Channel("/keypoints", "silm_msgs/msg/KeypointsArray"),
            lambda s, i, p: m1.keypoints_array(p, "/detections"),
        ),
        (
            Channel(GT_TOPIC, "vision_msgs/msg/Detection3DArray"),
            lambda s, i, p: m1.ground_truth(s, i),
        ),
    ]
    if cfg.pointcloud:
        raise ReplayError("the ROS 1 writer has no point-cloud channel; use mcap or rosbag2")
    return plan


def ros2_channels(cfg: ScenarioConfig, flavour: Flavour = "autoware") -> list[Channel]:
    """The channels :func:`write_mcap` / :func:`write_rosbag2` create, in order."""
    return [c for c, _ in _ros2_plan(cfg, flavour)]


def ros1_channels(cfg: ScenarioConfig) -> list[Channel]:
    """The channels :func:`write_ros1_bag` creates, in order."""
    return [c for c, _ in _ros1_plan(cfg)]


def _records(
    sc: Scenario, plan: list[tuple[Channel, Builder]], serialize: Callable[[Any, str], memoryview]
) -> Iterator[tuple[int, int, bytes]]:
    """(channel index, log time ns, serialised message), in time order."""
    for p in sc.perception():
        t_ns = int(sc.t_ns[p.step])
        for idx, (chan, build) in enumerate(plan):
            msg = build(sc, p.step, p)
            if msg is not None:
                yield idx, t_ns, bytes(serialize(msg, chan.typename))


def _io_error(path: Path, err: Exception) -> ReplayError:
    return ReplayError(f"Could not write {path}: {err}")


def write_mcap(
    sc: Scenario,
    path: Path | str,
    *,
    flavour: Flavour = "autoware",
    compression: str = "zstd",
    chunk_size: int = 4 * 1024 * 1024,
) -> WriteReport:
    """Write the scenario as an MCAP file (``ros2`` profile, ``cdr`` messages, ``ros2msg`` schemas).

    Args:
        sc: the scenario.
        path: output file (overwritten).
        flavour: ``autoware`` (DetectedObjects) or ``vision`` (vision_msgs Detection3DArray).
        compression: chunk compression, ``zstd``, ``lz4`` or ``none``.
        chunk_size: bytes per chunk before compression.

    Raises:
        ReplayError: the file cannot be written.
    """
    path = Path(path)
    store = ros2_typestore()
    plan = _ros2_plan(sc.config, flavour)
    report = WriteReport(path=path, counts={c.topic: 0 for c, _ in plan})
    start = time.perf_counter()
    try:
        with path.open("wb") as f:
            w = Writer(f, chunk_size=chunk_size, compression=_COMPRESSION[compression])
            w.start(profile="ros2", library=MCAP_LIBRARY)
            ids = []
            for chan, _ in plan:
                sid = w.register_schema(
                    chan.typename, "ros2msg", msgdef_text(chan.typename, 2).encode()
                )
                meta = {"offered_qos_profiles": LATCHED_QOS_YAML} if chan.latched else {}
                ids.append(w.register_channel(chan.topic, "cdr", sid, meta))
            seq = [0] * len(plan)
            for idx, t_ns, raw in _records(sc, plan, store.serialize_cdr):
                w.add_message(
                    ids[idx], log_time=t_ns, data=raw, publish_time=t_ns, sequence=seq[idx]
                )
                seq[idx] += 1
            w.finish()
    except OSError as err:
        raise _io_error(path, err) from None
    report.counts = {c.topic: n for (c, _), n in zip(plan, seq, strict=True)}
    report.bytes = path.stat().st_size
    report.seconds = time.perf_counter() - start
    return report


def write_rosbag2(
    sc: Scenario,
    path: Path | str,
    *,
    flavour: Flavour = "autoware",
    compression: Literal["none", "message", "file"] = "none",
) -> WriteReport:
    """Write the scenario as a rosbag2 directory (sqlite3 storage, version 9).

    Args:
        sc: the scenario.
        path: output directory (must not exist).
        flavour: as in :func:`write_mcap`.
        compression: rosbag2 zstd compression mode (``message`` keeps a plain
            sqlite3 file with compressed rows).

    Raises:
        ReplayError: ``path`` exists or cannot be written.
    """
    path = Path(path)
    store = ros2_typestore()
    plan = _ros2_plan(sc.config, flavour)
    counts = [0] * len(plan)
    start = time.perf_counter()
    try:
        w = Ros2Writer(path, version=9)
        if compression != "none":
            mode = CompressionMode.MESSAGE if compression == "message" else CompressionMode.FILE
            w.set_compression(mode, CompressionFormat.ZSTD)
        with w:
            conns = [
                w.add_connection(
                    c.topic,
                    c.typename,
                    typestore=store,
                    offered_qos_profiles=[LATCHED_QOS] if c.latched else [],
                )
                for c, _ in plan
            ]
            for idx, t_ns, raw in _records(sc, plan, store.serialize_cdr):
                w.write(conns[idx], t_ns, raw)
                counts[idx] += 1
    except Exception as err:  # rosbags WriterError, OSError, sqlite3 errors
        raise _io_error(path, err) from None
    size = sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    return WriteReport(
        path=path,
        counts={c.topic: n for (c, _), n in zip(plan, counts, strict=True)},
        bytes=size,
        seconds=time.perf_counter() - start,
    )


def write_ros1_bag(
    sc: Scenario, path: Path | str, *, compression: Literal["none", "lz4", "bz2"] = "none"
) -> WriteReport:
    """Write the scenario as a ROS 1 bag (``vision_msgs`` Noetic, see :mod:`messages_ros1`).

    Args:
        sc: the scenario.
        path: output file (must not exist).
        compression: chunk compression.

    Raises:
        ReplayError: ``path`` exists or cannot be written, or the config asks for a point cloud.
    """
    path = Path(path)
    store = ros1_typestore()
    plan = _ros1_plan(sc.config)
    counts = [0] * len(plan)
    start = time.perf_counter()
    try:
        w = Ros1Writer(path)
        if compression != "none":
            w.set_compression(Ros1Writer.CompressionFormat[compression.upper()])
        with w:
            conns = [
                w.add_connection(
                    c.topic,
                    c.typename,
                    typestore=store,
                    callerid="/silm_generate",
                    latching=1 if c.latched else None,
                )
                for c, _ in plan
            ]
            for idx, t_ns, raw in _records(sc, plan, store.serialize_ros1):
                w.write(conns[idx], t_ns, raw)
                counts[idx] += 1
    except ReplayError:
        raise
    except Exception as err:  # rosbags WriterError, OSError
        raise _io_error(path, err) from None
    return WriteReport(
        path=path,
        counts={c.topic: n for (c, _), n in zip(plan, counts, strict=True)},
        bytes=path.stat().st_size,
        seconds=time.perf_counter() - start,
    )


def export_npz(sc: Scenario, path: Path | str) -> Path:
    """Ground truth per agent (map frame) as an ``.npz``.

    Arrays (A agents in id order, S steps, 9 keypoints): ``t_ns [S]``,
    ``agent_id [A]``, ``agent_class [A]`` (tracking.AgentClass), ``xy_m [A,S,2]``,
    ``yaw_rad [A,S]``, ``size_m [A,3]`` (length, width, height),
    ``keypoints_xyz_m [A,S,9,3]``, ``keypoints_conf [A,S,9]`` (1 where valid),
    ``valid [A,S]``, ``ego_xy_m [S,2]``, ``ego_yaw_rad [S]``; plus ``cue_lead_s [A]``,
    ``steer_rad [A,S]`` and ``head_yaw_rad [A,S]`` (the cues' true values).
    """
    path = Path(path)
    ids = sorted(sc.agents)
    row = {a: j for j, a in enumerate(ids)}
    n_a, n_s = len(ids), sc.steps
    valid = np.zeros((n_a, n_s), dtype=bool)
    xy = np.zeros((n_a, n_s, 2))
    vel = np.zeros((n_a, n_s, 2))
    yaw, steer, head = (np.zeros((n_a, n_s)) for _ in range(3))
    kps = np.zeros((n_a, n_s, 9, 3))
    slots, steps = np.nonzero(sc.valid)
    rows = np.array([row[int(a)] for a in sc.slot_agent[slots, steps]], dtype=np.int64)
    valid[rows, steps] = True
    xy[rows, steps] = sc.xy_m[slots, steps]
    vel[rows, steps] = sc.vel_xy_mps[slots, steps]
    yaw[rows, steps] = sc.yaw_rad[slots, steps]
    steer[rows, steps] = sc.steer_rad[slots, steps]
    head[rows, steps] = sc.head_yaw_rad[slots, steps]
    kps[rows, steps] = sc.keypoints_xyz_m[slots, steps]
    info = [sc.agents[a] for a in ids]
    try:
        np.savez_compressed(
            path,
            t_ns=sc.t_ns,
            agent_id=np.array(ids, dtype=np.int64),
            agent_class=np.array([int(i.agent_class) for i in info], dtype=np.int64),
            xy_m=xy,
            yaw_rad=yaw,
            size_m=np.array([(i.length_m, i.width_m, i.height_m) for i in info]).reshape(-1, 3),
            keypoints_xyz_m=kps,
            keypoints_conf=valid[..., None] * np.ones(9),
            valid=valid,
            ego_xy_m=sc.ego_xy_m,
            ego_yaw_rad=sc.ego_yaw_rad,
            cue_lead_s=np.array([i.lead_s for i in info]),
            vel_xy_mps=vel,
            steer_rad=steer,
            head_yaw_rad=head,
        )
    except OSError as err:
        raise _io_error(path, err) from None
    return path
