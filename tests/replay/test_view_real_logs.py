"""``replay view`` of every kind of real KITTI log has boxes, trails and predictions.

Skipped without ``../shared/data/kitti_logs``. Each kind of one short drive is run
(``--model cv``), read back as the viewer reads it, and written as an ``.rrd``: the
tracks (boxes and trails), the predictions and their reference all come through, with
no message left out.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from replay.cli import main as cli
from replay.view.reader import read_view_data
from replay.view.rerun_out import write_rrd

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "kitti_logs"
SEQ = "0012"  # 78 frames (7.8 s)
KINDS = {
    "labels": f"kitti_{SEQ}.bag",
    "pcnn": f"kitti_pcnn_{SEQ}.bag",
    "aw": f"kitti_aw_{SEQ}",
    "aw_tracks": f"kitti_aw_tracks_{SEQ}",
}
CLASS_MAP = "1=car,2=truck,3=pedestrian,4=cyclist"

pytestmark = [
    pytest.mark.data,
    pytest.mark.skipif(
        not (DATA / KINDS["labels"]).exists(), reason=f"real logs not found at {DATA}"
    ),
]


@pytest.mark.parametrize("kind", list(KINDS))
def test_view_of_a_real_log_has_boxes_trails_and_predictions(tmp_path: Path, kind: str) -> None:
    out = tmp_path / "o.silm.mcap"
    args = ["run", str(DATA / KINDS[kind]), "--model", "cv", "-o", str(out), "--json"]
    assert cli([*args, "--class-map", CLASS_MAP] if kind in ("labels", "pcnn") else args) == 0
    data = read_view_data(out)
    assert data.decode_failures == {} and data.warnings == []
    assert data.ego is not None and len(data.ego.t_ns) > 50  # the ego box, odometry or TF
    assert data.agents is not None and len(data.agents.t_ns) > 20  # boxes (and their trails)
    assert len(set(data.agents.track_id.tolist())) >= 3
    assert data.predictions is not None and len(data.predictions.t_ns) > 20
    assert len(data.reference) == len(data.predictions.t_ns)
    stats = write_rrd(data, tmp_path / "o.rrd")
    assert stats.entities > 10 and (tmp_path / "o.rrd").stat().st_size > 10_000
