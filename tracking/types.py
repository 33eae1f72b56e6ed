"""Plain values shared by every room: detections, ego poses, tracks, histories.

Conventions used throughout the project:

* Time is integer nanoseconds (``t_ns``) in every log-facing value; float
  seconds appear only inside the filters and the model.
* Positions are metres, angles radians, speeds metres per second.
* ``map`` is the world frame (x east, y north, z up); ``base_link`` is the ego
  vehicle's body frame (x forward, y left, z up).
* Keypoints travel in the same frame as the position of the detection they
  belong to (the ``frame_id`` of the detection), and move with it through
  every frame change; see :mod:`tracking.keypoints` for their layout.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

NUM_KEYPOINTS = 9
"""Keypoints per agent, whatever its class (the K of the SILM paper)."""


class AgentClass(enum.IntEnum):
    """The one agent taxonomy of the project."""

    UNKNOWN = 0
    VEHICLE = 1
    PEDESTRIAN = 2
    CYCLIST = 3


class ObjectLabel(enum.IntEnum):
    """The fine label of an object: Autoware's ``ObjectClassification`` constants.

    Kept beside the coarse :class:`AgentClass` from decoding to output, so a truck
    stays a truck in ``/silm/`` messages; the filters use the class only.
    """

    UNKNOWN = 0
    CAR = 1
    TRUCK = 2
    BUS = 3
    TRAILER = 4
    MOTORCYCLE = 5
    BICYCLE = 6
    PEDESTRIAN = 7


# Autoware ``autoware_perception_msgs/ObjectClassification`` label constants.
AUTOWARE_LABELS: dict[int, str] = {
    0: "UNKNOWN",
    1: "CAR",
    2: "TRUCK",
    3: "BUS",
    4: "TRAILER",
    5: "MOTORCYCLE",
    6: "BICYCLE",
    7: "PEDESTRIAN",
}
AUTOWARE_TO_CLASS: dict[int, AgentClass] = {
    0: AgentClass.UNKNOWN,
    1: AgentClass.VEHICLE,
    2: AgentClass.VEHICLE,
    3: AgentClass.VEHICLE,
    4: AgentClass.VEHICLE,
    5: AgentClass.CYCLIST,
    6: AgentClass.CYCLIST,
    7: AgentClass.PEDESTRIAN,
}
CLASS_TO_AUTOWARE: dict[AgentClass, int] = {
    AgentClass.UNKNOWN: 0,
    AgentClass.VEHICLE: 1,
    AgentClass.PEDESTRIAN: 7,
    AgentClass.CYCLIST: 6,
}
"""The label of a class when the source gave none finer (VEHICLE → CAR, CYCLIST → BICYCLE)."""

# ``vision_msgs`` ROS 2 string ``class_id`` values seen in real stacks (lower-cased).
VISION_MSGS_TO_CLASS: dict[str, AgentClass] = {
    "unknown": AgentClass.UNKNOWN,
    "car": AgentClass.VEHICLE,
    "vehicle": AgentClass.VEHICLE,
    "truck": AgentClass.VEHICLE,
    "bus": AgentClass.VEHICLE,
    "trailer": AgentClass.VEHICLE,
    "van": AgentClass.VEHICLE,
    "pedestrian": AgentClass.PEDESTRIAN,
    "person": AgentClass.PEDESTRIAN,
    "cyclist": AgentClass.CYCLIST,
    "bicycle": AgentClass.CYCLIST,
    "bicyclist": AgentClass.CYCLIST,
    "motorcycle": AgentClass.CYCLIST,
    "motorcyclist": AgentClass.CYCLIST,
}
VISION_MSGS_TO_LABEL: dict[str, ObjectLabel] = {
    "unknown": ObjectLabel.UNKNOWN,
    "car": ObjectLabel.CAR,
    "vehicle": ObjectLabel.CAR,
    "van": ObjectLabel.CAR,
    "truck": ObjectLabel.TRUCK,
    "bus": ObjectLabel.BUS,
    "trailer": ObjectLabel.TRAILER,
    "pedestrian": ObjectLabel.PEDESTRIAN,
    "person": ObjectLabel.PEDESTRIAN,
    "cyclist": ObjectLabel.BICYCLE,
    "bicycle": ObjectLabel.BICYCLE,
    "bicyclist": ObjectLabel.BICYCLE,
    "motorcycle": ObjectLabel.MOTORCYCLE,
    "motorcyclist": ObjectLabel.MOTORCYCLE,
}
"""The same names → the fine label (each maps to its name's class in ``VISION_MSGS_TO_CLASS``)."""
CLASS_TO_VISION_MSGS: dict[AgentClass, str] = {
    AgentClass.UNKNOWN: "unknown",
    AgentClass.VEHICLE: "car",
    AgentClass.PEDESTRIAN: "pedestrian",
    AgentClass.CYCLIST: "cyclist",
}

# ApolloScape trajectory ``object_type``.
APOLLOSCAPE_TO_CLASS: dict[int, AgentClass] = {
    1: AgentClass.VEHICLE,  # small vehicle
    2: AgentClass.VEHICLE,  # big vehicle
    3: AgentClass.PEDESTRIAN,
    4: AgentClass.CYCLIST,  # motorcyclist or bicyclist
    5: AgentClass.UNKNOWN,  # other
}

# KITTI tracking ``type`` (DontCare rows are dropped before mapping).
KITTI_TO_CLASS: dict[str, AgentClass] = {
    "Car": AgentClass.VEHICLE,
    "Van": AgentClass.VEHICLE,
    "Truck": AgentClass.VEHICLE,
    "Tram": AgentClass.VEHICLE,
    "Pedestrian": AgentClass.PEDESTRIAN,
    "Person": AgentClass.PEDESTRIAN,
    "Person_sitting": AgentClass.PEDESTRIAN,
    "Cyclist": AgentClass.CYCLIST,
    "Misc": AgentClass.UNKNOWN,
}


class ClassMap(dict[int, AgentClass]):
    """Integer class id → class, and in ``labels`` the fine label each id's name gave.

    A plain ``dict[int, AgentClass]`` where a class map is asked for; the labels
    keep ``2=truck`` a TRUCK (:func:`class_labels`).
    """

    def __init__(
        self,
        classes: dict[int, AgentClass] | None = None,
        labels: dict[int, ObjectLabel] | None = None,
    ) -> None:
        super().__init__(classes or {})
        self.labels: dict[int, ObjectLabel] = dict(labels or {})


def class_labels(class_map: dict[int, AgentClass]) -> dict[int, ObjectLabel]:
    """Integer class id → fine label: a :class:`ClassMap`'s own, else each class's default."""
    own = class_map.labels if isinstance(class_map, ClassMap) else {}
    return {
        k: own.get(k, ObjectLabel(CLASS_TO_AUTOWARE[AgentClass(v)])) for k, v in class_map.items()
    }


def parse_class_map(text: str) -> ClassMap:
    """Parse ``"1=car,2=truck,3=pedestrian"`` into integer ids → classes (and labels).

    Raises:
        ValueError: an entry is not ``INT=NAME`` or names an unknown class.
    """
    out = ClassMap()
    for entry in filter(None, (e.strip() for e in text.split(","))):
        key, sep, name = entry.partition("=")
        if not sep or not key.strip().lstrip("-").isdigit():
            raise ValueError(f"class map entry {entry!r} is not of the form INT=NAME")
        cls = VISION_MSGS_TO_CLASS.get(name.strip().lower())
        if cls is None:
            known = ", ".join(sorted(VISION_MSGS_TO_CLASS))
            raise ValueError(f"class map entry {entry!r}: unknown class {name!r} (known: {known})")
        out[int(key)] = cls
        out.labels[int(key)] = VISION_MSGS_TO_LABEL[name.strip().lower()]
    return out


def label_or_default(label: int | None, agent_class: AgentClass) -> int:
    """The Autoware label to write: ``label``, else the class's (:data:`CLASS_TO_AUTOWARE`)."""
    return label if label is not None else CLASS_TO_AUTOWARE[AgentClass(agent_class)]


def _frozen_array(a: npt.ArrayLike, shape: tuple[int, ...], name: str) -> FloatArray:
    arr = np.array(a, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, slots=True, eq=False)
class Keypoints:
    """The 9 category-specific keypoints of one agent at one instant.

    Attributes:
        xyz_m: [9, 3] points in the frame of the owning detection (m).
        confidence: [9] in [0, 1]; 0 marks a point that was not seen.
        derived: True when the points were computed from the box and heading
            (geometric proxies) rather than observed.
    """

    xyz_m: FloatArray
    confidence: FloatArray
    derived: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "xyz_m", _frozen_array(self.xyz_m, (NUM_KEYPOINTS, 3), "xyz_m"))
        object.__setattr__(
            self, "confidence", _frozen_array(self.confidence, (NUM_KEYPOINTS,), "confidence")
        )


