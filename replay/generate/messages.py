"""ROS 2 messages of a generated scenario, built with :func:`replay.msgs.ros2_typestore` types.

Conventions written into the logs:

* detections (``DetectedObjects`` or ``vision_msgs`` ``Detection3DArray``) in
  ``base_link``, no track ids; keypoints (``silm_msgs/KeypointsArray``) with the
  same stamp, ``detection_index`` = index in that message's array;
* ground truth ``TrackedObjects`` in ``map``; ``object_id`` is the agent id as
  :func:`agent_uuid` (``b"silmgen\\0"`` + the id as 8 big-endian bytes), the
  twist is in the object's own frame (x forward) as Autoware has it;
* ``nav_msgs/Odometry`` ``map -> base_link`` (twist in ``base_link``), ``/tf``
  ``map -> base_link`` each step, ``/tf_static`` ``base_link -> lidar`` once.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from replay.generate.perception import LIDAR_HEIGHT_M, LIDAR_X_M, PerceptionStep, pointcloud
from replay.generate.scenario import Scenario
from replay.msgs import ros2_typestore
from tracking.types import CLASS_TO_VISION_MSGS, Detection

T = ros2_typestore().types
AW = "autoware_perception_msgs/msg/"
UUID_PREFIX = b"silmgen\x00"
POS_COV = np.zeros(36)
VISION_CLASS_OF_LABEL = {1: "car", 2: "truck", 6: "cyclist", 7: "pedestrian", 0: "unknown"}


def agent_uuid(agent_id: int) -> np.ndarray:
    """16-byte UUID of an agent: ``b"silmgen\\0"`` followed by the id, big-endian."""
    return np.frombuffer(
        UUID_PREFIX + int(agent_id).to_bytes(8, "big", signed=True), dtype=np.uint8
    ).copy()


def stamp(t_ns: int) -> Any:
    return T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)


def header(t_ns: int, frame_id: str) -> Any:
    return T["std_msgs/msg/Header"](stamp=stamp(t_ns), frame_id=frame_id)


def pose(x: float, y: float, z: float, yaw: float) -> Any:
    return T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=x, y=y, z=z),
        orientation=T["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
        ),
    )


def _cov(diag: tuple[float, ...]) -> np.ndarray:
    c = np.zeros(36)
    c[::7] = diag
    return c


def _twist(vx: float, wz: float, cov: np.ndarray) -> Any:
    v3 = T["geometry_msgs/msg/Vector3"]
    return T["geometry_msgs/msg/TwistWithCovariance"](
        twist=T["geometry_msgs/msg/Twist"](
            linear=v3(x=vx, y=0.0, z=0.0), angular=v3(x=0.0, y=0.0, z=wz)
        ),
        covariance=cov,
    )


def _shape(length: float, width: float, height: float) -> Any:
    return T[AW + "Shape"](
        type=0,
        footprint=T["geometry_msgs/msg/Polygon"](points=[]),
        dimensions=T["geometry_msgs/msg/Vector3"](x=length, y=width, z=height),
    )


def detected_objects(p: PerceptionStep, pos_sigma_m: float, yaw_sigma_rad: float) -> Any:
    """Autoware ``DetectedObjects`` (``base_link``) of one perception step."""
    cov = _cov((pos_sigma_m**2, pos_sigma_m**2, 0.01, 0.0, 0.0, yaw_sigma_rad**2))
    zero_twist = _twist(0.0, 0.0, POS_COV)
    objs = []
    for det, label in zip(p.frame.detections, p.labels, strict=True):
        kin = T[AW + "DetectedObjectKinematics"](
            pose_with_covariance=T["geometry_msgs/msg/PoseWithCovariance"](
                pose=pose(det.x_m, det.y_m, det.z_m, det.yaw_rad), covariance=cov
            ),
            has_position_covariance=True,
            orientation_availability=2,
            twist_with_covariance=zero_twist,
            has_twist=False,
            has_twist_covariance=False,
        )
        objs.append(
            T[AW + "DetectedObject"](
                existence_probability=det.score,
                classification=[T[AW + "ObjectClassification"](label=label, probability=det.score)],
                kinematics=kin,
                shape=_shape(det.length_m, det.width_m, det.height_m),
            )
        )
    return T[AW + "DetectedObjects"](header=header(p.frame.t_ns, p.frame.frame_id), objects=objs)


def detection3d_array(p: PerceptionStep) -> Any:
    """``vision_msgs`` ROS 2 ``Detection3DArray`` (``base_link``, string class ids, no ids)."""
    dets = []
    hdr = header(p.frame.t_ns, p.frame.frame_id)
    for det, label in zip(p.frame.detections, p.labels, strict=True):
        box_pose = pose(det.x_m, det.y_m, det.z_m, det.yaw_rad)
        cls = VISION_CLASS_OF_LABEL.get(label, CLASS_TO_VISION_MSGS[det.agent_class])
        hyp = T["vision_msgs/msg/ObjectHypothesisWithPose"](
            hypothesis=T["vision_msgs/msg/ObjectHypothesis"](class_id=cls, score=det.score),
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=box_pose, covariance=POS_COV),
        )
        dets.append(
            T["vision_msgs/msg/Detection3D"](
                header=hdr,
                results=[hyp],
                bbox=T["vision_msgs/msg/BoundingBox3D"](
                    center=box_pose,
                    size=T["geometry_msgs/msg/Vector3"](
                        x=det.length_m, y=det.width_m, z=det.height_m
                    ),
                ),
                id="",
            )
        )
    return T["vision_msgs/msg/Detection3DArray"](header=hdr, detections=dets)


def agent_keypoints(index: int, det: Detection, types: dict[str, Any] = T) -> Any:
    """``silm_msgs/AgentKeypoints`` of the detection at ``index`` (ROS 1 or 2 types)."""
    kp = det.keypoints
    assert kp is not None
    point = types["geometry_msgs/msg/Point"]
    return types["silm_msgs/msg/AgentKeypoints"](
        detection_index=index,
        category=int(det.agent_class),
        points=[point(x=float(x), y=float(y), z=float(z)) for x, y, z in kp.xyz_m],
        confidence=kp.confidence.astype(np.float32),
        derived=kp.derived,
    )


def keypoints_array(p: PerceptionStep, detections_topic: str) -> Any:
    """``silm_msgs/KeypointsArray`` of one perception step."""
    agents = [
        agent_keypoints(i, d) for i, d in enumerate(p.frame.detections) if d.keypoints is not None
    ]
    return T["silm_msgs/msg/KeypointsArray"](
        header=header(p.frame.t_ns, p.frame.frame_id),
        detections_topic=detections_topic,
        agents=agents,
    )


def tracked_objects(sc: Scenario, step: int) -> Any:
    """Ground truth ``TrackedObjects`` in ``map``: every agent present at ``step``."""
    cov = _cov((1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4))
    accel = T["geometry_msgs/msg/AccelWithCovariance"](
        accel=T["geometry_msgs/msg/Accel"](
            linear=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
            angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
        ),
        covariance=POS_COV,
    )
    objs = []
    for slot in np.flatnonzero(sc.valid[:, step]):
        info = sc.agents[int(sc.slot_agent[slot, step])]
        x, y = sc.xy_m[slot, step]
        speed = float(sc.speed_mps[slot, step])
        kin = T[AW + "TrackedObjectKinematics"](
            pose_with_covariance=T["geometry_msgs/msg/PoseWithCovariance"](
                pose=pose(float(x), float(y), 0.5 * info.height_m, float(sc.yaw_rad[slot, step])),
                covariance=cov,
            ),
            orientation_availability=2,
            twist_with_covariance=_twist(speed, float(sc.yaw_rate_rps[slot, step]), cov),
            acceleration_with_covariance=accel,
            is_stationary=speed < 0.1,
        )
        objs.append(
            T[AW + "TrackedObject"](
                object_id=T["unique_identifier_msgs/msg/UUID"](uuid=agent_uuid(info.agent_id)),
                existence_probability=1.0,
                classification=[T[AW + "ObjectClassification"](label=info.label, probability=1.0)],
                kinematics=kin,
                shape=_shape(info.length_m, info.width_m, info.height_m),
            )
        )
    return T[AW + "TrackedObjects"](header=header(int(sc.t_ns[step]), "map"), objects=objs)


def odometry(sc: Scenario, step: int) -> Any:
    """Ego ``nav_msgs/Odometry``: pose ``map -> base_link``, twist in ``base_link``."""
    x, y = sc.ego_xy_m[step]
    cov = _cov((0.01, 0.01, 0.01, 1e-4, 1e-4, 1e-3))
    return T["nav_msgs/msg/Odometry"](
        header=header(int(sc.t_ns[step]), "map"),
        child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=pose(float(x), float(y), 0.0, float(sc.ego_yaw_rad[step])), covariance=cov
        ),
        twist=_twist(float(sc.ego_speed_mps[step]), float(sc.ego_yaw_rate_rps[step]), cov),
    )


def transform(
    t_ns: int,
    parent: str,
    child: str,
    x: float,
    y: float,
    z: float,
    yaw: float,
    types: dict[str, Any] = T,
    **hdr: Any,
) -> Any:
    """A ``geometry_msgs/TransformStamped`` ``parent -> child`` (ROS 1 or 2 types)."""
    v3, q = types["geometry_msgs/msg/Vector3"], types["geometry_msgs/msg/Quaternion"]
    return types["geometry_msgs/msg/TransformStamped"](
        header=types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9),
            frame_id=parent,
            **hdr,
        ),
        child_frame_id=child,
        transform=types["geometry_msgs/msg/Transform"](
            translation=v3(x=x, y=y, z=z),
            rotation=q(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)),
        ),
    )


def tf(sc: Scenario, step: int) -> Any:
    """``/tf``: ``map -> base_link`` at ``step``."""
    x, y = sc.ego_xy_m[step]
    return T["tf2_msgs/msg/TFMessage"](
        transforms=[
            transform(
                int(sc.t_ns[step]),
                "map",
                "base_link",
                float(x),
                float(y),
                0.0,
                float(sc.ego_yaw_rad[step]),
            )
        ]
    )


def tf_static(t_ns: int, types: dict[str, Any] = T, **hdr: Any) -> Any:
    """``/tf_static``: ``base_link -> lidar`` (ROS 1 or 2 types)."""
    return types["tf2_msgs/msg/TFMessage"](
        transforms=[
            transform(t_ns, "base_link", "lidar", LIDAR_X_M, 0.0, LIDAR_HEIGHT_M, 0.0, types, **hdr)
        ]
    )


def pointcloud2(sc: Scenario, step: int) -> Any:
    """Synthetic lidar ``sensor_msgs/PointCloud2`` in ``lidar``: x, y, z, intensity float32."""
    pts = pointcloud(sc, step)
    field = T["sensor_msgs/msg/PointField"]
    fields = [
        field(name=n, offset=4 * i, datatype=7, count=1)
        for i, n in enumerate(("x", "y", "z", "intensity"))
    ]
    return T["sensor_msgs/msg/PointCloud2"](
        header=header(int(sc.t_ns[step]), "lidar"),
        height=1,
        width=len(pts),
        fields=fields,
        is_bigendian=False,
        point_step=16,
        row_step=16 * len(pts),
        data=pts.view(np.uint8).reshape(-1),
        is_dense=True,
    )
