"""ROS 1 (Noetic) messages of a generated scenario, built with :func:`replay.msgs.ros1_typestore`.

* ``/detections``: ``vision_msgs/Detection3DArray`` in ``base_link``; each
  detection has one ``ObjectHypothesisWithPose`` whose integer ``id`` is the
  class under :data:`ROS1_CLASS_MAP` (1 car — every vehicle, 2 pedestrian,
  3 cyclist; ``tracking.parse_class_map(ROS1_CLASS_MAP)`` reads it).
* ``/keypoints``: ``silm_msgs/KeypointsArray`` (ROS 1 definitions), indexes into
  ``/detections``' ``detections`` array of the same stamp.
* ``/ground_truth/objects``: ``vision_msgs/Detection3DArray`` in ``map``; Noetic's
  ``Detection3D`` has no id field, so each detection's own ``header.seq`` carries
  the agent id (its ``header.frame_id`` is ``map``); class as in ``/detections``,
  score 1.
* ``/odom`` (``nav_msgs/Odometry``), ``/tf`` and ``/tf_static`` as in ROS 2.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from replay.generate.messages import agent_keypoints, tf_static, transform
from replay.generate.perception import PerceptionStep
from replay.generate.scenario import Scenario
from replay.msgs import ros1_typestore
from tracking.types import AgentClass

T = ros1_typestore().types
ROS1_CLASS_MAP = "1=car,2=pedestrian,3=cyclist"
ROS1_CLASS_ID: dict[AgentClass, int] = {
    AgentClass.UNKNOWN: 0,
    AgentClass.VEHICLE: 1,
    AgentClass.PEDESTRIAN: 2,
    AgentClass.CYCLIST: 3,
}
EMPTY_COV = np.zeros(36)


def header(seq: int, t_ns: int, frame_id: str) -> Any:
    return T["std_msgs/msg/Header"](
        seq=seq,
        stamp=T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9),
        frame_id=frame_id,
    )


def pose(x: float, y: float, z: float, yaw: float) -> Any:
    return T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=x, y=y, z=z),
        orientation=T["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
        ),
    )


def _empty_cloud(hdr: Any) -> Any:
    return T["sensor_msgs/msg/PointCloud2"](
        header=hdr,
        height=0,
        width=0,
        fields=[],
        is_bigendian=False,
        point_step=0,
        row_step=0,
        data=np.zeros(0, dtype=np.uint8),
        is_dense=True,
    )


def _detection(
    hdr: Any,
    cls_id: int,
    score: float,
    x: float,
    y: float,
    z: float,
    yaw: float,
    size: tuple[float, float, float],
) -> Any:
    box_pose = pose(x, y, z, yaw)
    hyp = T["vision_msgs/msg/ObjectHypothesisWithPose"](
        id=cls_id,
        score=score,
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=box_pose, covariance=EMPTY_COV),
    )
    return T["vision_msgs/msg/Detection3D"](
        header=hdr,
        results=[hyp],
        bbox=T["vision_msgs/msg/BoundingBox3D"](
            center=box_pose, size=T["geometry_msgs/msg/Vector3"](x=size[0], y=size[1], z=size[2])
        ),
        source_cloud=_empty_cloud(hdr),
    )


def detection3d_array(p: PerceptionStep) -> Any:
    """``/detections`` of one perception step (``base_link``)."""
    hdr = header(p.step, p.frame.t_ns, p.frame.frame_id)
    dets = [
        _detection(
            hdr,
            ROS1_CLASS_ID[d.agent_class],
            d.score,
            d.x_m,
            d.y_m,
            d.z_m,
            d.yaw_rad,
            (d.length_m, d.width_m, d.height_m),
        )
        for d in p.frame.detections
    ]
    return T["vision_msgs/msg/Detection3DArray"](header=hdr, detections=dets)


def keypoints_array(p: PerceptionStep, detections_topic: str = "/detections") -> Any:
    """``/keypoints`` of one perception step."""
    agents = [
        agent_keypoints(i, d, T)
        for i, d in enumerate(p.frame.detections)
        if d.keypoints is not None
    ]
    return T["silm_msgs/msg/KeypointsArray"](
        header=header(p.step, p.frame.t_ns, p.frame.frame_id),
        detections_topic=detections_topic,
        agents=agents,
    )


def ground_truth(sc: Scenario, step: int) -> Any:
    """``/ground_truth/objects`` in ``map``; agent id in each detection's ``header.seq``."""
    t_ns = int(sc.t_ns[step])
    dets = []
    for slot in np.flatnonzero(sc.valid[:, step]):
        info = sc.agents[int(sc.slot_agent[slot, step])]
        x, y = sc.xy_m[slot, step]
        dets.append(
            _detection(
                header(info.agent_id, t_ns, "map"),
                ROS1_CLASS_ID[info.agent_class],
                1.0,
                float(x),
                float(y),
                0.5 * info.height_m,
                float(sc.yaw_rad[slot, step]),
                (info.length_m, info.width_m, info.height_m),
            )
        )
    return T["vision_msgs/msg/Detection3DArray"](header=header(step, t_ns, "map"), detections=dets)


def odometry(sc: Scenario, step: int) -> Any:
    """``/odom``: pose ``map -> base_link``, twist in ``base_link``."""
    x, y = sc.ego_xy_m[step]
    v3 = T["geometry_msgs/msg/Vector3"]
    twist = T["geometry_msgs/msg/Twist"](
        linear=v3(x=float(sc.ego_speed_mps[step]), y=0.0, z=0.0),
        angular=v3(x=0.0, y=0.0, z=float(sc.ego_yaw_rate_rps[step])),
    )
    return T["nav_msgs/msg/Odometry"](
        header=header(step, int(sc.t_ns[step]), "map"),
        child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=pose(float(x), float(y), 0.0, float(sc.ego_yaw_rad[step])), covariance=EMPTY_COV
        ),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=EMPTY_COV),
    )


def tf(sc: Scenario, step: int) -> Any:
    """``/tf``: ``map -> base_link``."""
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
                T,
                seq=step,
            )
        ]
    )


def tf_static_ros1(t_ns: int) -> Any:
    """``/tf_static``: ``base_link -> lidar``."""
    return tf_static(t_ns, T, seq=0)
