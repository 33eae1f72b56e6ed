"""Tracks, predictions, metrics and markers → ROS message objects (frame ``map``).

* ``/silm/tracks``: autoware ``TrackedObjects``; one object per confirmed track
  at the prediction time, UUID ``b"silm" + track_id`` (big-endian, 12 bytes).
* ``/silm/predictions``: autoware ``PredictedObjects``; per agent the M modes
  as ``PredictedPath``s, most probable first. A path starts at the agent's
  position at the prediction time and holds the F future points after it,
  ``time_step`` apart; ``confidence`` is the mode probability.
* ``/silm/metrics``: ``silm_msgs/PredictionMetrics`` for the prediction time.
* ``/silm/markers``: ``visualization_msgs/MarkerArray``; one LINE_LIST per
  agent (``id`` = track id) holding its M paths, each vertex coloured by its
  mode's confidence (blue → red, alpha from it).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from replay.encode.builder import Builder
from replay.encode.score_values import AgentScore, ClassScore
from tracking.types import AgentHistory, label_or_default

TRACKED = "autoware_perception_msgs/msg/TrackedObjects"
PREDICTED = "autoware_perception_msgs/msg/PredictedObjects"
METRICS = "silm_msgs/msg/PredictionMetrics"
MARKERS = "visualization_msgs/msg/MarkerArray"
FRAME = "map"


def uuid_bytes(track_id: int) -> bytes:
    """The 16-byte UUID the output uses for a track id."""
    return b"silm" + int(track_id).to_bytes(12, "big", signed=False)


def _time(b: Builder, t_ns: int, duration: bool = False) -> Any:
    name = "builtin_interfaces/msg/Duration" if duration else "builtin_interfaces/msg/Time"
    return b.new(name, sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))


def header(b: Builder, t_ns: int, frame_id: str = FRAME) -> Any:
    """``std_msgs/Header`` at ``t_ns`` in ``frame_id``."""
    return b.new("std_msgs/msg/Header", stamp=_time(b, t_ns), frame_id=frame_id)


def _pose(b: Builder, x: float, y: float, z: float, yaw: float) -> Any:
    return b.new(
        "geometry_msgs/msg/Pose",
        position=b.new("geometry_msgs/msg/Point", x=float(x), y=float(y), z=float(z)),
        orientation=b.new(
            "geometry_msgs/msg/Quaternion",
            x=0.0,
            y=0.0,
            z=math.sin(yaw / 2.0),
            w=math.cos(yaw / 2.0),
        ),
    )


def _uuid(b: Builder, track_id: int) -> Any:
    return b.new(
        "unique_identifier_msgs/msg/UUID", uuid=np.frombuffer(uuid_bytes(track_id), np.uint8)
    )


def _classification(b: Builder, h: AgentHistory) -> list[Any]:
    """The history's fine label (else its class's), probability 1."""
    return [
        b.new(
            "autoware_perception_msgs/msg/ObjectClassification",
            label=label_or_default(h.label, h.agent_class),
            probability=1.0,
        )
    ]


def tracks_msg(
    b: Builder,
    t_ns: int,
    histories: Sequence[AgentHistory],
    *,
    frame: str = FRAME,
    existence: Mapping[int, float] | None = None,
) -> Any:
    """TrackedObjects from the current step of each history (``existence``: track id ->
    existence probability, 1 where missing)."""
    objs = []
    for h in histories:
        if not h.valid[-1]:
            continue
        x, y = h.xy_m[-1]
        yaw = float(h.yaw_rad[-1])
        vx, vy = h.vel_mps[-1]
        c, s = math.cos(yaw), math.sin(yaw)
        twist = b.new(
            "geometry_msgs/msg/Twist",
            linear=b.new("geometry_msgs/msg/Vector3", x=c * vx + s * vy, y=-s * vx + c * vy, z=0.0),
        )  # map -> object frame (autoware twists are in the object frame)
        kin = b.new(
            "autoware_perception_msgs/msg/TrackedObjectKinematics",
            pose_with_covariance=b.new(
                "geometry_msgs/msg/PoseWithCovariance", pose=_pose(b, x, y, 0.0, yaw)
            ),
            orientation_availability=2,
            twist_with_covariance=b.new("geometry_msgs/msg/TwistWithCovariance", twist=twist),
        )
        shape = b.new(
            "autoware_perception_msgs/msg/Shape",
            type=0,
            dimensions=b.new(
                "geometry_msgs/msg/Vector3", x=h.size_m[0], y=h.size_m[1], z=h.size_m[2]
            ),
        )
        objs.append(
            b.new(
                "autoware_perception_msgs/msg/TrackedObject",
                object_id=_uuid(b, h.track_id),
                existence_probability=1.0 if existence is None else existence.get(h.track_id, 1.0),
                classification=_classification(b, h),
                kinematics=kin,
                shape=shape,
            )
        )
    return b.new(TRACKED, header=header(b, t_ns, frame), objects=objs)


def _path_poses(
    b: Builder, start: npt.NDArray[np.float64], xy: npt.NDArray[np.float64]
) -> list[Any]:
    pts = np.vstack([start[None, :], xy])  # [F+1, 2]
    d = np.diff(pts, axis=0)
    yaws = np.arctan2(d[:, 1], d[:, 0])
    yaws = np.concatenate([yaws[:1], yaws])
    return [_pose(b, p[0], p[1], 0.0, float(a)) for p, a in zip(pts, yaws, strict=True)]


def predictions_msg(
    b: Builder,
    t_ns: int,
    histories: Sequence[AgentHistory],
    xy_map: npt.NDArray[np.float64],
    probs: npt.NDArray[np.float64],
    dt_s: float,
    *,
    frame: str = FRAME,
    existence: Mapping[int, float] | None = None,
) -> Any:
    """PredictedObjects: ``xy_map`` [N, M, F, 2] and ``probs`` [N, M] for the N histories."""
    objs = []
    step = _time(b, round(dt_s * 1e9), duration=True)
    for i, h in enumerate(histories):
        start = np.asarray(h.xy_m[-1], dtype=np.float64)
        order = np.argsort(-probs[i])
        paths = [
            b.new(
                "autoware_perception_msgs/msg/PredictedPath",
                path=_path_poses(b, start, xy_map[i, m]),
                time_step=step,
                confidence=float(probs[i, m]),
            )
            for m in order[:10]  # PredictedPath[<=10]
        ]
        kin = b.new(
            "autoware_perception_msgs/msg/PredictedObjectKinematics",
            initial_pose_with_covariance=b.new(
                "geometry_msgs/msg/PoseWithCovariance",
                pose=_pose(b, start[0], start[1], 0.0, float(h.yaw_rad[-1])),
            ),
            predicted_paths=paths,
        )
        objs.append(
            b.new(
                "autoware_perception_msgs/msg/PredictedObject",
                object_id=_uuid(b, h.track_id),
                existence_probability=1.0 if existence is None else existence.get(h.track_id, 1.0),
                classification=_classification(b, h),
                kinematics=kin,
                shape=b.new(
                    "autoware_perception_msgs/msg/Shape",
                    type=0,
                    dimensions=b.new(
                        "geometry_msgs/msg/Vector3", x=h.size_m[0], y=h.size_m[1], z=h.size_m[2]
                    ),
                ),
            )
        )
    return b.new(PREDICTED, header=header(b, t_ns, frame), objects=objs)


def _class_metrics(b: Builder, s: ClassScore) -> Any:
    nan = float("nan")
    return b.new(
        "silm_msgs/msg/ClassMetrics",
        agent_class=s.agent_class,
        scored=s.scored,
        min_ade_m=s.min_ade_m if s.scored else nan,
        min_fde_m=s.min_fde_m if s.scored else nan,
        miss_rate=s.miss_rate if s.scored else nan,
    )


def metrics_msg(
    b: Builder,
    t_ns: int,
    horizon_ns: int,
    num_modes: int,
    miss_threshold_m: float,
    predicted: int,
    overall: ClassScore,
    per_class: Sequence[ClassScore],
    agents: Sequence[AgentScore],
    moving: tuple[ClassScore, Sequence[ClassScore]],
    *,
    frame: str = FRAME,
) -> Any:
    """PredictionMetrics for one prediction time (``moving``: overall and per class of the
    moving agents)."""
    uuid_is_msg = b.store.fielddefs["silm_msgs/msg/AgentMetrics"][1][0][1][0] != 3  # not ARRAY
    rows = []
    for a in agents:
        oid: Any = np.frombuffer(uuid_bytes(a.track_id), np.uint8)
        if uuid_is_msg:
            oid = b.new("unique_identifier_msgs/msg/UUID", uuid=oid)
        rows.append(
            b.new(
                "silm_msgs/msg/AgentMetrics",
                object_id=oid,
                track_id=a.track_id,
                agent_class=int(a.agent_class),
                min_ade_m=a.min_ade_m,
                min_fde_m=a.min_fde_m,
                miss=bool(a.miss),
                moving=bool(a.moving),
            )
        )
    return b.new(
        METRICS,
        header=header(b, t_ns, frame),
        horizon=_time(b, horizon_ns, duration=True),
        num_modes=num_modes,
        miss_threshold_m=miss_threshold_m,
        predicted=predicted,
        overall=_class_metrics(b, overall),
        per_class=[_class_metrics(b, s) for s in per_class],
        agents=rows,
        overall_moving=_class_metrics(b, moving[0]),
        per_class_moving=[_class_metrics(b, s) for s in moving[1]],
    )


def _colour(b: Builder, conf: float) -> Any:
    c = min(max(conf, 0.0), 1.0)
    return b.new(
        "std_msgs/msg/ColorRGBA",
        r=c,
        g=0.2 + 0.3 * (1 - abs(2 * c - 1)),
        b=1.0 - c,
        a=0.3 + 0.7 * c,
    )


def marker_points(
    start: npt.NDArray[np.float64], xy: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]:
    """[M * F * 2, 3] LINE_LIST vertices: for each mode, the F segments from ``start`` on."""
    m_count, f_count = xy.shape[0], xy.shape[1]
    path = np.concatenate([np.broadcast_to(start, (m_count, 1, 2)), xy], axis=1)  # [M, F+1, 2]
    seg = np.stack([path[:, :-1], path[:, 1:]], axis=2).reshape(m_count * f_count * 2, 2)
    return np.column_stack([seg, np.full(len(seg), 0.2)])


def markers_msg(
    b: Builder,
    t_ns: int,
    histories: Sequence[AgentHistory],
    xy_map: npt.NDArray[np.float64],
    probs: npt.NDArray[np.float64],
    lifetime_ns: int,
    *,
    frame: str = FRAME,
) -> Any:
    """MarkerArray: one LINE_LIST per agent (id = track id), vertex colours by mode confidence."""
    hdr = header(b, t_ns, frame)
    life = _time(b, lifetime_ns, duration=True)
    scale = b.new("geometry_msgs/msg/Vector3", x=0.15, y=0.0, z=0.0)
    ident = _pose(b, 0.0, 0.0, 0.0, 0.0)
    white = b.new("std_msgs/msg/ColorRGBA", r=1.0, g=1.0, b=1.0, a=1.0)
    per_mode = 2 * xy_map.shape[2]
    markers = []
    for i, h in enumerate(histories):
        verts = marker_points(np.asarray(h.xy_m[-1], dtype=np.float64), xy_map[i])
        pts = [
            b.new("geometry_msgs/msg/Point", x=float(p[0]), y=float(p[1]), z=float(p[2]))
            for p in verts
        ]
        cols = [
            _colour(b, float(probs[i, m])) for m in range(xy_map.shape[1]) for _ in range(per_mode)
        ]
        markers.append(
            b.new(
                "visualization_msgs/msg/Marker",
                header=hdr,
                ns="silm/predictions",
                id=int(h.track_id),
                type=5,
                action=0,
                pose=ident,
                scale=scale,
                color=white,
                lifetime=life,
                points=pts,
                colors=cols,
            )
        )
    return b.new(MARKERS, markers=markers)
