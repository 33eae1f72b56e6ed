"""The scenario generator keeps the promises it makes: cue lead times, kinematics,
sensor range, noise statistics, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from replay import ReplayError
from replay.generate.agents import CUE_LEAD_RANGE_S, Kind
from replay.generate.perception import to_base_link
from replay.generate.scenario import Scenario, ScenarioConfig, generate
from replay.generate.world import in_crosswalk
from tracking.types import Detection

CFG = ScenarioConfig(duration_s=60.0, agents=40, seed=7)


@pytest.fixture(scope="module")
def sc() -> Scenario:
    return generate(CFG)


def _lives(sc: Scenario, kind: Kind) -> list[tuple[int, np.ndarray]]:
    """(slot, step mask) of every agent of ``kind``."""
    out = []
    for slot in range(sc.slot_agent.shape[0]):
        for agent in np.unique(sc.slot_agent[slot][sc.slot_agent[slot] >= 0]):
            if sc.agents[int(agent)].kind == kind:
                out.append((slot, sc.slot_agent[slot] == agent))
    return out


def _body(sc: Scenario, slot: int, mask: np.ndarray, k: int) -> np.ndarray:
    """Keypoint k [T, 2] in the box's own frame (x forward, y left)."""
    d = sc.keypoints_xyz_m[slot, mask, k, :2] - sc.xy_m[slot, mask]
    c, s = np.cos(sc.yaw_rad[slot, mask]), np.sin(sc.yaw_rad[slot, mask])
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=-1)


def _best_lag(cue: np.ndarray, motion: np.ndarray, max_lag: int) -> int:
    """Lag (steps) at which ``cue(t)`` best matches ``motion(t + lag)`` (Pearson)."""
    with np.errstate(invalid="ignore", divide="ignore"):  # a flat stretch has no correlation
        scores = [np.corrcoef(cue[: len(cue) - lag], motion[lag:])[0, 1] for lag in range(max_lag)]
    return int(np.nanargmax(scores))


def test_vehicle_front_wheels_lead_heading_change(sc: Scenario) -> None:
    dt = 1.0 / CFG.rate_hz
    checked = 0
    for slot, mask in _lives(sc, Kind.CAR) + _lives(sc, Kind.TRUCK):
        info = sc.agents[int(sc.slot_agent[slot][mask][0])]
        yaw = np.unwrap(sc.yaw_rad[slot, mask])
        speed = sc.speed_mps[slot, mask]
        kappa = np.gradient(yaw, dt) / np.maximum(speed, 0.5)  # observed path curvature
        if mask.sum() < 40 or np.abs(kappa).max() < 0.05:
            continue  # no turn in this life
        # front-left wheel point = wheel centre + r (cos d, sin d): sin d from its y offset
        r = min(0.35, 0.18 * info.height_m + 0.05)
        steer = np.arcsin(np.clip((_body(sc, slot, mask, 5)[:, 1] - info.width_m / 2) / r, -1, 1))
        lag_s = _best_lag(np.tan(steer), kappa, 30) * dt
        assert lag_s == pytest.approx(info.lead_s, abs=0.15)
        assert CUE_LEAD_RANGE_S[0] - 0.1 <= lag_s <= CUE_LEAD_RANGE_S[1] + 0.1
        checked += 1
    assert checked >= 3


def test_cyclist_handlebar_leads_the_turn(sc: Scenario) -> None:
    dt = 1.0 / CFG.rate_hz
    checked = 0
    for slot, mask in _lives(sc, Kind.CYCLIST):
        info = sc.agents[int(sc.slot_agent[slot][mask][0])]
        yaw = np.unwrap(sc.yaw_rad[slot, mask])
        kappa = np.gradient(yaw, dt) / np.maximum(sc.speed_mps[slot, mask], 0.5)
        if mask.sum() < 40 or np.abs(kappa).max() < 0.05:
            continue
        # handlebar ends: (bar_x -/+ 0.3 sin d, +/-0.3 cos d): the bar's angle is the steer
        left, right = _body(sc, slot, mask, 0), _body(sc, slot, mask, 1)
        steer = np.arctan2(right[:, 0] - left[:, 0], left[:, 1] - right[:, 1])
        lag_s = _best_lag(np.tan(steer), kappa, 30) * dt
        assert lag_s == pytest.approx(info.lead_s, abs=0.15)
        checked += 1
    assert checked >= 1


