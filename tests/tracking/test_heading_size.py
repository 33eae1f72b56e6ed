"""Heading (box ambiguity by pi, wrap at +-pi) and box size are tracked and smoothed."""

from __future__ import annotations

import math

import numpy as np
import pytest
from trackhelpers import det, frame, run

from tracking.config import TrackerConfig
from tracking.kalman import wrap_angle
from tracking.types import AgentClass


def _moving(yaws: list[float], speed: float = 5.0, heading: float = 0.5) -> list:
    frames = []
    for k, yaw in enumerate(yaws):
        t = k * 0.1
        x, y = speed * t * math.cos(heading), speed * t * math.sin(heading)
        frames.append(frame(t, [det(t, x, y, yaw=yaw)]))
    return frames


CTRV = (AgentClass.VEHICLE,)


@pytest.mark.parametrize("ctrv", [(), CTRV])
def test_flipped_box_headings_are_turned_back(ctrv: tuple[AgentClass, ...]) -> None:
    rng = np.random.default_rng(0)
    truth = 0.5
    yaws = [
        truth + rng.normal(0, 0.05) + (math.pi if rng.random() < 0.3 else 0.0) for _ in range(60)
    ]
    trk = run(_moving(yaws), TrackerConfig(confirm_hits=1, ctrv_classes=ctrv))
    (tr,) = trk.active_tracks()
    err = np.abs(wrap_angle(np.array([s.yaw_rad for s in tr.states[10:]]) - truth))
    assert err.max() < 0.1
    assert trk.stats.heading_flips > 5


@pytest.mark.parametrize("ctrv", [(), CTRV])
def test_track_that_starts_on_a_flipped_box_is_turned_to_the_motion(
    ctrv: tuple[AgentClass, ...],
) -> None:
    yaws = [0.5 + math.pi] * 3 + [0.5] * 40
    trk = run(_moving(yaws), TrackerConfig(confirm_hits=1, ctrv_classes=ctrv))
    (tr,) = trk.active_tracks()
    assert abs(wrap_angle(np.array(tr.last.yaw_rad - 0.5))) < 0.05


@pytest.mark.parametrize("ctrv", [(), CTRV])
def test_heading_wraps_at_pi_without_jumps(ctrv: tuple[AgentClass, ...]) -> None:
    """Headings around +-pi (driving west) stay continuous."""
    rng = np.random.default_rng(1)
    yaws = [float(wrap_angle(np.array(math.pi + rng.normal(0, 0.05)))) for _ in range(50)]
    trk = run(_moving(yaws, heading=math.pi), TrackerConfig(confirm_hits=1, ctrv_classes=ctrv))
    (tr,) = trk.active_tracks()
    err = np.abs(wrap_angle(np.array([s.yaw_rad for s in tr.states]) - math.pi))
    assert err.max() < 0.1
    assert trk.stats.heading_flips == 0


def test_stationary_pedestrian_keeps_a_flipped_heading_off() -> None:
    """Without motion the track's own heading decides which way a box faces."""
    yaws = [1.0] * 10 + [1.0 + math.pi] + [1.0] * 5
    frames = [
        frame(k * 0.1, [det(k * 0.1, 2.0, 3.0, AgentClass.PEDESTRIAN, yaw=y, size=(0.6, 0.6, 1.7))])
        for k, y in enumerate(yaws)
    ]
    (tr,) = run(frames, TrackerConfig(confirm_hits=1)).active_tracks()
    assert all(abs(wrap_angle(np.array(s.yaw_rad - 1.0))) < 0.05 for s in tr.states)


def test_size_is_smoothed_towards_the_truth() -> None:
    rng = np.random.default_rng(2)
    frames = []
    for k in range(80):
        t = k * 0.1
        size = tuple(np.array([4.5, 1.9, 1.6]) + rng.normal(0, 0.3, 3))
        frames.append(frame(t, [det(t, 3.0 * t, 0.0, size=size)]))
    (tr,) = run(frames, TrackerConfig(confirm_hits=1)).active_tracks()
    last = np.array([tr.last.length_m, tr.last.width_m, tr.last.height_m])
    assert np.all(np.abs(last - [4.5, 1.9, 1.6]) < 0.15)
    lengths = np.array([s.length_m for s in tr.states[20:]])
    assert lengths.std() < 0.1  # far below the 0.3 m measurement noise


def test_ctrv_tracks_a_turning_vehicle_better_than_constant_velocity() -> None:
    rng = np.random.default_rng(3)
    frames, truth = [], []
    for k in range(80):  # 10 m/s on a circle of radius 20 m
        t = k * 0.1
        a = 0.5 * t
        xy = (20.0 * math.sin(a), 20.0 * (1.0 - math.cos(a)))
        truth.append(xy)
        frames.append(
            frame(
                t,
                [
                    det(
                        t,
                        xy[0] + rng.normal(0, 0.3),
                        xy[1] + rng.normal(0, 0.3),
                        yaw=a + rng.normal(0, 0.1),
                    )
                ],
            )
        )

    def rmse(cfg: TrackerConfig) -> float:
        (tr,) = run(frames, cfg).active_tracks()
        late = [s for s in tr.states if s.t_ns >= 2_000_000_000]  # after 2 s
        xy = np.array([(s.x_m, s.y_m) for s in late])
        ref = np.array([truth[round(s.t_ns / 1e8)] for s in late])
        return float(np.sqrt(np.mean(np.sum((xy - ref) ** 2, axis=1))))

    cv, ctrv = (
        rmse(TrackerConfig(confirm_hits=1)),
        rmse(TrackerConfig(confirm_hits=1, ctrv_classes=CTRV)),
    )
    assert ctrv < cv
    assert ctrv < 0.3
