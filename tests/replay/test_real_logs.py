"""Protocol F bench (bench/real_logs.py) on one short KITTI drive, every log kind, CV model.

Skipped without ``../shared/data/kitti_logs``. Checks that every kind predicts agents
in the GT's frame (most predictions of the labelled logs sit on a GT box) and that on
the labelled-box bag and the ``TrackedObjects`` log the tool's own minFDE, over the
agents it scored, agrees with the one computed from the GT json to 0.02 m.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / ".." / "shared" / "data" / "kitti_logs"
SEQ = "0000"  # 154 frames (15.4 s): cars, vans, cyclists and pedestrians


def _bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location("real_logs", ROOT / "bench" / "real_logs.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["real_logs"] = mod
    spec.loader.exec_module(mod)
    return mod


bench = _bench()
pytestmark = [
    pytest.mark.data,
    pytest.mark.skipif(
        not (DATA / f"kitti_{SEQ}_gt.json").exists(), reason=f"KITTI logs not found at {DATA}"
    ),
]


@pytest.fixture(scope="module")
def totals(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    res = bench.bench(DATA, [SEQ], list(bench.KINDS), ["cv"], tmp_path_factory.mktemp("f"))
    assert len(res["runs"]) == len(bench.KINDS)
    for r in res["runs"]:
        assert r["problems"] == [] and r["raw_wall_s"] > 0 and r["peak_rss_mb"] > 0
    return {t["kind"]: t for t in res["totals"]}


def test_gt_frame_lookup_is_on_the_stamp_grid() -> None:
    gt = bench.load_gt(DATA / f"kitti_{SEQ}_gt.json")
    assert gt.frame_ns == 100_000_000
    assert gt.frame_at(gt.epoch_ns + 5 * gt.frame_ns) is gt.frames[5]
    assert gt.frame_at(gt.epoch_ns + 5 * gt.frame_ns + 20_000_000) is None  # off the grid


def test_every_kind_predicts_agents_on_gt_boxes(totals: dict[str, dict[str, Any]]) -> None:
    for kind, t in totals.items():
        assert t["predicted"] > 50 and t["all"]["n"] > 20, kind
        assert 0.0 < t["all"]["min_fde_m"] < 5.0, kind
    for kind in ("labels", "aw_tracks"):  # perfect boxes: only coasting tracks miss
        assert totals[kind]["match_share"] > 0.9, kind
    for kind in ("pcnn", "aw"):  # PointRCNN: about half its boxes are false positives
        assert totals[kind]["match_share"] > 0.2, kind
        assert totals[kind]["matched"] >= 0.7 * totals["labels"]["matched"], kind


def test_tool_min_fde_agrees_with_gt(totals: dict[str, dict[str, Any]]) -> None:
    for kind in ("labels", "aw_tracks"):
        a = totals[kind]["agreement"]
        assert a["tool_scored_gt_scored"] >= 0.8 * a["tool_scored"] > 0, kind
        assert a["tool_min_fde_m"] == pytest.approx(a["gt_min_fde_m"], abs=0.02), kind


def test_tables_and_json_of_the_results(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "f.json"
    argv = [
        "--logs",
        str(DATA),
        "--seqs",
        SEQ,
        "--kinds",
        "aw_tracks",
        "--models",
        "cv",
        "--out",
        str(tmp_path),
        "--json",
        str(out),
    ]
    assert bench.main(argv) == 0
    text = capsys.readouterr().out
    assert "| aw_tracks | cv | 1 |" in text and "| aw_tracks | cv | cyclist |" in text
    assert out.read_text().startswith("{")
    assert (tmp_path / f"aw_tracks_{SEQ}.cv.silm.mcap").exists()
