"""base_link -> map with the interpolated ego pose; tolerance; pass-through of map detections."""

from __future__ import annotations

import math

import numpy as np
import pytest
from trackhelpers import det, frame, pose

from tracking.config import TrackerConfig
from tracking.egopose import PoseBuffer, PoseLookup
from tracking.keypoints import derived_keypoints
from tracking.tracker import MultiObjectTracker
from tracking.types import AgentClass


def _ego(t: float) -> tuple[float, float, float]:
    """A turning ego: a circle of radius 20 m at 8 m/s."""
    a = 0.4 * t
    return 20.0 * math.sin(a), 20.0 * (1.0 - math.cos(a)), a


def _to_base(xy_map: tuple[float, float], t: float) -> tuple[float, float]:
    ex, ey, yaw = _ego(t)
    dx, dy = xy_map[0] - ex, xy_map[1] - ey
    # map -> base_link
    return math.cos(yaw) * dx + math.sin(yaw) * dy, -math.sin(yaw) * dx + math.cos(yaw) * dy


def test_static_object_stays_put_in_map_from_a_moving_ego() -> None:
    trk = MultiObjectTracker(TrackerConfig(confirm_hits=1))
    obj = (15.0, 25.0)
    for k in range(40):
        t = k * 0.1
        trk.add_ego_pose(pose(t, *_ego(t)))
        trk.add_ego_pose(pose(t + 0.05, *_ego(t + 0.05)))  # poses a little ahead
        xb, yb = _to_base(obj, t)
        yaw_b = 0.3 - _ego(t)[2]  # the object faces 0.3 rad in map
        trk.update(
            frame(t, [det(t, xb, yb, frame_id="base_link", yaw=yaw_b)], frame_id="base_link")
        )
    (tr,) = trk.active_tracks()
    xy = np.array([(s.x_m, s.y_m) for s in tr.states])
    np.testing.assert_allclose(xy, np.broadcast_to(obj, xy.shape), atol=1e-9)
    assert abs(tr.last.yaw_rad - 0.3) < 1e-6
    assert abs(tr.last.vx_mps) < 1e-6 and abs(tr.last.vy_mps) < 1e-6
    assert trk.stats.no_pose_frames == 0 and trk.stats.nearest_pose_frames == 0


def test_pose_is_interpolated_between_stamps() -> None:
    buf = PoseBuffer(tolerance_s=0.2, keep_s=10.0)
    buf.add(pose(0.0, 0.0, 0.0, math.pi - 0.1))
    buf.add(pose(0.1, 1.0, 2.0, -math.pi + 0.1))  # yaw crosses +-pi
    p, how = buf.lookup(round(0.025e9))
    assert how is PoseLookup.INTERPOLATED
    assert p is not None
    assert p.x_m == pytest.approx(0.25) and p.y_m == pytest.approx(0.5)
    assert math.cos(p.yaw_rad) == pytest.approx(math.cos(math.pi - 0.05))
    assert math.sin(p.yaw_rad) == pytest.approx(math.sin(math.pi - 0.05))


def test_nearest_pose_within_tolerance_is_used_and_counted() -> None:
    trk = MultiObjectTracker(TrackerConfig(pose_tolerance_s=0.2))
    trk.add_ego_pose(pose(0.0, 10.0, 0.0, 0.0))
    trk.update(frame(0.15, [det(0.15, 1.0, 0.0, frame_id="base_link")], frame_id="base_link"))
    assert trk.stats.nearest_pose_frames == 1
    (tr,) = trk.active_tracks(confirmed_only=False)
    assert tr.last.x_m == pytest.approx(11.0)


