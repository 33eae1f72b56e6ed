"""replay view on a real augmented log: generate → run (cv) → .rrd → read back and compare."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from replay.cli import main as cli
from replay.generate.scenario import ScenarioConfig, generate
from replay.generate.writers import write_mcap
from replay.pipeline.config import RunConfig
from replay.pipeline.run import run
from replay.view.reader import read_view_data
from replay.view.rerun_log import TIMELINE
from replay.view.rerun_out import write_rrd
from replay.view.rrd import read_rrd


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("view_e2e")
    raw = d / "scene.mcap"
    write_mcap(generate(ScenarioConfig(duration_s=6.0, agents=5, seed=3)), raw)
    aug = d / "scene.silm.mcap"
    run(RunConfig(inputs=(raw,), output=aug, model="cv"))
    return raw, aug


def _decoded(path: Path, topic: str) -> list[tuple[int, object]]:
    """Independent decode (mcap_ros2, from the schema in the file)."""
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [(m.log_time, d) for _, _, m, d in reader.iter_decoded_messages(topics=[topic])]


@pytest.fixture(scope="module")
def rrd(logs: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("rrd") / "scene.rrd"
    write_rrd(read_view_data(logs[1]), out)
    return read_rrd(out)


def _temporal(table):  # type: ignore[no-untyped-def]
    return table.filter(table.column(TIMELINE).is_valid())


def test_every_tracked_agent_has_a_box_with_its_positions(
    logs: tuple[Path, Path], rrd: dict
) -> None:
    tracks = _decoded(logs[1], "/silm/tracks")
    assert tracks
    seen: dict[int, list[tuple[int, float, float]]] = {}
    for t, msg in tracks:
        for o in msg.objects:  # type: ignore[attr-defined]
            tid = int.from_bytes(bytes(o.object_id.uuid)[4:], "big")
            p = o.kinematics.pose_with_covariance.pose.position
            seen.setdefault(tid, []).append((t, p.x, p.y))
    for tid, rows in seen.items():
        box = _temporal(rrd[f"world/agents/{tid}/box"]).to_pylist()
        data = [
            (int(r[TIMELINE].value), r["Boxes3D:centers"][0])
            for r in box
            if r.get("Boxes3D:centers")
        ]
        assert [t for t, _ in data] == [t for t, _, _ in rows]
        assert np.allclose([c[:2] for _, c in data], [(x, y) for _, x, y in rows], atol=1e-4)
        assert f"world/agents/{tid}/trail" in rrd


def test_metric_series_equal_the_logged_metrics(logs: tuple[Path, Path], rrd: dict) -> None:
    msgs = _decoded(logs[1], "/silm/metrics")
    scored = [(t, m.overall) for t, m in msgs if m.overall.scored > 0]  # type: ignore[attr-defined]
    assert scored
    series = _temporal(rrd["metrics/min_fde_m/all"])
    times = [int(v.value) for v in series.column(TIMELINE).to_pylist()]
    values = [v[0] for v in series.column("Scalars:scalars").to_pylist()]
    assert times == [t for t, _ in scored]
    assert values == pytest.approx([o.min_fde_m for _, o in scored], rel=1e-5)
    agent_series = [k for k in rrd if k.startswith("metrics/agents/") and k.endswith("/min_fde_m")]
    n_agent_rows = sum(len(_temporal(rrd[k])) for k in agent_series)
    assert n_agent_rows == sum(len(m.agents) for _, m in msgs)  # type: ignore[attr-defined]


def test_predictions_reference_and_keypoints(logs: tuple[Path, Path], rrd: dict) -> None:
    preds = _decoded(logs[1], "/silm/predictions")
    obj = next(o for _, m in preds for o in m.objects)  # type: ignore[attr-defined]
    tid = int.from_bytes(bytes(obj.object_id.uuid)[4:], "big")
    rows = [
        r
        for r in _temporal(rrd[f"world/agents/{tid}/predictions"]).to_pylist()
        if r.get("LineStrips3D:strips")
    ]
    first = rows[0]["LineStrips3D:strips"]
    assert len(first) == len(obj.kinematics.predicted_paths)
    assert len(first[0]) == len(obj.kinematics.predicted_paths[0].path)
    assert any(k.endswith("/reference") for k in rrd)
    assert any(k.startswith("world/agents/") and k.endswith("/keypoints") for k in rrd)
    assert "world/ego/box" in rrd and "world/ego/path" in rrd


def test_cli_save_and_predict(logs: tuple[Path, Path], tmp_path: Path) -> None:
    raw, aug = logs
    out = tmp_path / "a.rrd"
    assert cli(["view", str(aug), "--save", str(out)]) == 0
    assert "metrics/min_ade_m/all" in read_rrd(out)
    pred = tmp_path / "p.rrd"
    assert cli(["view", str(raw), "--predict", "--model", "cv", "--save", str(pred)]) == 0
    entities = read_rrd(pred)
    assert any(k.endswith("/predictions") for k in entities)
    bogus = tmp_path / "x.mcap"
    bogus.write_bytes(b"not a log")
    assert cli(["view", str(bogus), "--save", str(tmp_path / "b.rrd")]) == 2


def test_predict_on_the_ros1_fixture(tmp_path: Path) -> None:
    bag = Path(__file__).resolve().parents[2] / "fixtures" / "intersection_ros1.bag"
    if not bag.exists():
        pytest.skip("fixtures not generated")
    out = tmp_path / "ros1.rrd"
    assert (
        cli(
            [
                "view",
                str(bag),
                "--predict",
                "--model",
                "cv",
                "--class-map",
                "1=car,2=pedestrian,3=cyclist",
                "--save",
                str(out),
            ]
        )
        == 0
    )
    entities = read_rrd(out)
    boxes = [k for k in entities if k.startswith("world/agents/") and k.endswith("/box")]
    assert boxes and "metrics/min_fde_m/all" in entities and "world/ego/box" in entities
