"""Fixed-rate histories (causal, masked) and futures (covered steps only)."""

from __future__ import annotations

import numpy as np
import pytest
from trackhelpers import NS, det, frame, run

from tracking.config import TrackerConfig
from tracking.history import sample_future, sample_history
from tracking.keypoints import derived_keypoints
from tracking.types import AgentClass, Track, TrackState, TrackStatus


def _track(times_s: list[float], vx: float = 2.0, updated: list[bool] | None = None) -> Track:
    states = tuple(
        TrackState(
            t_ns=round(t * NS),
            x_m=vx * t,
            y_m=1.0,
            vx_mps=vx,
            vy_mps=0.0,
            yaw_rad=0.0,
            length_m=4.0,
            width_m=2.0,
            height_m=1.5,
            updated=True if updated is None else updated[i],
        )
        for i, t in enumerate(times_s)
    )
    return Track(
        track_id=3, agent_class=AgentClass.VEHICLE, status=TrackStatus.CONFIRMED, states=states
    )


def test_history_steps_and_mask_where_track_did_not_exist() -> None:
    tr = _track([1.0 + 0.1 * k for k in range(21)])  # 1.0 .. 3.0 s
    h = sample_history(tr, round(3.0 * NS), steps=5, dt_s=0.5)
    # steps at 1.0, 1.5, 2.0, 2.5, 3.0
    assert h.valid.tolist() == [True] * 5
    np.testing.assert_allclose(h.xy_m[:, 0], [2.0, 3.0, 4.0, 5.0, 6.0], atol=1e-9)
    h = sample_history(tr, round(2.0 * NS), steps=5, dt_s=0.5)
    # steps at 0.0, 0.5 (before the track), 1.0, 1.5, 2.0
    assert h.valid.tolist() == [False, False, True, True, True]
    assert np.all(h.xy_m[:2] == 0.0)
    np.testing.assert_allclose(h.size_m, [4.0, 2.0, 1.5])
    assert h.keypoints_conf.shape == (5, 9) and np.all(h.keypoints_conf == 0.0)


def test_history_has_no_look_ahead() -> None:
    """States after t_ns must not change the history ending at t_ns."""
    base = _track([0.1 * k for k in range(31)])
    cut = Track(base.track_id, base.agent_class, base.status, base.states[:21])  # up to 2.0 s
    weird = tuple(
        TrackState(
            t_ns=s.t_ns,
            x_m=1e3,
            y_m=-1e3,
            vx_mps=9.0,
            vy_mps=9.0,
            yaw_rad=1.0,
            length_m=1.0,
            width_m=1.0,
            height_m=1.0,
        )
        for s in base.states[21:]
    )
    changed = Track(base.track_id, base.agent_class, base.status, base.states[:21] + weird)
    t = round(2.0 * NS)
    a, b = sample_history(cut, t, 8, 0.25), sample_history(changed, t, 8, 0.25)
    np.testing.assert_array_equal(a.xy_m, b.xy_m)
    np.testing.assert_array_equal(a.valid, b.valid)


def test_history_between_frames_uses_older_state_moved_by_its_velocity() -> None:
    tr = _track([0.0, 0.5, 1.0])  # a 2 Hz track
    h = sample_history(tr, round(1.2 * NS), steps=3, dt_s=0.4)  # 0.4, 0.8, 1.2
    np.testing.assert_allclose(h.xy_m[:, 0], [0.8, 1.6, 2.4], atol=1e-9)
    h = sample_history(tr, round(1.7 * NS), steps=2, dt_s=0.6, max_age_s=0.5)  # 1.1, 1.7
    assert h.valid.tolist() == [True, False]


def test_future_is_strictly_after_and_valid_only_where_covered() -> None:
    tr = _track([0.1 * k for k in range(31)])  # 0 .. 3.0 s
    xy, valid = sample_future(tr, round(1.0 * NS), steps=6, dt_s=0.5)  # 1.5 .. 4.0
    assert valid.tolist() == [True, True, True, True, False, False]
    np.testing.assert_allclose(xy[:4, 0], [3.0, 4.0, 5.0, 6.0], atol=1e-9)
    assert np.all(xy[4:] == 0.0)
    xy, valid = sample_future(tr, round(-1.0 * NS), steps=2, dt_s=0.5)
    assert valid.tolist() == [False, True]


