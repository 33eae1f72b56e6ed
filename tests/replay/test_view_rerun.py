"""The Rerun sink: ViewData → .rrd → read back, entity by entity."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from replay.view.data import (
    AgentRows,
    EgoSeries,
    KeypointRows,
    MetricSeries,
    PredictionRows,
    ViewData,
)
from replay.view.reference import reference_futures
from replay.view.rerun_log import TIMELINE, ViewConfig
from replay.view.rerun_out import write_rrd
from replay.view.rrd import blueprint_views, read_rrd
from tracking.keypoints import SKELETONS
from tracking.types import AgentClass

DT_NS = 100_000_000


def _agents() -> AgentRows:
    # agent 7 (vehicle) on frames 0..9 moving +x at 1 m/frame; agent 9 (pedestrian) on frames 0..4.
    t = [i * DT_NS for i in range(10)] + [i * DT_NS for i in range(5)]
    ids = [7] * 10 + [9] * 5
    cls = [AgentClass.VEHICLE] * 10 + [AgentClass.PEDESTRIAN] * 5
    xyz = [(float(i), 0.0, 0.8) for i in range(10)] + [(0.0, 5.0 + 0.1 * i, 0.9) for i in range(5)]
    return AgentRows(
        t_ns=np.array(t, dtype=np.int64),
        track_id=np.array(ids, dtype=np.int64),
        agent_class=np.array([int(c) for c in cls], dtype=np.int64),
        xyz_m=np.array(xyz),
        yaw_rad=np.zeros(15),
        size_m=np.tile([4.0, 2.0, 1.6], (15, 1)),
        frame_t_ns=np.arange(10, dtype=np.int64) * DT_NS,
    )


def _view() -> ViewData:
    agents = _agents()
    ego = EgoSeries(
        t_ns=np.arange(10, dtype=np.int64) * DT_NS,
        xyz_m=np.column_stack([np.arange(10.0), -3 * np.ones(10), np.zeros(10)]),
        yaw_rad=np.zeros(10),
    )
    pred = PredictionRows(
        t_ns=np.array([0, 0, 2 * DT_NS], dtype=np.int64),
        track_id=np.array([7, 9, 7]),
        agent_class=np.array([1, 2, 1]),
        paths_xyz_m=[np.random.default_rng(i).normal(size=(3, 4, 3)) for i in range(3)],
        confidence=[np.array([0.6, 0.3, 0.1])] * 3,
        dt_s=np.full(3, 0.1),
    )
    kp = KeypointRows(
        t_ns=np.array([0, DT_NS], dtype=np.int64),
        track_id=np.array([9, -1]),
        agent_class=np.array([2, 2]),
        xyz_m=np.arange(54, dtype=float).reshape(2, 9, 3),
        confidence=np.full((2, 9), 0.5),
    )
    per_class = {
        "all": {
            "min_ade_m": np.array([0.5, 0.7]),
            "min_fde_m": np.array([1.0, 1.5]),
            "miss_rate": np.array([0.0, 0.5]),
            "scored": np.array([2.0, 2.0]),
        },
        "vehicle": {
            "min_ade_m": np.array([0.4, np.nan]),
            "min_fde_m": np.array([0.8, np.nan]),
            "miss_rate": np.array([0.0, np.nan]),
            "scored": np.array([1.0, 0.0]),
        },
    }
    metrics = MetricSeries(
        t_ns=np.array([0, 2 * DT_NS], dtype=np.int64),
        per_class=per_class,
        agent_t_ns=np.array([0, 2 * DT_NS], dtype=np.int64),
        agent_track_id=np.array([7, 7]),
        agent_min_ade_m=np.array([0.4, 0.9]),
        agent_min_fde_m=np.array([0.8, 2.5]),
        agent_miss=np.array([False, True]),
    )
    return ViewData(
        ego=ego,
        agents=agents,
        keypoints=kp,
        predictions=pred,
        reference=reference_futures(pred, agents),
        metrics=metrics,
        source_path="synthetic.silm.mcap",
    )


@pytest.fixture(scope="module")
def rrd(tmp_path_factory: pytest.TempPathFactory) -> dict:
    path = tmp_path_factory.mktemp("view") / "out.rrd"
    stats = write_rrd(_view(), path, ViewConfig(trail_s=0.25))
    assert path.stat().st_size > 0 and stats.entities > 10
    return read_rrd(path)


def _temporal(table):  # type: ignore[no-untyped-def]
    return table.filter(table.column(TIMELINE).is_valid())


def _times(table) -> list[int]:  # type: ignore[no-untyped-def]
    return [int(v.value) for v in _temporal(table).column(TIMELINE).to_pylist()]


def _scalars(table) -> list[float]:  # type: ignore[no-untyped-def]
    return [v[0] for v in _temporal(table).column("Scalars:scalars").to_pylist()]


def test_entities_follow_the_convention(rrd: dict) -> None:
    expected = {
        "world/ego/box",
        "world/ego/path",
        "world/agents/7/box",
        "world/agents/7/trail",
        "world/agents/9/box",
        "world/agents/9/keypoints",
        "world/agents/9/skeleton",
        "world/agents/7/predictions",
        "world/agents/9/predictions",
        "world/agents/7/reference",
        "world/keypoints/unmatched/keypoints",
        "metrics/min_ade_m/all",
        "metrics/min_fde_m/vehicle",
        "metrics/miss_rate/all",
        "metrics/scored/all",
        "metrics/agents/7/min_fde_m",
        "metrics/agents/7/miss",
    }
    assert expected <= set(rrd)
    assert "metrics/min_ade_m/pedestrian" not in rrd


def test_boxes_carry_positions_labels_and_are_cleared_when_the_agent_leaves(rrd: dict) -> None:
    box9 = rrd["world/agents/9/box"]
    rows = box9.to_pylist()
    data_rows = [r for r in rows if r.get("Boxes3D:centers")]
    assert len(data_rows) == 5
    assert data_rows[2]["Boxes3D:centers"][0] == pytest.approx([0.0, 5.2, 0.9])
    assert data_rows[0]["Boxes3D:labels"] == ["pedestrian 9"]
    assert data_rows[0]["Boxes3D:half_sizes"][0] == pytest.approx([2.0, 1.0, 0.8])
    # frame 5 has no agent 9: a clear row there, after the last box
    assert max(_times(box9)) == 5 * DT_NS
    assert len(rows) == 6


def test_trail_holds_the_last_trail_s_of_positions(rrd: dict) -> None:
    trail = rrd["world/agents/7/trail"].to_pylist()
    last = trail[-1]["LineStrips3D:strips"][0]
    # trail_s = 0.25 s at 10 Hz: current frame + 2 before
    assert [p[0] for p in last] == pytest.approx([7.0, 8.0, 9.0])


def test_predictions_have_k_strips_with_confidence_alpha(rrd: dict) -> None:
    table = rrd["world/agents/7/predictions"]
    rows = [r for r in table.to_pylist() if r.get("LineStrips3D:strips")]
    assert len(rows) == 2
    strips = rows[0]["LineStrips3D:strips"]
    assert len(strips) == 3 and len(strips[0]) == 4
    alphas = [c & 0xFF for c in rows[0]["LineStrips3D:colors"]]
    assert alphas[0] > alphas[1] > alphas[2]


def test_reference_is_the_later_track_positions(rrd: dict) -> None:
    ref = rrd["world/agents/7/reference"].to_pylist()
    first = next(r for r in ref if r.get("LineStrips3D:strips"))["LineStrips3D:strips"][0]
    assert [p[0] for p in first] == pytest.approx([0.0, 1.0, 2.0, 3.0])


def test_metric_series_values_and_timeline(rrd: dict) -> None:
    ade = rrd["metrics/min_ade_m/all"]
    assert _times(ade) == [0, 2 * DT_NS]
    assert _scalars(ade) == pytest.approx([0.5, 0.7])
    veh = rrd["metrics/min_fde_m/vehicle"]
    assert _scalars(veh) == pytest.approx([0.8])
    miss = rrd["metrics/agents/7/miss"]
    assert _scalars(miss) == [0.0, 1.0]


def test_no_row_on_rerun_log_time_for_columns(rrd: dict) -> None:
    # send_columns rows carry only message_log_time (Rerun's own log_time is not used)
    assert "log_time" not in rrd["world/agents/7/box"].column_names or all(
        v is None for v in rrd["world/agents/7/box"].column("log_time").to_pylist()[:5]
    )


def test_reference_with_ground_truth_pairs_by_distance() -> None:
    agents = _agents()
    gt = AgentRows(
        t_ns=agents.t_ns,
        track_id=agents.track_id + 100,
        agent_class=agents.agent_class,
        xyz_m=agents.xyz_m + np.array([0.5, 0.0, 0.0]),
        yaw_rad=agents.yaw_rad,
        size_m=agents.size_m,
        frame_t_ns=agents.frame_t_ns,
    )
    pred = PredictionRows(
        t_ns=np.array([0], dtype=np.int64),
        track_id=np.array([7]),
        agent_class=np.array([1]),
        paths_xyz_m=[np.zeros((2, 3, 3))],
        confidence=[np.array([0.5, 0.5])],
        dt_s=np.array([0.1]),
    )
    ref = reference_futures(pred, agents, gt)[0]
    assert ref[:, 0] == pytest.approx([0.5, 1.5, 2.5])
    far = reference_futures(pred, agents, gt, match_radius_m=0.1)[0]
    assert np.isnan(far).all()


def test_write_to_unwritable_path_raises(tmp_path: Path) -> None:
    from replay.view.rerun_out import ViewError

    with pytest.raises(ViewError):
        write_rrd(_view(), tmp_path / "missing" / "dir" / "x.rrd")


def test_blueprint_opens_3d_scene_beside_metric_plots(tmp_path: Path) -> None:
    path = tmp_path / "bp.rrd"
    write_rrd(_view(), path)
    views = blueprint_views(path)
    assert ("3D", "world", "scene (map)") in views
    plots = {origin for kind, origin, _ in views if kind == "TimeSeries"}
    assert {"metrics/min_ade_m", "metrics/min_fde_m", "metrics/miss_rate"} <= plots


def test_keypoints_and_skeleton_values(rrd: dict) -> None:
    pts = _temporal(rrd["world/agents/9/keypoints"]).to_pylist()[0]["Points3D:positions"]
    assert pts[1] == pytest.approx([3.0, 4.0, 5.0])
    skel = _temporal(rrd["world/agents/9/skeleton"]).to_pylist()[0]["LineStrips3D:strips"]
    assert len(skel) == len(SKELETONS[AgentClass.PEDESTRIAN])
    assert skel[0] == [pytest.approx([3.0, 4.0, 5.0]), pytest.approx([6.0, 7.0, 8.0])]  # (1, 2)
