"""Association: gated Hungarian, class-aware, crossing agents, a lost-and-found agent, ids."""

from __future__ import annotations

import numpy as np
from trackhelpers import det, frame, run

from tracking.association import assign, innovation_inverse, mahalanobis_cost
from tracking.config import TrackerConfig
from tracking.types import AgentClass

PED = AgentClass.PEDESTRIAN
VEH = AgentClass.VEHICLE


def test_assign_is_optimal_not_greedy() -> None:
    # greedy would take (0,0)=1 and then (1,1)=10; the optimum is (0,1)+(1,0)=2+2
    cost = np.array([[1.0, 2.0], [2.0, 10.0]])
    a = assign(cost, np.ones((2, 2), dtype=bool), gate=20.0)
    assert sorted(zip(a.tracks.tolist(), a.detections.tolist(), strict=True)) == [(0, 1), (1, 0)]


def test_assign_respects_gate_and_classes() -> None:
    cost = np.array([[1.0, 50.0], [0.5, 3.0]])
    allowed = np.array([[True, True], [False, True]])
    a = assign(cost, allowed, gate=10.0)
    assert list(zip(a.tracks.tolist(), a.detections.tolist(), strict=True)) == [(0, 0), (1, 1)]
    a = assign(cost, np.zeros((2, 2), dtype=bool), gate=10.0)
    assert len(a.tracks) == 0 and a.unmatched_tracks.tolist() == [0, 1]
    assert a.unmatched_detections.tolist() == [0, 1]


def test_assign_empty() -> None:
    a = assign(np.zeros((0, 3)), np.zeros((0, 3), dtype=bool), gate=1.0)
    assert a.unmatched_detections.tolist() == [0, 1, 2]
    a = assign(np.zeros((2, 0)), np.zeros((2, 0), dtype=bool), gate=1.0)
    assert a.unmatched_tracks.tolist() == [0, 1]


def test_mahalanobis_cost_matches_definition() -> None:
    rng = np.random.default_rng(0)
    P = rng.normal(size=(3, 2, 2))
    P = P @ np.swapaxes(P, 1, 2) + np.eye(2)
    R = np.broadcast_to(np.eye(2) * 0.09, (3, 2, 2))
    txy, dxy = rng.normal(size=(3, 2)), rng.normal(size=(4, 2))
    d2 = mahalanobis_cost(txy, innovation_inverse(P, R), dxy)
    for i in range(3):
        S_inv = np.linalg.inv(P[i] + R[i])
        for j in range(4):
            r = dxy[j] - txy[i]
            assert np.isclose(d2[i, j], r @ S_inv @ r)


def _ids_by_agent(trk, t_s: float) -> dict[int, tuple[float, float]]:
    return {tid: (s.x_m, s.y_m) for tid, s in trk.latest_states()}


def test_crossing_pedestrians_keep_their_ids() -> None:
    """Two pedestrians walk through each other's path (an X); ids must not swap."""
    rng = np.random.default_rng(1)
    frames = []
    for k in range(60):
        t = k * 0.1
        a = (-6.0 + 1.4 * t, -6.0 + 1.4 * t)  # south-west -> north-east
        b = (-6.0 + 1.4 * t, 6.0 - 1.4 * t)  # north-west -> south-east
        dets = [
            det(
                t, a[0] + rng.normal(0, 0.15), a[1] + rng.normal(0, 0.15), PED, size=(0.6, 0.6, 1.7)
            ),
            det(
                t, b[0] + rng.normal(0, 0.15), b[1] + rng.normal(0, 0.15), PED, size=(0.6, 0.6, 1.7)
            ),
        ]
        frames.append(frame(t, dets[:: 1 if k % 2 else -1]))
    trk = run(frames)
    tracks = trk.finish()
    assert len(tracks) == 2
    t_end = 5.9
    for tr in tracks:
        first, last = tr.states[0], tr.states[-1]
        # the agent that started at y = -6 ends at y = +2.26 and the other way round
        y_true_end = -6.0 + 1.4 * t_end if first.y_m < 0 else 6.0 - 1.4 * t_end
        assert abs(last.y_m - y_true_end) < 0.5, (first.y_m, last.y_m)
        assert abs(last.x_m - (-6.0 + 1.4 * t_end)) < 0.5


def test_lost_and_found_agent_keeps_its_id_within_coast_time() -> None:
    cfg = TrackerConfig(max_coast_s=2.0)
    frames = []
    for k in range(60):
        t = k * 0.1
        if 20 <= k < 35:  # hidden for 1.5 s
            frames.append(frame(t))
            continue
        frames.append(frame(t, [det(t, 2.0 * t, 0.0)]))
    trk = run(frames, cfg)
    tracks = trk.finish()
    assert len(tracks) == 1
    assert trk.stats.tracks_created == 1
    coasted = [s for s in tracks[0].states if not s.updated]
    assert len(coasted) == 15


