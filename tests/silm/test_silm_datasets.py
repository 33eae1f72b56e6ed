"""Dataset adapters: Protocol A rules, ETH/UCY windows, generator npz; real data if present."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from silm.datasets import apolloscape, ethucy, generated
from tracking.types import AgentClass

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"


def _apollo_file(tmp_path: Path) -> Path:
    rows = []
    for f in range(12):  # frames 0..11
        # object 1: car moving +x at 2 m/s through every frame, heading field garbage
        rows.append(f"{f} 1 1 {f * 1.0:.3f} 0.0 0.0 4.0 2.0 1.5 2.5")
        # object 2: pedestrian present only from frame 3 (misses history at window t=4)
        if f >= 3:
            rows.append(f"{f} 2 3 5.0 {f * 0.5:.3f} 0.0 0.5 0.5 1.7 0.0")
        # object 3: type 5 (other) present always: context, never scored
        rows.append(f"{f} 3 5 -5.0 -5.0 0.0 1.0 1.0 1.0 0.0")
        # object 4: car that leaves at frame 9 (present at t but not in all 11)
        if f <= 8:
            rows.append(f"{f} 4 2 0.0 {10.0 + f:.3f} 0.0 10.0 3.0 3.0 0.0")
    path = tmp_path / "result_9999_1_frame.txt"
    path.write_text("\n".join(rows) + "\n")
    return path


def test_apollo_window_rules(tmp_path: Path) -> None:
    scenes = apolloscape.load_file(_apollo_file(tmp_path))
    assert len(scenes) == 2  # t = 4, 5: frames t-4 .. t+6 must exist (0..11)
    s = scenes[0]
    ids = s.track_ids.tolist()
    assert sorted(ids) == [1, 2, 3, 4]  # everything present at t = 4
    scored = dict(zip(ids, s.scored.tolist(), strict=True))
    assert scored == {1: True, 2: False, 3: False, 4: False}
    ped = ids.index(2)
    assert s.valid[ped].tolist() == [False, False, False, True, True]  # masked, not invented
    car = ids.index(1)
    assert s.yaw[car, -1] == pytest.approx(0.0, abs=1e-6)  # from motion, not the heading field
    assert s.vel[car, -1] == pytest.approx([2.0, 0.0], abs=1e-4)
    assert s.agent_class[ped] == int(AgentClass.PEDESTRIAN)
    assert s.fut_xy[car, -1] - s.xy[car, -1] == pytest.approx([6.0, 0.0], abs=1e-4)
    assert s.kp_conf[ped, 0].max() == 0.0  # no keypoints at a masked step


def test_apollo_split_by_recording(tmp_path: Path) -> None:
    for name in ("result_9060_1_frame.txt", "result_9001_2_frame.txt"):
        (tmp_path / name).write_text("0 1 1 0 0 0 1 1 1 0\n")
    assert [p.name for p in apolloscape.list_files(tmp_path, "val")] == ["result_9060_1_frame.txt"]
    assert [p.name for p in apolloscape.list_files(tmp_path, "train")] == [
        "result_9001_2_frame.txt"
    ]


def test_ethucy_windows() -> None:
    rows = [(f * 10.0, 1.0, 0.1 * f, 0.0) for f in range(25)] + [
        (f * 10.0, 2.0, 3.0, 0.2 * f) for f in range(5, 25)
    ]
    scenes = ethucy.file_windows(np.array(rows))
    assert len(scenes) == 6  # 25 samples, windows of 20
    assert scenes[0].scored.tolist() == [True, False]  # agent 2: context (it misses samples 0-4)
    last = scenes[-1]
    assert sorted(last.track_ids.tolist()) == [1, 2] and last.scored.all()
    assert last.xy.shape == (2, 8, 2) and last.fut_xy.shape == (2, 12, 2)


def _npz(path: Path) -> Path:
    s, a = 61, 2  # 6 s at 10 Hz
    t_ns = np.arange(s, dtype=np.int64) * 100_000_000
    xy = np.zeros((a, s, 2))
    xy[0, :, 0] = np.arange(s) * 0.1 * 3.0
    xy[1, :, 1] = 5.0
    np.savez(
        path,
        t_ns=t_ns,
        agent_id=np.array([10, 11]),
        agent_class=np.array([1, 2]),
        xy_m=xy,
        yaw_rad=np.zeros((a, s)),
        size_m=np.ones((a, 3)),
        keypoints_xyz_m=np.zeros((a, s, 9, 3)),
        keypoints_conf=np.ones((a, s, 9)),
        valid=np.ones((a, s), bool),
        ego_xy_m=np.zeros((s, 2)),
        ego_yaw_rad=np.full(s, math.pi / 2),
    )
    return path


def test_generated_npz_resampled_to_2hz(tmp_path: Path) -> None:
    scenes = generated.load_split(_npz(tmp_path / "g.npz"), "all")
    assert len(scenes) == 13 - 11 + 1  # 13 ticks at 2 Hz
    s = scenes[0]
    assert s.vel[0, -1] == pytest.approx(
        [0.0, -3.0], abs=1e-4
    )  # +x in map = -y for an ego facing +y
    assert s.t_ns == 2_000_000_000


@pytest.mark.data
def test_real_apolloscape_protocol_a_counts() -> None:
    root = DATA / "apolloscape"
    if not root.exists():
        pytest.skip(f"ApolloScape data absent at {root}")
    val = apolloscape.load_split(root, "val")
    assert len(val) > 500
    assert all(s.scored.sum() <= s.num_agents for s in val)
    assert sum(int(s.scored.sum()) for s in val) > 1000


def test_dataset_windows_and_tracker_histories_share_one_feature_path(tmp_path: Path) -> None:
    import torch

    from silm.config import SILMConfig
    from silm.features import collate, histories_from_scene, keypoint_features, node_features
    from silm.features import scene_from_histories as from_histories

    scene = apolloscape.load_file(_apollo_file(tmp_path))[0]
    again = from_histories(histories_from_scene(scene, dt_s=0.5), None)
    a, b = collate([scene], 6), collate([again], 6)
    cfg = SILMConfig()
    assert torch.allclose(node_features(a, cfg), node_features(b, cfg), atol=1e-4)
    assert torch.allclose(keypoint_features(a)[0], keypoint_features(b)[0], atol=1e-4)