def test_detection_without_pose_in_tolerance_is_skipped_and_counted() -> None:
    trk = MultiObjectTracker(TrackerConfig(pose_tolerance_s=0.2))
    trk.update(frame(0.0, [det(0.0, 1.0, 0.0, frame_id="base_link")], frame_id="base_link"))
    trk.add_ego_pose(pose(0.5, 0.0, 0.0, 0.0))
    trk.update(frame(1.0, [det(1.0, 1.0, 0.0, frame_id="base_link")] * 2, frame_id="base_link"))
    trk.add_ego_pose(pose(2.0, 0.0, 0.0, 0.0))
    trk.update(
        frame(1.25, [det(1.25, 1.0, 0.0, frame_id="base_link")], frame_id="base_link")
    )  # gap 0.75 s
    assert trk.stats.no_pose_frames == 3
    assert trk.stats.no_pose_detections == 4
    assert trk.active_tracks(confirmed_only=False) == []


def test_map_detections_pass_through_without_pose() -> None:
    trk = MultiObjectTracker(TrackerConfig(confirm_hits=1))
    trk.update(frame(0.0, [det(0.0, 3.0, 4.0, yaw=1.0)]))
    (tr,) = trk.active_tracks()
    assert (tr.last.x_m, tr.last.y_m, tr.last.yaw_rad) == (3.0, 4.0, 1.0)


def test_keypoints_move_with_their_detection_into_map() -> None:
    trk = MultiObjectTracker(TrackerConfig(confirm_hits=1))
    ex, ey, yaw = 5.0, -2.0, 0.7
    trk.add_ego_pose(pose(0.0, ex, ey, yaw, z=1.0))
    kp = derived_keypoints(AgentClass.PEDESTRIAN, 3.0, 1.0, 0.0, 0.2, 0.6, 0.6, 1.7)
    d = det(
        0.0,
        3.0,
        1.0,
        AgentClass.PEDESTRIAN,
        frame_id="base_link",
        yaw=0.2,
        size=(0.6, 0.6, 1.7),
        keypoints=kp,
    )
    trk.update(frame(0.0, [d], frame_id="base_link"))
    (tr,) = trk.active_tracks()
    got = tr.last.keypoints
    assert got is not None and got.derived
    c, s = math.cos(yaw), math.sin(yaw)
    want_x = ex + c * kp.xyz_m[:, 0] - s * kp.xyz_m[:, 1]
    want_y = ey + s * kp.xyz_m[:, 0] + c * kp.xyz_m[:, 1]
    np.testing.assert_allclose(got.xyz_m[:, 0], want_x)
    np.testing.assert_allclose(got.xyz_m[:, 1], want_y)
    np.testing.assert_allclose(got.xyz_m[:, 2], kp.xyz_m[:, 2] + 1.0)
    # and the map keypoints still sit on the map position of the pedestrian's box
    assert (
        np.hypot(got.xyz_m[:, 0].mean() - tr.last.x_m, got.xyz_m[:, 1].mean() - tr.last.y_m) < 0.5
    )


def test_pose_buffer_memory_is_bounded() -> None:
    buf = PoseBuffer(tolerance_s=0.2, keep_s=2.0)
    for k in range(10_000):  # 1000 s at 10 Hz
        assert buf.add(pose(k * 0.1, float(k), 0.0, 0.0)) is None
    assert len(buf) <= 20 + 65 + 1
    p, how = buf.lookup(round(999.85e9))
    assert how is PoseLookup.INTERPOLATED and p is not None and p.x_m == pytest.approx(9998.5)


