"""What a generated scenario is made of: its config, its ground truth, one perception step.

Values only: :mod:`replay.generate.scenario` simulates the ground truth (and its
:class:`~replay.generate.scenario.Scenario` adds the perception output step by
step), :mod:`replay.generate.perception` makes the perception output from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from replay import ReplayError
from replay.generate.agents import AgentInfo
from tracking.types import BoolArray, DetectionFrame, FloatArray

IntArray = npt.NDArray[np.int64]
START_TIME_NS = 1_700_000_000_000_000_000  # fixed log start (2023-11-14T22:13:20Z)


@dataclass(frozen=True)
class ScenarioConfig:
    """Scale, seed and perception-noise knobs of a generated scenario.

    Attributes:
        seed: the one seed of everything random.
        duration_s: log length. rate_hz: perception / odometry rate.
        agents: agent slots (agents present at once; each slot refills as agents leave).
        sensor_range_m: detections only within this distance of the ego.
        pos_sigma_m / yaw_sigma_rad / size_sigma_m: Gaussian detection noise.
        drop_prob: chance that an agent in range is not detected in a frame.
        false_positives_per_frame: mean of the Poisson count of clutter detections.
        keypoint_sigma_m: Gaussian noise on each keypoint coordinate.
        keypoint_occlusion_prob: chance that a keypoint is unseen (confidence 0).
        pointcloud: also make a synthetic lidar ``PointCloud2`` channel.
        pointcloud_points: points per cloud (x, y, z, intensity float32).
        start_time_ns: stamp of the first step.
    """

    seed: int = 0
    duration_s: float = 20.0
    rate_hz: float = 10.0
    agents: int = 20
    sensor_range_m: float = 80.0
    pos_sigma_m: float = 0.15
    yaw_sigma_rad: float = 0.05
    size_sigma_m: float = 0.05
    drop_prob: float = 0.05
    false_positives_per_frame: float = 0.5
    keypoint_sigma_m: float = 0.03
    keypoint_occlusion_prob: float = 0.1
    pointcloud: bool = False
    pointcloud_points: int = 20_000
    start_time_ns: int = START_TIME_NS

    def __post_init__(self) -> None:
        if self.duration_s <= 0 or self.rate_hz <= 0 or self.agents < 0:
            raise ReplayError("duration_s and rate_hz must be > 0 and agents >= 0")
        if self.rate_hz > 100:
            raise ReplayError(f"rate_hz {self.rate_hz} is above the 100 Hz the generator supports")

    @property
    def steps(self) -> int:
        return max(1, round(self.duration_s * self.rate_hz))

    @property
    def dt_ns(self) -> int:
        return round(1e9 / self.rate_hz)

    @property
    def substeps(self) -> int:
        """Simulation steps per output step (the simulation runs at >= 10 Hz)."""
        return max(1, math.ceil(10.0 / self.rate_hz))


@dataclass(frozen=True)
class PerceptionStep:
    """One frame of perception output, with what the generator knows about it.

    ``agent_ids[j]`` is the true agent of ``frame.detections[j]`` (-1 for a false
    positive) and ``labels[j]`` its Autoware label; neither is written to logs
    except through the ground-truth channel.
    """

    step: int
    frame: DetectionFrame
    agent_ids: tuple[int, ...]
    labels: tuple[int, ...]


@dataclass(frozen=True, eq=False)
class ScenarioTruth:
    """Ground truth of a generated scenario (map frame, output rate).

    Attributes (N slots, S steps, K = 9 keypoints):
        t_ns: [S] stamps.
        slot_agent: [N, S] agent id in each slot (-1 = empty).
        xy_m: [N, S, 2], yaw_rad: [N, S], speed_mps: [N, S], yaw_rate_rps: [N, S].
        vel_xy_mps: [N, S, 2] velocity in map.
        steer_rad / head_yaw_rad: [N, S] intent cues (vehicle/cyclist steer, head yaw).
        keypoints_xyz_m: [N, S, K, 3] noise-free keypoints in map.
        ego_xy_m: [S, 2], ego_yaw_rad: [S], ego_speed_mps: [S], ego_yaw_rate_rps: [S].
        agents: id -> AgentInfo of every agent that appears.
    """

    config: ScenarioConfig
    t_ns: IntArray
    slot_agent: IntArray
    xy_m: FloatArray
    yaw_rad: FloatArray
    speed_mps: FloatArray
    yaw_rate_rps: FloatArray
    vel_xy_mps: FloatArray
    steer_rad: FloatArray
    head_yaw_rad: FloatArray
    keypoints_xyz_m: FloatArray
    ego_xy_m: FloatArray
    ego_yaw_rad: FloatArray
    ego_speed_mps: FloatArray
    ego_yaw_rate_rps: FloatArray
    agents: dict[int, AgentInfo] = field(default_factory=dict)

    @property
    def valid(self) -> BoolArray:
        """[N, S] slot holds an agent."""
        return self.slot_agent >= 0

    @property
    def steps(self) -> int:
        return len(self.t_ns)
