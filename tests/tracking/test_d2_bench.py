"""Protocol D2 benchmark (KITTI + PointRCNN): geometry, devkit rules, a short sequence."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / ".." / "shared" / "data" / "kitti_tracking"
SHORT_SEQ = "0012"  # 78 frames
sys.path.insert(0, str(ROOT / "bench"))

import kitti_d2 as kd  # noqa: E402
import tracking_d2 as d2  # noqa: E402

needs_data = pytest.mark.skipif(
    not (DATA / "pointrcnn" / "Car" / f"{SHORT_SEQ}.txt").exists(),
    reason=f"KITTI PointRCNN detections not found at {DATA / 'pointrcnn'}",
)


def _box(
    x: float,
    y: float,
    yaw: float = 0.0,
    l: float = 4.0,
    w: float = 2.0,
    z: float = 0.0,
    h: float = 1.5,
) -> list[float]:
    return [x, y, z, yaw, l, w, h]


def test_iou3d_of_known_overlaps() -> None:
    a = np.array([_box(0.0, 0.0)])
    b = np.array(
        [
            _box(0.0, 0.0),
            _box(2.0, 0.0),
            _box(0.0, 0.0, math.pi / 2),
            _box(0.0, 0.0, z=0.75),
            _box(50.0, 0.0),
        ]
    )
    iou = kd.iou3d(a, b)[0]
    assert iou[0] == pytest.approx(1.0)
    assert iou[1] == pytest.approx(4.0 / 12.0)  # half the length: 4 m2 of 8, over 12
    assert iou[2] == pytest.approx(4.0 / 12.0)  # crossed: a 2 x 2 square
    assert iou[3] == pytest.approx(1.0 / 3.0)  # half the height
    assert iou[4] == 0.0
    # a heading flipped by pi is the same box
    assert kd.iou3d(a, np.array([_box(0.0, 0.0, math.pi)]))[0, 0] == pytest.approx(1.0)


def test_devkit_rules_ignore_without_counting() -> None:
    # GT 0 kept, GT 1 ignored (e.g. truncated); outputs: 0 -> GT 0, 1 -> GT 1, 2 unmatched
    d = np.array([[0.1, np.nan, np.nan], [np.nan, 0.2, np.nan]])
    g, h = d2._devkit_filter(d, np.array([False, True]), np.array([False, False, True]))
    assert g.tolist() == [0] and h.tolist() == [0]  # 1: on an ignored box; 2: in DontCare
    g, h = d2._devkit_filter(d, np.array([False, True]), np.array([False, False, False]))
    assert h.tolist() == [0, 2]  # an unmatched box outside DontCare is a false positive


@pytest.mark.data
@needs_data
def test_detections_land_on_the_labels() -> None:
    s = kd.load_d2(DATA, SHORT_SEQ)
    hits = total = 0
    for k in range(s.seq.n_frames):
        vals, _, score = s.dets[k]
        assert ((score > 0.0) & (score < 1.0)).all()
        p = s.seq.poses[k]
        c, sn = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
        m = vals.copy()  # base_link -> map
        m[:, 0] = p.x_m + c * vals[:, 0] - sn * vals[:, 1]
        m[:, 1] = p.y_m + sn * vals[:, 0] + c * vals[:, 1]
        m[:, 2] += p.z_m
        m[:, 3] += p.yaw_rad
        sure = score > 0.95
        iou = kd.iou3d(s.gt[k].box, m[sure])
        total += int(sure.sum())
        hits += int((iou.max(axis=0) >= 0.5).sum()) if iou.size else 0
    assert total > 100 and hits > 0.8 * total  # sure PointRCNN boxes are on labelled boxes


@pytest.mark.data
@needs_data
def test_d2_bench_smoke_on_one_short_sequence() -> None:
    s = kd.load_d2(DATA, SHORT_SEQ)
    summ, speed = d2.evaluate([s], d2.replay_config())
    assert set(summ) == {"plain", "devkit"} and set(summ["plain"]) == {"2m", "iou"}
    car = summ["plain"]["iou"]["Car"]
    assert car["gt"] > 0 and car["mota"] > 0.5 and car["idf1"] > 0.6
    dev = summ["devkit"]["iou"]["Car"]
    assert dev["gt"] <= car["gt"] and dev["fp"] <= car["fp"]
    assert speed["frames"] == 78 and speed["frames_per_cpu_s"] > 100
    # every detection fed in (no score-aware birth or output gate): far more false positives
    raw = d2.evaluate(
        [s],
        d2.replay_config(
            birth_min_score={}, confirm_min_logit=0.0, report_min_logit=-30.0, min_score=0.0
        ),
        ("iou",),
        ("plain",),
    )[0]["plain"]["iou"]["Car"]
    assert raw["fp"] > car["fp"]


@pytest.mark.data
@needs_data
def test_d2_cli_json(capsys: pytest.CaptureFixture[str]) -> None:
    import json

    assert d2.main(["--seqs", SHORT_SEQ, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["protocol"] == "D2" and doc["results"]["devkit"]["iou"]["total"]["gt"] > 0