@pytest.mark.parametrize("as_block", [False, True], ids=["list", "block"])
@pytest.mark.parametrize("frame_id", ["base_link", "map", "mixed"])
def test_ingested_keypoints_equal_transform_keypoints_all(frame_id: str, as_block: bool) -> None:
    """The keypoint rows ``ingest`` moves into map (its fast path) hold exactly the numbers of
    ``transform_keypoints_all`` (the reference), also with missing keypoints and faults; the
    same from the columns' keypoints as a list and as a ``KeypointBlock``."""
    from tracking.ingest import DetectionColumns, KeypointBlock, ingest
    from tracking.keypoints import transform_keypoints_all
    from tracking.stats import TrackerStats
    from tracking.store import KP_CONF, KP_FLAG, KP_XYZ

    rng = np.random.default_rng(2)
    cfg = TrackerConfig()
    poses = PoseBuffer(cfg.pose_tolerance_s, cfg.pose_buffer_s)
    poses.add(pose(0.0, 0.0, 0.0, 0.0))
    poses.add(pose(0.2, 3.0, -1.0, 1.1, z=0.4))
    dets = []
    for i in range(12):
        x0, y = float(rng.normal(0.0, 20.0)), float(rng.normal(0.0, 20.0))
        kp = None
        if i % 4:  # on the box (keypoints far off it are dropped as damaged)
            kp = derived_keypoints(AgentClass.VEHICLE, x0, y, 0.0, 0.3 * i, 4.0, 1.8, 1.5)
        fid = ("map" if i % 3 == 0 else "base_link") if frame_id == "mixed" else frame_id
        x = math.nan if i == 5 else x0  # a fault, left out
        dets.append(det(0.1, x, y, frame_id=fid, keypoints=kp))
    f = frame(0.1, dets, frame_id=dets[0].frame_id)
    cols = DetectionColumns.of(f)
    if as_block:
        cols.keypoints = KeypointBlock.of(cols.keypoints)  # type: ignore[arg-type]
    out = ingest(cols, cfg, poses, TrackerStats())
    p, _ = poses.lookup(f.t_ns)
    assert p is not None
    kept = [d for d in dets if math.isfinite(d.x_m)]
    assert len(out) == len(kept) and out.kp.shape[0] == len(kept) + 1
    assert not out.kp[-1].any()  # the row of "no keypoints"
    for d, row in zip(kept, out.kp[:-1], strict=True):
        if d.keypoints is None:
            assert not row.any()
            continue
        want = d.keypoints
        if d.frame_id == "base_link":
            (want,) = transform_keypoints_all([want], p.x_m, p.y_m, p.z_m, p.yaw_rad)
        assert np.array_equal(row[: KP_CONF - KP_XYZ].reshape(9, 3), want.xyz_m)
        assert np.array_equal(row[KP_CONF - KP_XYZ : KP_FLAG - KP_XYZ], want.confidence)
        assert row[KP_FLAG - KP_XYZ] == 2.0  # derived


def test_ingest_moves_a_keypoint_block_in_place_and_checks_its_shape() -> None:
    """A ``KeypointBlock`` is the frame's own keypoint block: ``ingest`` moves it into map in
    place (the numbers of the list form) and refuses one of the wrong shape or type."""
    from tracking import TrackingError
    from tracking.ingest import DetectionColumns, KeypointBlock, ingest
    from tracking.stats import TrackerStats

    cfg = TrackerConfig()
    poses = PoseBuffer(cfg.pose_tolerance_s, cfg.pose_buffer_s)
    poses.add(pose(0.0, 1.0, 2.0, 0.5))
    kp = derived_keypoints(AgentClass.VEHICLE, 5.0, 1.0, 0.0, 0.3, 4.0, 1.8, 1.5)
    f = frame(
        0.0,
        [det(0.0, 5.0, 1.0, frame_id="base_link", keypoints=k) for k in (kp, None)],
        frame_id="base_link",
    )
    ref = ingest(DetectionColumns.of(f), cfg, poses, TrackerStats())
    cols = DetectionColumns.of(f)
    block = KeypointBlock.of(cols.keypoints)  # type: ignore[arg-type]
    cols.keypoints = block
    out = ingest(cols, cfg, poses, TrackerStats())
    assert out.kp is block.rows and out.kp.tobytes() == ref.kp.tobytes()
    for rows in (
        np.zeros((2, block.rows.shape[1])),
        np.zeros((3, 5)),
        np.zeros(block.rows.shape, dtype=np.float32),
    ):
        cols = DetectionColumns.of(f)
        cols.keypoints = KeypointBlock(rows)  # type: ignore[arg-type]
        with pytest.raises(TrackingError, match="keypoint block"):
            ingest(cols, cfg, poses, TrackerStats())
