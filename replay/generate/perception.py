"""Simulated perception: what an object detector and a keypoint detector on the ego report.

Per step (its own seeded generator, so any step can be made alone):

* every agent within ``sensor_range_m`` of the ego is detected with probability
  ``1 - drop_prob``; its box is moved ``map -> base_link`` with the true ego
  pose and gets Gaussian noise on x, y (``pos_sigma_m``), yaw
  (``yaw_sigma_rad``) and each size (``size_sigma_m``);
* ``Poisson(false_positives_per_frame)`` clutter boxes appear uniformly within range;
* each true detection carries its 9 keypoints, moved to ``base_link`` with
  ``keypoint_sigma_m`` noise per coordinate and a confidence in [0.6, 1];
  an occluded point (``keypoint_occlusion_prob``) has confidence 0 and sits at
  the box centre, so it gives nothing away; clutter carries derived proxies;
* detections are shuffled and carry no track id.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from replay.generate.agents import CLASS, Kind, draw_info
from replay.generate.truth import PerceptionStep, ScenarioTruth
from tracking.keypoints import derived_keypoints
from tracking.types import NUM_KEYPOINTS, Detection, DetectionFrame, FloatArray, Keypoints

LIDAR_HEIGHT_M = 1.9  # the ``lidar`` frame is this far above base_link (ground level)
LIDAR_X_M = 1.2


def step_rng(scenario: ScenarioTruth, step: int, stream: int) -> np.random.Generator:
    """The generator of one step's randomness (stream 1: detections, 2: point cloud)."""
    return np.random.default_rng([scenario.config.seed, stream, step])


def to_base_link(scenario: ScenarioTruth, step: int, xy_map: FloatArray) -> FloatArray:
    """Points [.., 2] ``map -> base_link`` at ``step``."""
    ex, ey = scenario.ego_xy_m[step]
    c, s = math.cos(scenario.ego_yaw_rad[step]), math.sin(scenario.ego_yaw_rad[step])
    dx, dy = xy_map[..., 0] - ex, xy_map[..., 1] - ey
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


def _true_detections(
    scenario: ScenarioTruth, step: int, slots: np.ndarray, rng: np.random.Generator, t_ns: int
) -> list[Detection]:
    """Noisy detections of the agents in ``slots`` (all drawn at once, in slot order)."""
    cfg = scenario.config
    n = len(slots)
    # noise for all of them: box [n, 6], keypoints [n, 9, 3], confidences, occlusion, score
    noise = rng.normal(0.0, 1.0, size=(n, 6))
    kp_noise = rng.normal(0.0, cfg.keypoint_sigma_m, size=(n, NUM_KEYPOINTS, 3))
    conf = rng.uniform(0.6, 1.0, size=(n, NUM_KEYPOINTS))
    hidden = rng.random((n, NUM_KEYPOINTS)) < cfg.keypoint_occlusion_prob
    score = rng.uniform(0.6, 1.0, size=n)
    # map -> base_link
    xy = to_base_link(scenario, step, scenario.xy_m[slots, step]) + cfg.pos_sigma_m * noise[:, :2]
    yaw = (
        scenario.yaw_rad[slots, step] - scenario.ego_yaw_rad[step] + cfg.yaw_sigma_rad * noise[:, 5]
    )
    yaw = np.remainder(yaw + np.pi, 2 * np.pi) - np.pi
    kp = np.empty((n, NUM_KEYPOINTS, 3))
    kp[..., :2] = to_base_link(scenario, step, scenario.keypoints_xyz_m[slots, step, :, :2])
    kp[..., 2] = scenario.keypoints_xyz_m[slots, step, :, 2]
    kp += kp_noise
    conf[hidden] = 0.0
    out = []
    for j, slot in enumerate(slots):
        info = scenario.agents[int(scenario.slot_agent[slot, step])]
        x, y, z = float(xy[j, 0]), float(xy[j, 1]), 0.5 * info.height_m
        kp[j][hidden[j]] = (x, y, z)  # an unseen point sits at the box centre
        out.append(
            Detection(
                t_ns=t_ns,
                frame_id="base_link",
                x_m=x,
                y_m=y,
                z_m=z,
                length_m=max(0.2, info.length_m + cfg.size_sigma_m * float(noise[j, 2])),
                width_m=max(0.2, info.width_m + cfg.size_sigma_m * float(noise[j, 3])),
                height_m=max(0.2, info.height_m + cfg.size_sigma_m * float(noise[j, 4])),
                yaw_rad=float(yaw[j]),
                agent_class=info.agent_class,
                score=float(score[j]),
                keypoints=Keypoints(xyz_m=kp[j], confidence=conf[j], derived=False),
            )
        )
    return out


