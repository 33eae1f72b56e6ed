"""The one configuration of the tracking room: per-class noise, gating, life cycle.

Every value is in SI units with the unit in its name; times are seconds
because they enter the filters (the log-facing stamps stay integer ns).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from tracking.types import AgentClass


@dataclass(frozen=True, slots=True)
class ClassNoise:
    """Process and measurement noise of one agent class (standard deviations).

    Attributes:
        accel_std_mps2: white-noise acceleration of the constant-velocity
            position model (per axis).
        yaw_accel_std_rps2: white-noise angular acceleration of the heading model.
        size_std_mps: random-walk rate of the box size (m per sqrt(s)).
        meas_pos_std_m: measurement noise of a detection's x and y.
        meas_yaw_std_rad: measurement noise of a detection's heading.
        meas_size_std_m: measurement noise of a detection's length/width/height.
        init_speed_std_mps: prior spread of the velocity of a new track.
        init_yaw_rate_std_rps: prior spread of the yaw rate of a new track.
    """

    accel_std_mps2: float
    yaw_accel_std_rps2: float
    size_std_mps: float
    meas_pos_std_m: float
    meas_yaw_std_rad: float
    meas_size_std_m: float
    init_speed_std_mps: float
    init_yaw_rate_std_rps: float


def _default_noise() -> dict[AgentClass, ClassNoise]:
    return {
        AgentClass.VEHICLE: ClassNoise(
            accel_std_mps2=3.0,
            yaw_accel_std_rps2=1.0,
            size_std_mps=0.05,
            meas_pos_std_m=0.3,
            meas_yaw_std_rad=0.1,
            meas_size_std_m=0.3,
            init_speed_std_mps=10.0,
            init_yaw_rate_std_rps=0.5,
        ),
        AgentClass.PEDESTRIAN: ClassNoise(
            accel_std_mps2=1.5,
            yaw_accel_std_rps2=3.0,
            size_std_mps=0.02,
            meas_pos_std_m=0.3,
            meas_yaw_std_rad=0.2,
            meas_size_std_m=0.1,
            init_speed_std_mps=2.0,
            init_yaw_rate_std_rps=1.0,
        ),
        AgentClass.CYCLIST: ClassNoise(
            accel_std_mps2=2.0,
            yaw_accel_std_rps2=1.5,
            size_std_mps=0.03,
            meas_pos_std_m=0.3,
            meas_yaw_std_rad=0.15,
            meas_size_std_m=0.2,
            init_speed_std_mps=6.0,
            init_yaw_rate_std_rps=0.8,
        ),
        AgentClass.UNKNOWN: ClassNoise(
            accel_std_mps2=3.0,
            yaw_accel_std_rps2=2.0,
            size_std_mps=0.05,
            meas_pos_std_m=0.5,
            meas_yaw_std_rad=0.3,
            meas_size_std_m=0.5,
            init_speed_std_mps=8.0,
            init_yaw_rate_std_rps=1.0,
        ),
    }


def _default_fallback() -> dict[AgentClass, float]:
    return {
        AgentClass.VEHICLE: 2.0,
        AgentClass.PEDESTRIAN: 0.5,
        AgentClass.CYCLIST: 1.0,
        AgentClass.UNKNOWN: 1.0,
    }


def _class_zeros() -> dict[AgentClass, float]:
    return {c: 0.0 for c in AgentClass}


def _default_birth() -> dict[AgentClass, float]:
    # 0.6: the lowest score the project's generator gives a true detection (its false
    # positives score 0.3-0.6). Protocol D2's train drives pick higher, PointRCNN-specific
    # scores (bench/tracking_d2.py --tune: 0.9526 vehicles, 0.982 pedestrians and
    # cyclists, ``D2_BIRTH`` there), which would hold back the generator's tracks.
    return {
        AgentClass.VEHICLE: 0.6,
        AgentClass.PEDESTRIAN: 0.6,
        AgentClass.CYCLIST: 0.6,
        AgentClass.UNKNOWN: 0.0,
    }


@dataclass(frozen=True, slots=True)
class TrackerConfig:
    """Configuration of :class:`tracking.tracker.MultiObjectTracker`.

    Attributes:
        noise: per-class noise; a class missing here is counted and skipped.
        gate_prob: chi-square gate (2 degrees of freedom) on the position
            Mahalanobis distance; pairs outside it are never associated.
        fallback_radius_m: per class, a detection left over by the gated
            assignment goes to a left-over confirmed track of its class whose
            centre is closer than this (two agents of the class cannot be that
            close), instead of starting a duplicate track; 0 turns it off.
        confirm_hits: updates a tentative track needs to become confirmed.
        birth_min_score: per class, a detection left over by the association starts a
            track only if its score is at least this (a lower-score detection still
            updates a track it is associated with); a class missing here: 0.
        confirm_min_logit: a tentative track is confirmed only once its existence
            log-odds (below) reach this, besides ``confirm_hits``.
        miss_logit: existence log-odds a track loses per frame without a detection;
            each detection adds the log-odds of its score, ``ln(s / (1 - s))``. The
            log-odds are clipped to +-``existence_max_logit``; their logistic is the
            track's ``existence_probability``.
        existence_max_logit: bound of the existence log-odds (and of one detection's).
        report_min_logit: :meth:`~tracking.tracker.MultiObjectTracker.histories` leaves
            out a confirmed track whose existence log-odds are below this (a track
            coasts through misses in the output only while it is sure enough).
        nms_radius_m: per class, of two detections of the class in one frame whose
            centres are closer than this, the lower-scored is a duplicate and dropped
            (counted); 0 (the default for a class missing here) turns it off.
        tentative_max_age_s: a tentative track not updated for longer is deleted.
        max_coast_s: a confirmed track not updated for longer is deleted.
        max_gap_s: a gap between frames longer than this ends every track.
        follow_ids: follow detections that carry a ``track_id`` by that id
            instead of associating them.
        ctrv_classes: classes tracked with the CTRV unscented filter
            (:mod:`tracking.ukf`) instead of constant velocity plus the
            separate heading filter; their ``yaw_accel_std_rps2`` drives the
            turn rate. Empty (the default): constant velocity for all.
        track_unknown: track ``AgentClass.UNKNOWN`` (else count and skip it).
        min_score: a detection whose score (detector confidence or existence
            probability, in [0, 1]) is below this is counted and skipped.
        map_frame: frame id of the world frame; detections in it pass through.
        body_frames: frame ids that are moved into ``map`` with the ego pose.
        pose_tolerance_s: a detection needs an ego pose within this time.
        max_abs_position_m: a map position beyond this is absurd (skipped).
        max_range_m: a body-frame position farther than this is absurd (skipped).
        max_size_m: a box side longer than this is absurd (skipped).
        max_detections_per_frame: a frame with more usable detections keeps this many,
            the highest-scored, and counts the rest (association costs grow with
            detections x tracks: two 10,000-object frames took 3 GB and 26 s).
        heading_speed_mps: above this speed the velocity direction resolves
            the 180-degree ambiguity of a box heading; below it, the heading
            estimate does.
        history_max_age_s: a history sample is valid only if the track has a
            state at most this long before the sample time.
        pose_buffer_s: ego poses older than this behind the newest frame are dropped.
        filter_backend: ``"batched"`` (the default): the filters of all tracks in one
            numpy bank (:class:`tracking.filters.FilterBank`); ``"filterpy"``: one
            filterpy filter per track and part (:mod:`tracking.filterpy_bank`; the same
            numbers to rounding, kept for the speed comparison of ``bench/filterpy_ab.py``).
    """

    noise: dict[AgentClass, ClassNoise] = field(default_factory=_default_noise)
    gate_prob: float = 0.999
    fallback_radius_m: dict[AgentClass, float] = field(default_factory=_default_fallback)
    confirm_hits: int = 3
    birth_min_score: dict[AgentClass, float] = field(default_factory=_default_birth)
    confirm_min_logit: float = 6.0
    miss_logit: float = 10.0
    existence_max_logit: float = 30.0
    report_min_logit: float = 10.0
    nms_radius_m: dict[AgentClass, float] = field(default_factory=_class_zeros)
    tentative_max_age_s: float = 0.3
    max_coast_s: float = 2.0
    max_gap_s: float = 3.0
    follow_ids: bool = False
    ctrv_classes: tuple[AgentClass, ...] = ()
    track_unknown: bool = True
    min_score: float = 0.0
    map_frame: str = "map"
    body_frames: tuple[str, ...] = ("base_link",)
    pose_tolerance_s: float = 0.2
    max_abs_position_m: float = 1.0e7
    max_range_m: float = 1000.0
    max_size_m: float = 50.0
    max_detections_per_frame: int = 1000
    heading_speed_mps: float = 1.0
    history_max_age_s: float = 0.5
    pose_buffer_s: float = 5.0
    filter_backend: Literal["batched", "filterpy"] = "batched"

    def __post_init__(self) -> None:
        if self.max_detections_per_frame < 1:
            raise ValueError(
                f"max_detections_per_frame must be >= 1, got {self.max_detections_per_frame}"
            )
        if not 0.0 < self.gate_prob < 1.0:
            raise ValueError(f"gate_prob must be in (0, 1), got {self.gate_prob}")
        if self.confirm_hits < 1:
            raise ValueError(f"confirm_hits must be >= 1, got {self.confirm_hits}")
        if self.filter_backend not in ("batched", "filterpy"):
            raise ValueError(
                f"filter_backend must be 'batched' or 'filterpy', got {self.filter_backend!r}"
            )
        for name in ("tentative_max_age_s", "max_coast_s", "max_gap_s", "pose_tolerance_s"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