def test_pedestrian_head_leads_walking_direction(sc: Scenario) -> None:
    dt = 1.0 / CFG.rate_hz
    checked = 0
    for slot, mask in _lives(sc, Kind.PEDESTRIAN):
        info = sc.agents[int(sc.slot_agent[slot][mask][0])]
        yaw = np.unwrap(sc.yaw_rad[slot, mask])
        if mask.sum() < 60 or np.ptp(yaw) < 1.0:
            continue  # never turned
        nose = _body(sc, slot, mask, 0)
        head = np.arctan2(nose[:, 1], nose[:, 0])
        errs = []
        for lag in range(25):  # head(t) should equal the turn still to come: yaw(t+lag) - yaw(t)
            turn = np.clip(yaw[lag:] - yaw[: len(yaw) - lag], -1.3, 1.3)
            errs.append(np.mean(np.abs(head[: len(yaw) - lag] - turn)))
        lag_s = int(np.argmin(errs)) * dt
        assert lag_s == pytest.approx(info.lead_s, abs=0.15)
        checked += 1
    assert checked >= 3


def test_pedestrian_head_turns_before_crossing_starts(sc: Scenario) -> None:
    dt = 1.0 / CFG.rate_hz
    leads = []
    for slot, mask in _lives(sc, Kind.PEDESTRIAN):
        info = sc.agents[int(sc.slot_agent[slot][mask][0])]
        v = sc.speed_mps[slot, mask]
        nose = _body(sc, slot, mask, 0)
        head = np.abs(np.arctan2(nose[:, 1], nose[:, 0]))
        for k in range(10, len(v)):
            # a start from standstill that turns the walker (a kerb before a crossing)
            if v[k - 1] == 0.0 and v[k] > 0.0 and np.all(v[k - 10 : k] == 0.0):
                turned = np.flatnonzero(head[:k] < 0.3)
                if head[k] > 0.5 and len(turned):
                    leads.append(((k - turned[-1] - 1) * dt, info.lead_s))
    assert len(leads) >= 2
    for measured, lead in leads:
        assert measured == pytest.approx(lead, abs=0.25)


def test_pedestrian_speeds(sc: Scenario) -> None:
    speeds = np.concatenate(
        [sc.speed_mps[slot, mask] for slot, mask in _lives(sc, Kind.PEDESTRIAN)]
    )
    assert speeds.max() <= 1.8
    walking = speeds[speeds > 0.5]
    assert np.percentile(walking, 10) >= 0.8 and np.percentile(walking, 90) <= 1.8
    assert (speeds == 0.0).mean() > 0.02  # some wait at kerbs


def test_vehicle_kinematics_are_bounded(sc: Scenario) -> None:
    dt = 1.0 / CFG.rate_hz
    for slot, mask in _lives(sc, Kind.CAR) + _lives(sc, Kind.TRUCK) + _lives(sc, Kind.CYCLIST):
        if mask.sum() < 3:
            continue
        v = sc.speed_mps[slot, mask]
        step_vel = np.diff(sc.xy_m[slot, mask], axis=0) / dt  # moved xy[t] -> xy[t+1] at v[t+1]
        assert np.abs(step_vel - sc.vel_xy_mps[slot, mask][1:]).max() < 0.2
        acc = np.diff(v) / dt
        assert acc.max() <= 2.0 + 1e-6 and acc.min() >= -6.0 - 1e-6
        yaw_rate = np.gradient(np.unwrap(sc.yaw_rad[slot, mask]), dt)
        moving = v > 2.0
        assert np.all(np.abs(yaw_rate[moving] / v[moving]) < 1 / 5.0)  # radius >= 5 m
        assert np.all(v[moving] ** 2 * np.abs(yaw_rate[moving] / v[moving]) < 3.5)  # lat. acc.


