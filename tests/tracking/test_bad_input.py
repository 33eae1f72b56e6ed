"""Bad input is counted and skipped, never crashes, and never changes the results."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from trackhelpers import det, frame, pose, run

from tracking.config import TrackerConfig
from tracking.egopose import PoseBuffer, PoseLookup
from tracking.tracker import MultiObjectTracker
from tracking.types import AgentClass, Detection, DetectionFrame

BAD_VALUES = [math.nan, math.inf, -math.inf]


@pytest.mark.parametrize(
    "field", ["x_m", "y_m", "z_m", "yaw_rad", "length_m", "width_m", "height_m"]
)
@pytest.mark.parametrize("value", BAD_VALUES)
def test_nonfinite_fields_are_counted(field: str, value: float) -> None:
    bad = dataclasses.replace(det(0.0, 1.0, 1.0), **{field: value})  # type: ignore[arg-type]
    trk = run([frame(0.0, [bad, det(0.0, 20.0, 0.0)])])
    assert trk.stats.nonfinite_detections == 1
    assert trk.stats.detections == 1


@pytest.mark.parametrize(
    "size", [(0.0, 1.0, 1.0), (4.0, -1.0, 1.0), (4.0, 1.0, 0.0), (80.0, 2.0, 1.5)]
)
def test_absurd_sizes_are_counted(size: tuple[float, float, float]) -> None:
    trk = run([frame(0.0, [det(0.0, 1.0, 1.0, size=size)])])
    assert trk.stats.bad_size_detections == 1
    assert trk.stats.detections == 0


def test_positions_beyond_bounds_are_counted() -> None:
    cfg = TrackerConfig(max_abs_position_m=1e5, max_range_m=300.0)
    trk = MultiObjectTracker(cfg)
    trk.add_ego_pose(pose(0.0, 0.0, 0.0, 0.0))
    trk.update(frame(0.0, [det(0.0, 2e5, 0.0), det(0.0, 0.0, -3e5), det(0.0, 5.0, 5.0)]))
    trk.update(frame(0.1, [det(0.1, 500.0, 0.0, frame_id="base_link")], frame_id="base_link"))
    assert trk.stats.out_of_bounds_detections == 3
    assert trk.stats.detections == 1


def test_duplicate_and_out_of_order_stamps_are_counted() -> None:
    trk = MultiObjectTracker()
    trk.update(frame(1.0, [det(1.0, 0.0, 0.0)]))
    trk.update(frame(1.0, [det(1.0, 5.0, 0.0)]))
    trk.update(frame(0.5, [det(0.5, 9.0, 0.0)]))
    assert trk.stats.duplicate_frames == 1
    assert trk.stats.out_of_order_frames == 1
    assert trk.stats.frames == 1 and trk.stats.tracks_created == 1


def test_empty_frames_are_counted_and_tracks_coast() -> None:
    trk = run(
        [frame(k * 0.1, [det(k * 0.1, k * 0.1, 0.0)]) for k in range(5)] + [frame(0.5), frame(0.6)]
    )
    assert trk.stats.empty_frames == 2
    (tr,) = trk.active_tracks()
    assert [s.updated for s in tr.states[-2:]] == [False, False]


def test_unknown_classes_are_counted() -> None:
    junk = [
        dataclasses.replace(det(0.0, 0.0, 0.0), agent_class=9),  # type: ignore[arg-type]
        dataclasses.replace(det(0.0, 9.0, 0.0), agent_class="car"),  # type: ignore[arg-type]
        dataclasses.replace(det(0.0, 19.0, 0.0), agent_class=[1]),  # type: ignore[arg-type]
    ]
    trk = run(
        [frame(0.0, [*junk, det(0.0, 30.0, 0.0, AgentClass.UNKNOWN)])],
        TrackerConfig(track_unknown=False),
    )
    assert trk.stats.unknown_class_detections == 4
    assert trk.stats.detections == 0
    trk = run([frame(0.0, [det(0.0, 30.0, 0.0, AgentClass.UNKNOWN)])])
    assert trk.stats.unknown_class_detections == 0 and trk.stats.detections == 1


def test_unknown_frame_id_is_counted() -> None:
    trk = run([frame(0.0, [det(0.0, 1.0, 0.0, frame_id="velodyne")], frame_id="velodyne")])
    assert trk.stats.unknown_frame_detections == 1


def test_bad_poses_are_counted() -> None:
    trk = MultiObjectTracker()
    trk.add_ego_pose(pose(1.0, 0.0, 0.0, 0.0))
    trk.add_ego_pose(pose(1.0, 1.0, 0.0, 0.0))
    trk.add_ego_pose(pose(0.5, 1.0, 0.0, 0.0))
    trk.add_ego_pose(pose(2.0, math.nan, 0.0, 0.0))
    trk.add_ego_pose(dataclasses.replace(pose(3.0, 0.0, 0.0, 0.0), frame_id="odom"))
    trk.add_ego_pose(dataclasses.replace(pose(3.0, 0.0, 0.0, 0.0), child_frame_id="lidar"))
    s = trk.stats
    assert (s.duplicate_poses, s.late_poses, s.nonfinite_poses) == (1, 1, 1)
    assert s.wrong_frame_poses == 2


def test_a_late_pose_is_put_in_time_order_and_used() -> None:
    """A pose whose log time was out of place (log time 0, say) was refused as out of order,
    and so were all the poses after it older than it: 18 of 60 in a fuzz case, with a
    third of the agents lost."""
    buf = PoseBuffer(tolerance_s=0.2, keep_s=10.0)
    assert buf.add(pose(2.0, 20.0, 0.0, 0.0)) is None
    assert buf.add(pose(1.0, 10.0, 0.0, 0.0)) == "late_poses"
    assert buf.add(pose(1.5, 15.0, 0.0, 0.0)) == "late_poses"
    assert buf.add(pose(1.5, 99.0, 0.0, 0.0)) == "duplicate_poses"
    got, how = buf.lookup(round(1.4e9))
    assert got is not None and got.x_m == pytest.approx(14.0) and how is PoseLookup.INTERPOLATED


def _clean_stream(seed: int) -> list[DetectionFrame]:
    rng = np.random.default_rng(seed)
    frames = []
    for k in range(40):
        t = k * 0.1
        frames.append(
            frame(
                t,
                [
                    det(t, 1.5 * t + rng.normal(0, 0.2), 3.0 * i + rng.normal(0, 0.2))
                    for i in range(4)
                ],
            )
        )
    return frames


def _junk(t: float) -> list[Detection]:
    return [
        dataclasses.replace(det(t, 1.0, 0.0), x_m=math.nan),
        det(t, 1.0, 0.0, size=(-1.0, 1.0, 1.0)),
        det(t, 1e9, 0.0),
        det(t, 1.0, 3.0, frame_id="camera"),
        dataclasses.replace(det(t, 1.0, 3.0), agent_class=17),  # type: ignore[arg-type]
    ]


def test_junk_does_not_change_results() -> None:
    clean = _clean_stream(3)
    dirty: list[DetectionFrame] = []
    for f in clean:
        t = f.t_ns / 1e9
        dets = list(f.detections) + _junk(t)
        dirty.append(DetectionFrame(f.t_ns, f.frame_id, tuple(dets[::-1])))
        dirty.append(frame(t, [det(t, 99.0, 99.0)]))  # duplicate stamp
        dirty.append(frame(t - 0.05, [det(t - 0.05, -99.0, 9.0)]))  # out of order
    a, b = run(clean), run(dirty)
    assert b.stats.duplicate_frames == 40 and b.stats.out_of_order_frames == 40
    assert b.stats.skipped_detections() == 5 * 40
    ta, tb = a.finish(), b.finish()
    assert len(ta) == len(tb) == 4
    for x, y in zip(
        sorted(ta, key=lambda t: t.last.y_m), sorted(tb, key=lambda t: t.last.y_m), strict=True
    ):
        np.testing.assert_array_equal(
            [(s.x_m, s.y_m, s.yaw_rad) for s in x.states],
            [(s.x_m, s.y_m, s.yaw_rad) for s in y.states],
        )


_floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-50, 50))


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.integers(-3, 30),
            _floats,
            _floats,
            _floats,
            _floats,
            st.sampled_from(list(AgentClass)),
            st.sampled_from(["map", "base_link", "x"]),
        ),
        max_size=30,
    )
)
def test_random_garbage_never_crashes(rows: list) -> None:
    trk = MultiObjectTracker()
    trk.add_ego_pose(pose(0.0, 0.0, 0.0, 0.0))
    for k, x, y, yaw, length, cls, fid in rows:
        t = k * 0.1
        d = dataclasses.replace(det(t, x, y, cls, frame_id=fid, yaw=yaw), length_m=length)
        trk.update(frame(t, [d], frame_id=fid))
        trk.histories(round(t * 1e9), 3, 0.5)
    trk.finish()
    s = trk.stats
    assert s.frames + s.duplicate_frames + s.out_of_order_frames == len(rows)


def test_the_gate_is_the_chi_square_quantile() -> None:
    """The gate is computed without scipy.stats (a 0.4 s import): the same quantile."""
    from scipy.stats import chi2

    from tracking.matching import chi2_2dof_ppf

    for p in (0.5, 0.9, 0.95, 0.99, 0.999, 0.9999):
        assert chi2_2dof_ppf(p) == pytest.approx(float(chi2.ppf(p, df=2)), rel=1e-14)
