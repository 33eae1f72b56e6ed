"""``replay score`` on the whole real archive (``../shared/data/kitti_logs``): 64 logs.

Skipped without the data. The 16 drives x 4 kinds are 64 jobs (none merged), all scored,
and the totals and the report have per-class and moving-agent rows.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from replay.cli import main as cli

KITTI_LOGS = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "kitti_logs"


@pytest.mark.data
@pytest.mark.slow
@pytest.mark.skipif(
    not (KITTI_LOGS / "kitti_0000.bag").exists(), reason=f"real logs not found at {KITTI_LOGS}"
)
def test_score_the_real_archive(tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert (
        cli(
            [
                "score",
                str(KITTI_LOGS),
                "-o",
                str(out),
                "--model",
                "cv",
                "--workers",
                "2",
                "--class-map",
                "1=car,2=truck,3=pedestrian,4=cyclist",
            ]
        )
        == 0
    )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] == 64 and summary["failed"] == 0 and summary["merged_logs"] == []
    totals = summary["totals"]
    for row in (
        "all",
        "vehicle",
        "pedestrian",
        "cyclist",
        "moving",
        "moving vehicle",
        "moving pedestrian",
        "moving cyclist",
    ):
        assert totals[row]["scored"] > 50, row
    assert totals["moving"]["scored"] < totals["all"]["scored"]
    report = (out / "report.html").read_text()
    assert "moving pedestrian" in report and "cyclist" in report