def test_no_collisions_and_vehicles_yield_on_crosswalks(sc: Scenario) -> None:
    kind = np.full(sc.slot_agent.shape, -1)
    for (slot, step), agent in np.ndenumerate(sc.slot_agent):
        if agent >= 0:
            kind[slot, step] = int(sc.agents[int(agent)].kind)
    yielded = 0
    for i in range(sc.steps):
        ped = np.flatnonzero(kind[:, i] == Kind.PEDESTRIAN)
        veh = np.flatnonzero((kind[:, i] >= 0) & (kind[:, i] != Kind.PEDESTRIAN))
        if len(veh) > 1:
            d = np.hypot(*(sc.xy_m[veh, i, None] - sc.xy_m[None, veh, i]).transpose(2, 0, 1))
            assert d[np.triu_indices(len(veh), 1)].min() > 1.0
        if len(ped) and len(veh):
            d = np.hypot(*(sc.xy_m[veh, i, None] - sc.xy_m[None, ped, i]).transpose(2, 0, 1))
            assert d.min() > 1.0
            on_cw = [p for p in ped if any(in_crosswalk(sc.xy_m[p, i], a) for a in range(4))]
            near = [
                v
                for v in veh
                if sc.speed_mps[v, i] < 0.5
                and any(np.hypot(*(sc.xy_m[v, i] - sc.xy_m[p, i])) < 12.0 for p in on_cw)
            ]
            yielded += len(near)
    assert yielded > 0  # vehicles waited for crossing pedestrians


def test_detections_within_sensor_range_without_track_ids(sc: Scenario) -> None:
    r = CFG.sensor_range_m
    for p in sc.perception():
        for det, agent in zip(p.frame.detections, p.agent_ids, strict=True):
            assert det.track_id is None and det.frame_id == "base_link"
            assert math.hypot(det.x_m, det.y_m) <= r + 4 * CFG.pos_sigma_m + 0.1
            if agent >= 0:
                slot = int(np.flatnonzero(sc.slot_agent[:, p.step] == agent)[0])
                assert np.hypot(*(sc.xy_m[slot, p.step] - sc.ego_xy_m[p.step])) <= r


def test_detection_noise_drop_and_clutter_statistics(sc: Scenario) -> None:
    res_xy: list[tuple[float, float]] = []
    res_yaw: list[float] = []
    res_len: list[float] = []
    res_kp: list[float] = []
    hidden: list[bool] = []
    fps: list[int] = []
    kept, in_range = 0, 0
    for p in sc.perception():
        ego = sc.ego_xy_m[p.step]
        in_range += int(
            np.sum(
                sc.valid[:, p.step]
                & (np.hypot(*(sc.xy_m[:, p.step] - ego).T) <= CFG.sensor_range_m)
            )
        )
        fps.append(sum(a < 0 for a in p.agent_ids))
        for det, agent in zip(p.frame.detections, p.agent_ids, strict=True):
            if agent < 0:
                continue
            kept += 1
            slot = int(np.flatnonzero(sc.slot_agent[:, p.step] == agent)[0])
            info = sc.agents[agent]
            true_xy = to_base_link(sc, p.step, sc.xy_m[slot, p.step])
            res_xy.append((det.x_m - true_xy[0], det.y_m - true_xy[1]))
            true_yaw = sc.yaw_rad[slot, p.step] - sc.ego_yaw_rad[p.step]
            res_yaw.append(math.remainder(det.yaw_rad - true_yaw, math.tau))
            res_len.append(det.length_m - info.length_m)
            assert det.keypoints is not None
            kp_true = to_base_link(sc, p.step, sc.keypoints_xyz_m[slot, p.step, :, :2])
            seen = det.keypoints.confidence > 0
            hidden.extend(~seen)
            res_kp.extend((det.keypoints.xyz_m[seen, :2] - kp_true[seen]).ravel())
            assert np.allclose(det.keypoints.xyz_m[~seen, :2], (det.x_m, det.y_m))
    res = np.array(res_xy)
    assert np.abs(res.mean(axis=0)).max() < 0.02
    assert res.std(axis=0) == pytest.approx([CFG.pos_sigma_m] * 2, rel=0.1)
    assert np.std(res_yaw) == pytest.approx(CFG.yaw_sigma_rad, rel=0.1)
    assert np.std(res_len) == pytest.approx(CFG.size_sigma_m, rel=0.15)
    assert np.std(res_kp) == pytest.approx(CFG.keypoint_sigma_m, rel=0.1)
    assert np.mean(hidden) == pytest.approx(CFG.keypoint_occlusion_prob, abs=0.02)
    drop = 1 - kept / in_range
    assert drop == pytest.approx(CFG.drop_prob, abs=4 * math.sqrt(CFG.drop_prob / in_range) + 0.005)
    assert np.mean(fps) == pytest.approx(CFG.false_positives_per_frame, abs=0.15)