def test_agent_lost_longer_than_coast_time_gets_a_new_id() -> None:
    cfg = TrackerConfig(max_coast_s=1.0)
    frames = []
    for k in range(60):
        t = k * 0.1
        if 20 <= k < 35:
            frames.append(frame(t))
            continue
        frames.append(frame(t, [det(t, 2.0 * t, 0.0)]))
    trk = run(frames, cfg)
    tracks = trk.finish()
    assert len(tracks) == 2
    assert tracks[0].track_id != tracks[1].track_id
    assert tracks[0].states[-1].updated  # trailing coasted states trimmed


def test_association_is_class_aware() -> None:
    """A pedestrian detection on a vehicle track's spot starts its own track."""
    frames = [frame(k * 0.1, [det(k * 0.1, 0.0, 0.0, VEH)]) for k in range(5)]
    frames += [
        frame(0.5 + k * 0.1, [det(0.5 + k * 0.1, 0.0, 0.0, PED, size=(0.6, 0.6, 1.7))])
        for k in range(5)
    ]
    trk = run(frames)
    assert trk.stats.tracks_created == 2
    classes = {tr.agent_class for tr in trk.active_tracks(confirmed_only=False)}
    assert classes == {VEH, PED}


def test_far_detection_starts_new_track() -> None:
    frames = [frame(k * 0.1, [det(k * 0.1, 0.0, 0.0)]) for k in range(5)]
    frames.append(frame(0.5, [det(0.5, 30.0, 0.0)]))
    trk = run(frames)
    assert trk.stats.tracks_created == 2


def test_follow_ids_by_source_id() -> None:
    """With follow_ids, a source id is followed even through a jump outside any gate."""
    cfg = TrackerConfig(follow_ids=True)
    frames = []
    for k in range(10):
        t = k * 0.1
        x = 0.0 if k < 5 else 15.0  # a jump no gate would accept
        frames.append(frame(t, [det(t, x, 0.0, track_id=42), det(t, 50.0, 5.0, track_id=7)]))
    trk = run(frames, cfg)
    assert trk.stats.tracks_created == 2
    # the same with raw detections: the jump starts a new track
    raw = [
        frame(
            f.t_ns / 1e9,
            [
                d.__class__(**{**{s: getattr(d, s) for s in d.__slots__}, "track_id": None})
                for d in f.detections
            ],
        )
        for f in frames
    ]
    assert run(raw).stats.tracks_created == 3


def test_follow_ids_duplicate_source_id_counted() -> None:
    cfg = TrackerConfig(follow_ids=True)
    frames = [
        frame(k * 0.1, [det(k * 0.1, 0.0, 0.0, track_id=1), det(k * 0.1, 20.0, 0.0, track_id=1)])
        for k in range(4)
    ]
    trk = run(frames, cfg)
    assert trk.stats.duplicate_id_detections == 4
    assert trk.stats.tracks_created == 2  # the second box is still tracked, by association


def test_detection_just_outside_the_gate_does_not_start_a_duplicate() -> None:
    """A jump of 1.8 m (about 5 sigma) still belongs to the vehicle there: no duplicate track."""
    frames = [frame(k * 0.1, [det(k * 0.1, 0.0, 0.0)]) for k in range(20)]
    frames.append(frame(2.0, [det(2.0, 1.8, 0.0)]))
    trk = run(frames)
    assert trk.stats.tracks_created == 1
    off = TrackerConfig(fallback_radius_m={})
    assert run(frames, off).stats.tracks_created == 2


def test_long_coasting_track_does_not_take_a_tracked_neighbours_detection() -> None:
    """The wide innovation of a coasting track must not win the likelihood cost."""
    rng = np.random.default_rng(4)
    frames = []
    for k in range(40):
        t = k * 0.1
        x, y = rng.normal(0.0, 0.2, 2)
        dets = [det(t, x, y, AgentClass.PEDESTRIAN, size=(0.6, 0.6, 1.7))]
        if k < 10:  # a second pedestrian 1.2 m away, then hidden
            dets.append(det(t, 1.2, 0.0, AgentClass.PEDESTRIAN, size=(0.6, 0.6, 1.7)))
        frames.append(frame(t, dets))
    trk = run(frames, TrackerConfig(max_coast_s=5.0))
    ids = {tid: s for tid, s in trk.latest_states()}
    updated = [tid for tid, s in ids.items() if s.updated]
    assert len(updated) == 1 and min(ids) == updated[0]  # the first track keeps its pedestrian


