"""KITTI tracking -> Protocol A windows: world frame, 2 Hz phases, classes, split (real data)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from silm.datasets import kitti
from silm.datasets.registry import load_windows
from tracking.types import AgentClass

KITTI = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "kitti_tracking"
SHORT = "0012"  # 78 frames, ego standing, one parked car (track 3) in every frame


def _kitti() -> Path:
    if not (KITTI / "label_02" / f"{SHORT}.txt").exists():
        pytest.skip(f"KITTI tracking data absent at {KITTI}")
    return KITTI


def test_split_sequences_are_disjoint() -> None:
    train, val = set(kitti.sequences("train")), set(kitti.sequences("val"))
    assert not train & val
    assert train | val == {f"{i:04d}" for i in range(16)}
    assert val == {"0001", "0006", "0008", "0010", "0012", "0013", "0014", "0015"}


@pytest.mark.data
def test_world_positions_are_consistent() -> None:
    tracks = kitti.load_tracks(_kitti(), SHORT)
    np.testing.assert_allclose(tracks.ego_world[0, :3, 3], 0.0, atol=1e-9)  # ego starts at 0
    car = int(np.flatnonzero(tracks.track_ids == 3)[0])
    assert tracks.agent_class[car] == int(AgentClass.VEHICLE) and tracks.present[car].all()
    xy = tracks.xy_world[car]
    assert np.ptp(xy, axis=0).max() < 0.1  # parked: constant within a few cm over 7.8 s


@pytest.mark.data
def test_parked_car_stays_put_while_the_ego_drives() -> None:
    tracks = kitti.load_tracks(_kitti(), "0014")  # the ego drives 40 m
    ego = tracks.ego_world[:, :2, 3]
    assert np.linalg.norm(ego[-1] - ego[0]) > 30.0
    car = int(np.flatnonzero(tracks.track_ids == 4)[0])  # parked, seen for 26 frames
    xy = tracks.xy_world[car][tracks.present[car]]
    assert np.std(xy, axis=0).max() < 0.15


@pytest.mark.data
def test_windows_five_phases_and_classes() -> None:
    tracks = kitti.load_tracks(_kitti(), SHORT)
    scenes = kitti.sequence_windows(tracks)
    n_frames = tracks.present.shape[1]
    assert len(scenes) == n_frames - 50  # t-20 ... t+30 inside the sequence
    frames = [round(s.t_ns / 1e8) for s in scenes]
    assert frames[0] == 20 and {f % 5 for f in frames} == set(range(5))
    s = scenes[0]
    assert s.xy.shape[1:] == (5, 2) and s.fut_xy.shape[1:] == (6, 2)
    # the parked car's 2 Hz steps: 0.5 s apart, no motion
    car = s.track_ids.tolist().index(3)
    assert s.scored[car] and np.abs(s.fut_xy[car] - s.xy[car, -1]).max() < 0.1
    assert set(tracks.agent_class.tolist()) <= {int(c) for c in AgentClass}
    assert kitti.KITTI_TO_CLASS["Person"] == AgentClass.PEDESTRIAN
    assert kitti.KITTI_TO_CLASS["Misc"] == AgentClass.UNKNOWN
    assert not tracks.scorable[tracks.agent_class == int(AgentClass.UNKNOWN)].any()


@pytest.mark.data
def test_registry_resolves_a_data_root() -> None:
    root = _kitti().parent
    scenes = load_windows("kitti", root, "val")
    assert len(scenes) > 1000 and sum(int(s.scored.sum()) for s in scenes) > 2000