def test_tracker_histories_one_per_confirmed_track_with_keypoint_masks() -> None:
    kp = derived_keypoints(AgentClass.VEHICLE, 0.0, 0.0, 0.0, 0.0, 4.0, 1.8, 1.5)
    frames = []
    for k in range(30):
        t = k * 0.1
        dets = [det(t, 2.0 * t, 0.0, keypoints=kp if k % 2 == 0 else None)]
        if k >= 26:
            dets.append(det(t, 40.0, 0.0))  # a late agent
        if k < 2:
            dets.append(det(t, -40.0, 0.0))  # an agent seen twice only (tentative, dropped)
        frames.append(frame(t, dets))
    trk = run(frames, TrackerConfig(confirm_hits=3))
    t_ns = round(2.9 * NS)
    hs = sorted(trk.histories(t_ns, steps=5, dt_s=0.1), key=lambda h: h.track_id)
    assert len(hs) == 2
    h0, h1 = hs
    assert h0.valid.all()
    assert h1.valid.tolist() == [False, True, True, True, True]
    # keypoints where the detection had them (even frames: 2.6, 2.8), masked elsewhere
    assert (h0.keypoints_conf.sum(axis=1) > 0).tolist() == [False, True, False, True, False]
    assert h0.keypoints_derived
    ref = sample_history(
        next(t for t in trk.active_tracks() if t.track_id == h0.track_id), t_ns, 5, 0.1
    )
    np.testing.assert_allclose(ref.xy_m, h0.xy_m)
    np.testing.assert_allclose(ref.keypoints_xyz_m, h0.keypoints_xyz_m)


def test_bad_window_arguments() -> None:
    with pytest.raises(ValueError):
        sample_history(_track([0.0]), 0, steps=0, dt_s=0.5)
    with pytest.raises(ValueError):
        sample_future(_track([0.0]), 0, steps=3, dt_s=0.0)


def test_coasted_steps_older_than_max_age_are_masked() -> None:
    times = [0.1 * k for k in range(31)]  # 0 .. 3.0 s, detections until 1.0 s, then coasting
    tr = _track(times, updated=[t <= 1.0 + 1e-9 for t in times])
    h = sample_history(tr, round(3.0 * NS), steps=6, dt_s=0.4, max_age_s=0.5)  # 1.0 .. 3.0
    assert h.valid.tolist() == [True, True, False, False, False, False]
    # a coasted step within max_age is the prediction from the last detection
    np.testing.assert_allclose(h.xy_m[1], [2.0 * 1.4, 1.0], atol=1e-9)


def test_states_to_arrays_and_sample_future_equal_their_reference() -> None:
    """The column-wise builders (fast paths) equal the state-by-state reference."""
    import dataclasses

    from tracking.history import future_from_arrays
    from tracking.store import COV0, NCOL, states_to_arrays

    rng = np.random.default_rng(1)
    tr = _track([0.1 * k + 0.01 * rng.uniform() for k in range(30)])
    states = [
        dataclasses.replace(
            s,
            x_m=float(rng.normal()),
            y_m=float(rng.normal()),
            yaw_rate_rps=0.1 * k,
            z_m=0.3,
            updated=bool(k % 3),
            position_cov_m2=(1.0 + k, 0.1, 2.0),
            state_cov=tuple(rng.normal(size=16).tolist()) if k % 5 else (),
        )
        for k, s in enumerate(tr.states)
    ]
    for some in (states, [s for s in states if s.state_cov], states[:1], []):
        t, rows, kps = states_to_arrays(some)
        ref = np.zeros((len(some), NCOL))
        for i, s in enumerate(some):
            ref[i, :COV0] = (
                s.x_m,
                s.y_m,
                s.vx_mps,
                s.vy_mps,
                s.yaw_rad,
                s.yaw_rate_rps,
                s.length_m,
                s.width_m,
                s.height_m,
                s.z_m,
                float(s.updated),
            )
            if s.state_cov:
                ref[i, COV0:] = s.state_cov
            else:
                xx, xy, yy = s.position_cov_m2
                ref[i, COV0], ref[i, COV0 + 1], ref[i, COV0 + 4], ref[i, COV0 + 5] = xx, xy, xy, yy
        assert np.array_equal(rows, ref) and t.tolist() == [s.t_ns for s in some]
        assert kps == [s.keypoints for s in some]
        track = Track(1, AgentClass.VEHICLE, TrackStatus.CONFIRMED, tuple(some))
        for t0 in (-1.0, 0.05, 1.0, 2.5, 4.0):
            got = sample_future(track, round(t0 * NS), 6, 0.5)
            want = future_from_arrays(t, ref, round(t0 * NS), 6, 0.5)
            assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
