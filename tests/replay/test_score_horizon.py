"""Error vs. horizon, rebuilt from the augmented log, agrees with the pipeline's own scores.

The mean over the F steps of the minADE mode's displacement is, by definition,
minADE; so the per-horizon means (all agents have every step) must average to
the run summary's minADE. This checks the reference future (ground-truth
pairing) the view and the report rebuild from the log.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from replay.pipeline.config import RunConfig
from replay.pipeline.run import run
from replay.score.horizon import horizon_errors_of_log
from tracking.types import parse_class_map

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures"


@pytest.mark.parametrize(
    ("name", "class_map"),
    [
        ("intersection_vision_msgs.mcap", ""),
        ("intersection_ros1.bag", "1=car,2=pedestrian,3=cyclist"),
    ],
)
def test_horizon_means_average_to_the_run_min_ade(
    name: str, class_map: str, tmp_path: Path
) -> None:
    src = FIXTURES / name
    if not src.exists():
        pytest.skip("fixtures not generated")
    out = tmp_path / "out.silm.mcap"
    summary = run(
        RunConfig(inputs=(src,), output=out, model="cv", class_map=parse_class_map(class_map))
    )
    overall = summary.metrics["overall"]
    assert overall["scored"] > 0
    hz = horizon_errors_of_log(out)
    assert [h.scored for h in hz] == [overall["scored"]] * len(hz)
    assert [h.horizon_s for h in hz] == pytest.approx([0.5 * (i + 1) for i in range(len(hz))])
    assert sum(h.mean_de_m for h in hz) / len(hz) == pytest.approx(overall["min_ade_m"], rel=1e-6)
    assert hz[-1].mean_de_m >= overall["min_fde_m"] - 1e-9  # the minADE mode's FDE >= minFDE
