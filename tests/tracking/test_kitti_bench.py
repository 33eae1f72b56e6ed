"""Smoke test of the Protocol D KITTI benchmark on one short sequence (skipped without data)."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / ".." / "shared" / "data" / "kitti_tracking"
SHORT_SEQ = "0012"  # 78 frames


def _bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "tracking_kitti", ROOT / "bench" / "tracking_kitti.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["tracking_kitti"] = mod
    spec.loader.exec_module(mod)
    return mod


bench = _bench()
needs_data = pytest.mark.skipif(
    not (DATA / "label_02" / f"{SHORT_SEQ}.txt").exists(),
    reason=f"KITTI tracking data not found at {DATA}",
)


def test_oxts_poses_start_at_origin_and_follow_heading() -> None:
    # two oxts rows 1e-5 deg of longitude apart (about 0.73 m east at 49 deg north)
    rows = np.zeros((2, 6))
    rows[:, 0], rows[:, 1] = 49.0, (8.4, 8.4 + 1e-5)
    rows[:, 5] = 0.3
    T = bench.oxts_poses(rows)
    np.testing.assert_allclose(T[0, :3, 3], 0.0, atol=1e-9)
    assert T[1, 0, 3] == pytest.approx(
        math.cos(math.radians(49.0)) * 1e-5 * math.pi * 6378137.0 / 180.0
    )
    np.testing.assert_allclose(
        T[1, :3, :3] @ [1, 0, 0], [math.cos(0.3), math.sin(0.3), 0.0], atol=1e-12
    )


@pytest.mark.data
@needs_data
def test_ground_truth_round_trips_through_base_link() -> None:
    seq = bench.load_sequence(DATA, SHORT_SEQ)
    for k in (0, seq.n_frames // 2, seq.n_frames - 1):
        p = seq.poses[k]
        for o in seq.gt[k]:
            c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
            x = p.x_m + c * o.xy_base[0] - s * o.xy_base[1]
            y = p.y_m + s * o.xy_base[0] + c * o.xy_base[1]
            assert (x, y) == pytest.approx(o.xy_map, abs=1e-9)
            assert 0.0 < math.hypot(*o.xy_base) < 120.0


@pytest.mark.data
@needs_data
def test_noise_model_is_seeded() -> None:
    seq = bench.load_sequence(DATA, SHORT_SEQ)
    a, b = bench.noisy_frames(seq, 5), bench.noisy_frames(seq, 5)
    assert a == b
    assert a != bench.noisy_frames(seq, 6)
    n_gt = sum(len(f) for f in seq.gt)
    n_det = sum(len(f.detections) for f in a)
    assert 0.85 * n_gt < n_det < 1.0 * n_gt  # 10 % dropped, 5 % false positives added


@pytest.mark.data
@needs_data
def test_kitti_bench_smoke_on_one_short_sequence() -> None:
    results = bench.evaluate(DATA, [SHORT_SEQ], seed=0)
    assert [r.name for r in results] == [SHORT_SEQ, "total"]
    r = results[0]
    assert r.frames == 78 and r.gt_boxes > 0
    assert r.mota > 0.8 and r.idf1 > 0.8
    assert r.rmse_smoothed_m < r.rmse_filtered_m < 0.5
    assert r.frames_per_s > 0 and r.detections > 0
    assert results[1].mota == pytest.approx(r.mota)
    assert (
        bench.main(["--data", str(DATA), "--seqs", SHORT_SEQ, "--json", "--speed-frames", "50"])
        == 0
    )


@pytest.mark.data
@needs_data
def test_kitti_bench_runs_at_2hz() -> None:
    (r, total) = bench.evaluate(DATA, [SHORT_SEQ], seed=0, stride=5)
    assert r.frames == 16 and total.frames == 16
    assert 0.0 < r.mota <= 1.0 and r.gt_boxes > 0
