"""Detections in any frame reach the world through the log's TF tree (static, dynamic, hops).

Unit tests of :mod:`replay.decode.tf` and :mod:`replay.decode.placement`, then whole runs
on synthetic logs recorded as real stacks record them (detections in a lidar frame, the ego
in TF only, a ``world`` or ``odom`` root, a latched ``/tf_static``), a log whose detections
cannot be placed (exit 2 with the reason, and ``replay info`` says so first), and the real
KITTI bags where ``../shared/data`` exists.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace as Ns

import numpy as np
import pytest
import replaylogs as rl
from mcap.reader import make_reader

from replay.cli import main as cli
from replay.commands.info import log_info
from replay.decode.placement import Placement
from replay.decode.tf import Rigid, TfTree
from replay.pipeline.config import RunConfig
from replay.pipeline.run import NothingPredictedError, run
from tracking.ingest import DetectionColumns
from tracking.types import AgentClass

CLASS_MAP = {1: AgentClass.VEHICLE, 2: AgentClass.PEDESTRIAN, 3: AgentClass.CYCLIST}
CLASS_ARG = "1=car,2=pedestrian,3=cyclist"
KITTI_LOGS = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "kitti_logs"


def _q(yaw: float, roll: float = 0.0) -> Ns:
    """Quaternion of roll about x then yaw about z."""
    cy, sy, cr, sr = math.cos(yaw / 2), math.sin(yaw / 2), math.cos(roll / 2), math.sin(roll / 2)
    return Ns(x=cy * sr, y=sy * sr, z=sy * cr, w=cy * cr)


def _tf(
    parent: str, child: str, t_ns: int, x: float, y: float, z: float, yaw: float, roll: float = 0.0
) -> Ns:
    return Ns(
        header=Ns(frame_id=parent, stamp=Ns(sec=t_ns // 10**9, nanosec=t_ns % 10**9)),
        child_frame_id=child,
        transform=Ns(translation=Ns(x=x, y=y, z=z), rotation=_q(yaw, roll)),
    )


def _msg(*tfs: Ns) -> Ns:
    return Ns(transforms=list(tfs))


def test_tree_composes_static_and_dynamic_hops_and_interpolates() -> None:
    tree = TfTree()
    tree.add(_msg(_tf("/base_link", "velo", 0, 1.0, 0.0, 1.5, 0.0)), static=True)
    tree.add(_msg(_tf("world", "odom", 0, 10.0, 0.0, 0.0, math.pi / 2)))
    tree.add(_msg(_tf("odom", "base_link", 0, 0.0, 0.0, 0.0, 0.0)))
    tree.add(_msg(_tf("odom", "base_link", 2_000_000_000, 2.0, 0.0, 0.0, 0.0)))
    assert tree.root("velo") == "world" and tree.ancestors("velo") == [
        "velo",
        "base_link",
        "odom",
        "world",
    ]
    tf = tree.lookup("world", "velo", 1_000_000_000)  # base_link at x = 1 in odom, halfway
    assert tf is not None
    np.testing.assert_allclose(tf.R @ [1.0, 0.0, 0.0] + tf.t, [10.0, 3.0, 1.5], atol=1e-12)
    assert tf.yaw_rad == pytest.approx(math.pi / 2)
    back = tree.lookup("velo", "world", 1_000_000_000)  # the other way round: the inverse
    assert back is not None
    np.testing.assert_allclose(back.compose(tf).R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(back.compose(tf).t, 0.0, atol=1e-12)
    # held past the end for 1.5 of the last interval (2 s here), not extrapolated beyond;
    # world -> odom, published once, holds for ever
    assert tree.lookup("world", "velo", 4_900_000_000) is not None
    assert tree.lookup("world", "velo", 5_100_000_000) is None
    assert tree.lookup("world", "camera", 0) is None  # not in the tree


def test_tree_counts_degenerate_transforms() -> None:
    tree = TfTree()
    bad = _tf("map", "base_link", 0, 0.0, 0.0, 0.0, 0.0)
    bad.transform.rotation = Ns(x=0.0, y=0.0, z=0.0, w=0.0)
    nan = _tf("map", "base_link", 0, float("nan"), 0.0, 0.0, 0.0)
    assert tree.add(_msg(bad, nan, _tf("map", "map", 0, 0, 0, 0, 0))) == []
    assert tree.bad_transforms == 3


def test_placement_moves_a_sensor_frame_into_the_world_in_3d() -> None:
    tree = TfTree()
    # a lidar 1.5 m up, rolled by 0.1 rad; the ego at (100, 50) heading +y
    tree.add(_msg(_tf("base_link", "velo", 0, 0.8, 0.0, 1.5, 0.0, roll=0.1)), static=True)
    tree.add(_msg(_tf("world", "base_link", 5, 100.0, 50.0, 0.0, math.pi / 2)))
    place = Placement(tree, "world", "base_link", ego_from_tf=True, ego_chain=["base_link"])
    vals = np.array([[10.0, 2.0, -1.0, 0.0, 4.0, 2.0, 1.5], [5.0, 0.0, 0.0, 0.3, 1, 1, 1]])
    cols = DetectionColumns(
        5, ["velo", "velo"], vals.copy(), [AgentClass.VEHICLE] * 2, [None, None], [None, None]
    )
    out = place.frame(cols)
    assert isinstance(out, DetectionColumns) and out.frame_ids == ["map", "map"]
    T = Rigid.of(Ns(x=0.8, y=0.0, z=1.5), _q(0.0, 0.1))
    W = Rigid.of(Ns(x=100.0, y=50.0, z=0.0), _q(math.pi / 2))
    expect = W.compose(T)
    np.testing.assert_allclose(out.vals[:, :3], vals[:, :3] @ expect.R.T + expect.t, atol=1e-12)
    head = np.array([math.cos(0.3), math.sin(0.3), 0.0]) @ expect.R.T
    assert out.vals[1, 3] == pytest.approx(math.atan2(head[1], head[0]))
    assert out.vals[0, 3] == pytest.approx(math.pi / 2)  # roll about x keeps the x axis
    assert place.as_dict()["detection_frames"]["velo"] == {
        "detections": 2,
        "placed": 2,
        "how": "tf -> world",
        "reason": "",
    }


def test_placement_counts_what_it_cannot_place_with_the_reason() -> None:
    tree = TfTree()
    tree.add(_msg(_tf("map", "base_link", 0, 0.0, 0.0, 0.0, 0.0)))
    tree.add(_msg(_tf("camera_root", "camera", 0, 0.0, 0.0, 0.0, 0.0)), static=True)
    place = Placement(tree, "map", "base_link", ego_from_tf=True, ego_chain=["base_link"])
    for frame in ("camera", "radar"):
        cols = DetectionColumns(
            0, [frame] * 3, np.ones((3, 7)), [AgentClass.VEHICLE] * 3, [None] * 3, [None] * 3
        )
        assert place.frame(cols).frame_ids == [frame] * 3  # left for the tracker to skip
    problem = place.problem()
    assert problem is not None and "6 of 6 detections (100 %)" in problem
    assert "not connected to the world frame 'map'" in problem
    assert "'radar' is not in the log's TF" in problem


# --------------------------------------------------------------------- whole runs
def _tracks_xy(path: Path, frame: str = "map") -> dict[int, list[tuple[float, float]]]:
    """Track positions per output message stamp, sorted; every message in ``frame``."""
    from mcap_ros1.decoder import DecoderFactory as Ros1
    from mcap_ros2.decoder import DecoderFactory as Ros2

    out: dict[int, list[tuple[float, float]]] = {}
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[Ros1(), Ros2()])
        for _, _, msg, ros in reader.iter_decoded_messages(topics=["/silm/tracks"]):
            assert ros.header.frame_id == frame
            out[msg.log_time] = sorted(
                (
                    round(o.kinematics.pose_with_covariance.pose.position.x, 3),
                    round(o.kinematics.pose_with_covariance.pose.position.y, 3),
                )
                for o in ros.objects
            )
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict[int, list[tuple[float, float]]]:
    """Tracks of the plain log: detections in base_link, odometry ego, ``map`` root."""
    d = tmp_path_factory.mktemp("frames_ref")
    path = rl.write_ros1_bag(d / "ref.bag", rl.LogSpec(duration_s=8.0))
    cfg = RunConfig(inputs=(path,), model="cv", class_map=CLASS_MAP)
    assert run(cfg).agents_predicted > 0
    return _tracks_xy(cfg.output_path())


@pytest.mark.parametrize(
    "spec",
    [
        rl.LogSpec(duration_s=8.0, det_frame="lidar", world="world", odometry=False),
        rl.LogSpec(duration_s=8.0, det_frame="lidar", world="world", odometry=False, odom_hop=True),
        rl.LogSpec(duration_s=8.0, det_frame="lidar", world="odom"),
        rl.LogSpec(duration_s=8.0, world="odom", odometry=False),
        rl.LogSpec(
            duration_s=8.0, det_frame="lidar", world="world", odometry=False, ego="base_footprint"
        ),
    ],
    ids=[
        "lidar-world-tf",
        "lidar-world-odom-base-tf",
        "lidar-odom-odometry",
        "odom-tf",
        "lidar-world-tf-base-footprint",
    ],
)
def test_ros1_stack_conventions_give_the_same_tracks(
    tmp_path: Path, spec: rl.LogSpec, reference: dict[int, list[tuple[float, float]]]
) -> None:
    """Same drive, recorded as ROS 1 stacks do: the same agents where they are in the world."""
    path = rl.write_ros1_bag(tmp_path / "log.bag", spec)
    cfg = RunConfig(inputs=(path,), model="cv", class_map=CLASS_MAP)
    summary = run(cfg)
    assert summary.frames["world_frame"] == spec.world
    assert summary.frames["unplaced_detections"] == 0 and summary.problems == []
    assert summary.tracker["unknown_frame_detections"] == 0
    assert summary.tracker["wrong_frame_poses"] == 0
    got = _tracks_xy(cfg.output_path(), spec.world)  # in the log's own world frame
    assert got.keys() == reference.keys()
    for t, xy in reference.items():
        np.testing.assert_allclose(got[t], xy, atol=2e-3)


def test_unplaceable_detections_fail_loudly_and_info_says_so_first(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = rl.write_ros1_bag(tmp_path / "cam.bag", rl.LogSpec(duration_s=6.0, det_frame="camera"))
    info = log_info([path])
    assert info["frames"]["placement"]["camera"].startswith("not placed")
    assert info["run_problem"] is not None and "camera" in info["run_problem"]
    with pytest.raises(NothingPredictedError, match=r"could not be placed.*'camera'"):
        run(RunConfig(inputs=(path,), model="cv", class_map=CLASS_MAP))
    out = tmp_path / "out.mcap"
    assert cli(["run", str(path), "--model", "cv", "--class-map", CLASS_ARG, "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "no agent was predicted" in err and "'camera' is not in the log's TF" in err
    assert not out.exists()


# ------------------------------------------------------------------ real KITTI logs
needs_kitti = pytest.mark.skipif(
    not (KITTI_LOGS / "kitti_0004.bag").exists(), reason=f"real logs not found at {KITTI_LOGS}"
)


@pytest.mark.data
@needs_kitti
@pytest.mark.parametrize("name", ["kitti_0004.bag", "kitti_pcnn_0004.bag"])
def test_kitti_ros1_bag_detections_in_velo_link_are_placed(tmp_path: Path, name: str) -> None:
    """The bags of ``kitti_logs``: velo_link detections, world -> base_link TF, latched static."""
    info = log_info([KITTI_LOGS / name])
    assert info["frames"]["world_frame"] == "world" and info["run_problem"] is None
    assert info["frames"]["placement"] == {"velo_link": "tf -> world"}
    cfg = RunConfig(
        inputs=(KITTI_LOGS / name,),
        output=tmp_path / "o.mcap",
        model="cv",
        class_map={
            1: AgentClass.VEHICLE,
            2: AgentClass.VEHICLE,
            3: AgentClass.PEDESTRIAN,
            4: AgentClass.CYCLIST,
        },
    )
    s = run(cfg)
    assert s.agents_predicted > 100 and s.problems == []
    placed = s.frames["detection_frames"]["velo_link"]["placed"]
    assert placed == s.tracker["detections"] + s.tracker["below_score_detections"] > 0
    assert s.tracker["unknown_frame_detections"] == s.tracker["wrong_frame_poses"] == 0


def test_ground_truth_in_another_frame_is_moved_into_the_world(tmp_path: Path) -> None:
    """Odometry in ``odom``, ground truth in ``map`` (``map -> odom`` in /tf_static): the same
    scores as the log whose ground truth is in the world frame; without the edge, a warning."""
    plain = run(
        RunConfig(
            inputs=(rl.write_mcap(tmp_path / "a.mcap", rl.LogSpec(duration_s=10.0, world="odom")),),
            model="cv",
        )
    )
    moved = run(
        RunConfig(
            inputs=(
                rl.write_mcap(
                    tmp_path / "b.mcap", rl.LogSpec(duration_s=10.0, world="odom", gt_frame="map")
                ),
            ),
            model="cv",
        )
    )
    assert plain.scoring.startswith("ground truth") and plain.agents_scored > 0
    assert moved.agents_scored == plain.agents_scored
    assert moved.metrics["overall"]["min_fde_m"] == pytest.approx(
        plain.metrics["overall"]["min_fde_m"], abs=1e-6
    )
    assert moved.frames["unplaced_ground_truth_messages"] == {}
    # the same ground truth without the edge that places it
    place = Placement(TfTree(), "odom", "base_link")
    from replay.decode.ground_truth import GtColumns

    gt = GtColumns(5, "map", [b"k"], [AgentClass.VEHICLE], np.zeros((1, 2)))
    assert place.ground_truth(gt) is None and place.gt_unplaced == {"map": 1}