def _false_positive(
    scenario: ScenarioTruth, rng: np.random.Generator, t_ns: int
) -> tuple[Detection, int]:
    cfg = scenario.config
    kind = Kind(int(rng.choice([Kind.CAR, Kind.PEDESTRIAN, Kind.CYCLIST])))
    info = draw_info(kind, -1, rng)
    r = cfg.sensor_range_m * math.sqrt(float(rng.random()))
    a = float(rng.uniform(-math.pi, math.pi))
    yaw = float(rng.uniform(-math.pi, math.pi))
    x, y, z = r * math.cos(a), r * math.sin(a), 0.5 * info.height_m
    det = Detection(
        t_ns=t_ns,
        frame_id="base_link",
        x_m=x,
        y_m=y,
        z_m=z,
        length_m=info.length_m,
        width_m=info.width_m,
        height_m=info.height_m,
        yaw_rad=yaw,
        agent_class=CLASS[kind],
        score=float(rng.uniform(0.3, 0.6)),
        keypoints=derived_keypoints(
            CLASS[kind], x, y, z, yaw, info.length_m, info.width_m, info.height_m, confidence=0.3
        ),
    )
    return det, info.label


def in_range(scenario: ScenarioTruth, step: int) -> np.ndarray:
    """Slots [n] whose agent is within sensor range of the ego at ``step``."""
    d = np.hypot(*(scenario.xy_m[:, step] - scenario.ego_xy_m[step]).T)
    return np.flatnonzero(scenario.valid[:, step] & (d <= scenario.config.sensor_range_m))


def perceive(scenario: ScenarioTruth, step: int) -> PerceptionStep:
    """The perception output at ``step`` (deterministic in the config and the step)."""
    cfg = scenario.config
    rng = step_rng(scenario, step, 1)
    t_ns = int(scenario.t_ns[step])
    slots = in_range(scenario, step)
    keep = rng.random(len(slots)) >= cfg.drop_prob
    items: list[tuple[Detection, int, int]] = []
    for slot, det in zip(
        slots[keep], _true_detections(scenario, step, slots[keep], rng, t_ns), strict=True
    ):
        agent = int(scenario.slot_agent[slot, step])
        items.append((det, agent, scenario.agents[agent].label))
    for _ in range(int(rng.poisson(cfg.false_positives_per_frame))):
        det, label = _false_positive(scenario, rng, t_ns)
        items.append((det, -1, label))
    order = rng.permutation(len(items))
    items = [items[j] for j in order]
    frame = DetectionFrame(
        t_ns=t_ns, frame_id="base_link", detections=tuple(d for d, _, _ in items)
    )
    return PerceptionStep(
        step=step,
        frame=frame,
        agent_ids=tuple(a for _, a, _ in items),
        labels=tuple(lab for _, _, lab in items),
    )


def pointcloud(scenario: ScenarioTruth, step: int) -> npt.NDArray[np.float32]:
    """A synthetic lidar sweep [P, 4] float32 (x, y, z, intensity) in the ``lidar`` frame.

    About a quarter of the points fall on the boxes of the agents in range (their
    visible faces, roughly), the rest on the ground out to the sensor range.
    """
    cfg = scenario.config
    rng = step_rng(scenario, step, 2)
    n = cfg.pointcloud_points
    out = np.empty((n, 4), dtype=np.float32)
    slots = in_range(scenario, step)
    n_obj = min(n, n // 4) if len(slots) else 0
    n_ground = n - n_obj
    r = cfg.sensor_range_m * np.sqrt(rng.random(n_ground)) + 2.0
    a = rng.uniform(-math.pi, math.pi, n_ground)
    out[:n_ground, 0] = r * np.cos(a) - LIDAR_X_M
    out[:n_ground, 1] = r * np.sin(a)
    out[:n_ground, 2] = -LIDAR_HEIGHT_M + rng.normal(0.0, 0.03, n_ground)
    out[:n_ground, 3] = rng.uniform(0.0, 30.0, n_ground)
    if n_obj:
        which = rng.integers(len(slots), size=n_obj)
        pick = slots[which]
        centre = to_base_link(scenario, step, scenario.xy_m[pick, step])
        yaw = scenario.yaw_rad[pick, step] - scenario.ego_yaw_rad[step]
        infos = [scenario.agents[int(a)] for a in scenario.slot_agent[slots, step]]
        dims = np.array([(i.length_m, i.width_m, i.height_m) for i in infos])[which]
        u = rng.uniform(-0.5, 0.5, size=(n_obj, 3)) * dims
        c, s = np.cos(yaw), np.sin(yaw)
        out[n_ground:, 0] = centre[:, 0] + c * u[:, 0] - s * u[:, 1] - LIDAR_X_M
        out[n_ground:, 1] = centre[:, 1] + s * u[:, 0] + c * u[:, 1]
        out[n_ground:, 2] = u[:, 2] + 0.5 * dims[:, 2] - LIDAR_HEIGHT_M
        out[n_ground:, 3] = rng.uniform(20.0, 100.0, n_obj)
    return out