@dataclass(frozen=True, slots=True)
class Detection:
    """One detected object at one stamp, in the frame ``frame_id``.

    ``track_id`` is set only when the source already tracked the object
    (``TrackedObjects``); raw detections carry none.
    """

    t_ns: int
    frame_id: str
    x_m: float
    y_m: float
    z_m: float
    length_m: float
    width_m: float
    height_m: float
    yaw_rad: float
    agent_class: AgentClass
    score: float = 1.0
    vx_mps: float | None = None  # velocity in frame_id, if the source estimated it
    vy_mps: float | None = None
    keypoints: Keypoints | None = None
    track_id: int | None = None
    label: int | None = None  # ObjectLabel value, if the source gave one (else the class's)


@dataclass(frozen=True, slots=True)
class DetectionFrame:
    """All detections of one perception message (one stamp, one frame)."""

    t_ns: int
    frame_id: str
    detections: tuple[Detection, ...] = ()


@dataclass(frozen=True, slots=True)
class EgoPose:
    """Pose of ``child_frame_id`` (the ego, ``base_link``) in ``frame_id`` (``map``)."""

    t_ns: int
    x_m: float
    y_m: float
    z_m: float
    yaw_rad: float
    frame_id: str = "map"
    child_frame_id: str = "base_link"
    vx_mps: float | None = None  # in frame_id
    vy_mps: float | None = None