def test_gated_costs_equal_the_separate_functions_bit_for_bit() -> None:
    """The fused cost (the tracker's fast path) gives exactly the numbers of the reference
    functions, also on the strided views the tracker passes."""
    from tracking.association import gated_costs, log_det

    rng = np.random.default_rng(4)
    for n, m in ((1, 1), (7, 3), (35, 30), (3, 12)):
        a = rng.normal(size=(n, 2, 2))
        P = a @ np.swapaxes(a, 1, 2) + 0.05 * np.eye(2)
        P[:, 0, 1] += rng.normal(size=n) * 1e-9  # not exactly symmetric, as after a predict
        P4 = np.zeros((n, 4, 4))
        P4[:, :2, :2] = P
        R = rng.uniform(0.01, 0.5, size=(n, 1, 1)) * np.eye(2)
        x = rng.normal(size=(n, 4)) * 30
        det_xy = np.zeros((m, 3))
        det_xy[:, :2] = rng.normal(size=(m, 2)) * 30
        d2, nll = gated_costs(x[:, :2], P4[:, :2, :2], R, det_xy[:, :2])
        ref = mahalanobis_cost(x[:, :2].copy(), innovation_inverse(P, R), det_xy[:, :2].copy())
        assert np.array_equal(d2, ref)
        assert np.array_equal(nll, ref + log_det(P, R)[:, None])


def test_assign_pairs_are_the_matches_of_assign() -> None:
    from tracking.association import assign_pairs

    rng = np.random.default_rng(6)
    for n, m in ((0, 3), (4, 0), (5, 5), (8, 3), (3, 9)):
        cost = rng.uniform(0.0, 20.0, size=(n, m))
        allowed = rng.uniform(size=(n, m)) < 0.7
        nll = cost + rng.normal(size=(n, m))
        for c in (None, nll):
            a = assign(cost, allowed, 9.0, cost=c)
            rows, cols = assign_pairs(cost, allowed, 9.0, cost=c)
            assert np.array_equal(rows, a.tracks) and np.array_equal(cols, a.detections)
            assert np.all(np.diff(rows) > 0)  # increasing track rows


def _gated_costs_one_expression(track_xy, P_xy, R_xy, det_xy):
    """The fused cost as first written (one expression; kept here as the reference)."""
    S = P_xy + R_xy
    a, b, c, d = S[:, 0, 0], S[:, 0, 1], S[:, 1, 0], S[:, 1, 1]
    det = a * d - b * c
    i_xx, i_xy, i_yy = (d / det)[:, None], (-b / det + -c / det)[:, None], (a / det)[:, None]
    r = det_xy[None, :, :] - track_xy[:, None, :]
    rx, ry = r[..., 0], r[..., 1]
    d2 = i_xx * rx * rx + i_xy * rx * ry + i_yy * ry * ry
    return d2, d2 + np.log(det)[:, None]


def test_gated_costs_in_place_equal_the_one_expression_bit_for_bit() -> None:
    """The in-place terms give the bytes of the one expression, NaN, inf and empty included."""
    from tracking.association import gated_costs

    rng = np.random.default_rng(11)
    with np.errstate(all="ignore"):
        for n, m in ((0, 4), (3, 0), (1, 1), (9, 4), (50, 55)):
            a = rng.normal(size=(n, 2, 2))
            P4 = np.zeros((n, 4, 4))
            P4[:, :2, :2] = a @ np.swapaxes(a, 1, 2) + 0.05 * np.eye(2)
            R = rng.uniform(0.01, 0.5, size=(n, 1, 1)) * np.eye(2)
            x = rng.normal(size=(n, 4)) * 1e3
            det_xy = np.zeros((m, 3))
            det_xy[:, :2] = rng.normal(size=(m, 2)) * 1e3
            if n > 2 and m > 2:
                det_xy[0, 0], det_xy[1, 1], x[1, 0] = np.nan, np.inf, -np.inf
                P4[2, 0, 0] = -P4[2, 1, 1]  # a negative |S|: log gives NaN
            got = gated_costs(x[:, :2], P4[:, :2, :2], R, det_xy[:, :2])
            ref = _gated_costs_one_expression(x[:, :2], P4[:, :2, :2], R, det_xy[:, :2])
            for g, r in zip(got, ref, strict=True):
                assert g.shape == r.shape == (n, m) and g.dtype == r.dtype
                assert g.tobytes() == r.tobytes()
