"""``--min-score``: detections scored below the threshold never reach the tracker, counted.

The synthetic logs score every detection 0.9 (existence probability in the ROS 2 logs,
read by the direct CDR reader; the hypothesis score in the ROS 1 bag, read by rosbags).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import replaylogs as rl

from replay.cli import main as cli
from replay.pipeline.config import DEFAULT_MIN_SCORE, RunConfig
from replay.pipeline.run import NothingPredictedError, run
from tracking.config import TrackerConfig
from tracking.egopose import PoseBuffer
from tracking.ingest import DetectionColumns, ingest
from tracking.stats import TrackerStats
from tracking.types import AgentClass

CLASS_MAP = {1: AgentClass.VEHICLE, 2: AgentClass.PEDESTRIAN, 3: AgentClass.CYCLIST}
KITTI = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "kitti_logs"


def test_ingest_leaves_out_and_counts_low_scores() -> None:
    vals = np.tile([1.0, 2.0, 0.0, 0.0, 4.0, 2.0, 1.5], (4, 1))
    cols = DetectionColumns(
        0,
        ["map"] * 4,
        vals,
        [AgentClass.VEHICLE] * 4,
        [None] * 4,
        [None] * 4,
        None,
        np.array([0.1, 0.5, 0.9, np.nan]),
    )
    stats = TrackerStats()
    out = ingest(cols, TrackerConfig(min_score=0.5), PoseBuffer(0.2, 5.0), stats)
    assert len(out) == 3 and stats.below_score_detections == 1  # 0.5 and NaN are kept


@pytest.mark.parametrize("fmt", ["mcap", "ros1"])
def test_min_score_filters_before_tracking(tmp_path: Path, fmt: str) -> None:
    spec = rl.LogSpec(duration_s=6.0)
    path = (
        rl.write_mcap(tmp_path / "l.mcap", spec)
        if fmt == "mcap"
        else rl.write_ros1_bag(tmp_path / "l.bag", spec)
    )
    cmap = CLASS_MAP if fmt == "ros1" else {}
    kept = run(RunConfig(inputs=(path,), model="cv", class_map=cmap, force=True))
    assert kept.tracker["below_score_detections"] == 0 and kept.agents_predicted > 0
    with pytest.raises(NothingPredictedError, match=r"detections scored below --min-score"):
        run(RunConfig(inputs=(path,), model="cv", class_map=cmap, force=True, min_score=0.95))


def test_min_score_option_is_checked(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = rl.write_mcap(tmp_path / "l.mcap", rl.LogSpec(duration_s=6.0))
    assert cli(["run", str(path), "--model", "cv", "--min-score", "1.5"]) == 2
    assert "--min-score must be in [0, 1]" in capsys.readouterr().err


@pytest.mark.data
@pytest.mark.skipif(
    not (KITTI / "kitti_pcnn_0012.bag").exists(), reason=f"real logs not found at {KITTI}"
)
def test_pointrcnn_bag_runs_with_the_default_threshold(tmp_path: Path) -> None:
    """PointRCNN's low-score boxes are left out by default; the drive is still predicted."""
    cmap = {
        1: AgentClass.VEHICLE,
        2: AgentClass.VEHICLE,
        3: AgentClass.PEDESTRIAN,
        4: AgentClass.CYCLIST,
    }
    s = run(
        RunConfig(
            inputs=(KITTI / "kitti_pcnn_0012.bag",),
            output=tmp_path / "o.mcap",
            model="cv",
            class_map=cmap,
        )
    )
    assert s.tracker["below_score_detections"] > 0 and s.agents_predicted > 0
    assert DEFAULT_MIN_SCORE > 0


@pytest.mark.data
@pytest.mark.skipif(
    not (KITTI / "kitti_aw_0012").exists(), reason=f"real logs not found at {KITTI}"
)
def test_tracks_carry_their_existence_probability(tmp_path: Path) -> None:
    """/silm/tracks and /silm/predictions: each track's existence, not a constant 1."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = tmp_path / "o.mcap"
    run(RunConfig(inputs=(KITTI / "kitti_aw_0012",), output=out, model="cv"))
    seen: dict[str, set[float]] = {"/silm/tracks": set(), "/silm/predictions": set()}
    with out.open("rb") as f:
        for _, ch, _, msg in make_reader(
            f, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages(topics=list(seen)):
            seen[ch.topic] |= {round(float(o.existence_probability), 6) for o in msg.objects}
    for topic, values in seen.items():
        assert values and all(0.5 < v <= 1.0 for v in values), topic
        assert min(values) < 1.0, topic  # young tracks are less sure