class TrackStatus(enum.IntEnum):
    """Life-cycle stage of a track."""

    TENTATIVE = 0
    CONFIRMED = 1
    COASTING = 2
    DELETED = 3


@dataclass(frozen=True, slots=True)
class TrackState:
    """A track's estimate at one stamp, in ``map``."""

    t_ns: int
    x_m: float
    y_m: float
    vx_mps: float
    vy_mps: float
    yaw_rad: float
    length_m: float
    width_m: float
    height_m: float
    z_m: float = 0.0
    yaw_rate_rps: float = 0.0
    keypoints: Keypoints | None = None  # in map
    position_cov_m2: tuple[float, float, float] = (0.0, 0.0, 0.0)  # xx, xy, yy
    updated: bool = True  # False for a coasted (predicted-only) step
    # Full filter covariance of (x, y, vx, vy) in map, row-major 4x4 (m, m/s);
    # empty when the producer kept none. The RTS smoother needs it.
    state_cov: tuple[float, ...] = ()


@dataclass(frozen=True, slots=True)
class Track:
    """One tracked agent: its id, class, stage and the states so far (oldest first).

    ``label`` is the fine :class:`ObjectLabel` value its detections voted for (None: the
    class's default).
    """

    track_id: int
    agent_class: AgentClass
    status: TrackStatus
    states: tuple[TrackState, ...] = field(default=())
    label: int | None = None

    @property
    def last(self) -> TrackState:
        return self.states[-1]


@dataclass(frozen=True, slots=True, eq=False)
class AgentHistory:
    """A fixed-rate window of one agent ending at ``t_ns`` (the current step), in ``map``.

    Step ``i`` of ``T`` is at ``t_ns - (T - 1 - i) * dt_s``. Invalid steps
    (``valid[i] == False``) hold zeros and must not be read.

    Attributes:
        xy_m: [T, 2] positions.
        vel_mps: [T, 2] velocities.
        yaw_rad: [T] headings.
        valid: [T] validity mask.
        keypoints_xyz_m: [T, 9, 3] keypoints in map.
        keypoints_conf: [T, 9] keypoint confidences (0 where none came).
        size_m: [3] length, width, height at the current step.
        label: the fine :class:`ObjectLabel` value of the track (None: the class's default).
    """

    track_id: int
    agent_class: AgentClass
    t_ns: int
    dt_s: float
    xy_m: FloatArray
    vel_mps: FloatArray
    yaw_rad: FloatArray
    valid: BoolArray
    keypoints_xyz_m: FloatArray
    keypoints_conf: FloatArray
    size_m: FloatArray
    keypoints_derived: bool = False
    label: int | None = None

    def __post_init__(self) -> None:
        t = len(self.valid)
        shapes = {
            "xy_m": (t, 2),
            "vel_mps": (t, 2),
            "yaw_rad": (t,),
            "keypoints_xyz_m": (t, NUM_KEYPOINTS, 3),
            "keypoints_conf": (t, NUM_KEYPOINTS),
            "size_m": (3,),
        }
        for name, shape in shapes.items():
            object.__setattr__(self, name, _frozen_array(getattr(self, name), shape, name))
        valid = np.array(self.valid, dtype=bool)
        valid.setflags(write=False)
        object.__setattr__(self, "valid", valid)

    @property
    def steps(self) -> int:
        return len(self.valid)