def test_generation_is_deterministic_and_seeded() -> None:
    cfg = ScenarioConfig(duration_s=6.0, agents=10, seed=3)
    a, b = generate(cfg), generate(cfg)
    assert np.array_equal(a.xy_m, b.xy_m) and np.array_equal(a.keypoints_xyz_m, b.keypoints_xyz_m)
    fa, fb = a.detection_frames[-1], b.detection_frames[-1]
    assert [d.x_m for d in fa.detections] == [d.x_m for d in fb.detections]
    c = generate(ScenarioConfig(duration_s=6.0, agents=10, seed=4))
    assert not np.array_equal(a.xy_m, c.xy_m)


def test_scale_knobs() -> None:
    cfg = ScenarioConfig(duration_s=3.0, rate_hz=5.0, agents=7, seed=1)
    sc = generate(cfg)
    assert sc.steps == 15 and sc.slot_agent.shape == (7, 15)
    assert np.all(np.diff(sc.t_ns) == 200_000_000) and sc.t_ns[0] == cfg.start_time_ns
    assert sc.valid[:, 0].sum() >= 5
    with pytest.raises(ReplayError):
        ScenarioConfig(duration_s=0.0)


def _cue_from_detection(kind: Kind, det: Detection) -> float | None:
    """Signed turn cue read from a *detected* (noisy) keypoint set; None if occluded."""
    assert det.keypoints is not None
    kp, conf = det.keypoints.xyz_m[:, :2], det.keypoints.confidence
    if kind == Kind.PEDESTRIAN:
        if min(conf[0], conf[1], conf[2]) == 0:
            return None
        nose = kp[0] - (kp[1] + kp[2]) / 2  # from the shoulders' midpoint
        return math.remainder(math.atan2(nose[1], nose[0]) - det.yaw_rad, math.tau)
    if min(conf[1:9]) == 0:
        return None
    fwd = (kp[1] + kp[2]) / 2 - (kp[3] + kp[4]) / 2  # body axis from the box corners
    left = np.array([-fwd[1], fwd[0]]) / np.linalg.norm(fwd)
    return float(((kp[5] - kp[8]) @ left + (kp[6] - kp[7]) @ left) / 2)  # front wheels' offset


def test_detected_keypoints_announce_turns_before_the_box_moves(sc: Scenario) -> None:
    """Where the box has not started turning, the noisy keypoints already tell which way."""
    ahead, behind = 15, 5  # 1.5 s ahead, 0.5 s behind
    agree: dict[str, list[bool]] = {"pedestrian": [], "vehicle": []}
    for p in sc.perception():
        i = p.step
        if i < behind or i + ahead >= sc.steps:
            continue
        for det, agent in zip(p.frame.detections, p.agent_ids, strict=True):
            if agent < 0 or sc.agents[agent].kind == Kind.CYCLIST:
                continue
            slot = int(np.flatnonzero(sc.slot_agent[:, i] == agent)[0])
            if sc.slot_agent[slot, i + ahead] != agent or sc.slot_agent[slot, i - behind] != agent:
                continue
            past = math.remainder(sc.yaw_rad[slot, i] - sc.yaw_rad[slot, i - behind], math.tau)
            turn = math.remainder(sc.yaw_rad[slot, i + ahead] - sc.yaw_rad[slot, i], math.tau)
            kind = sc.agents[agent].kind
            cue = _cue_from_detection(kind, det)
            if abs(past) < 0.02 and abs(turn) > 0.3 and cue is not None:
                key = "pedestrian" if kind == Kind.PEDESTRIAN else "vehicle"
                agree[key].append(bool(np.sign(cue) == np.sign(turn)))
    for key, hits in agree.items():
        assert len(hits) >= 10, key
        assert np.mean(hits) > 0.75, (key, np.mean(hits))
