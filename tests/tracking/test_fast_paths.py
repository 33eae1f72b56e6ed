"""Fast paths equal their reference: array-stored keypoints, windowed histories, batched
keypoint transforms, dropping old states, the shared frame store, states built in bulk."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from trackhelpers import NS, det, frame, pose

from tracking.config import TrackerConfig
from tracking.history import DEFAULT_MAX_AGE_S, history_from_store
from tracking.history_batch import histories_from_stores
from tracking.keypoints import derived_keypoints, transform_keypoints, transform_keypoints_all
from tracking.store import UPDATED, VX, VY, YAW, YAW_RATE, TrackBuffer, X, Y
from tracking.tracker import MultiObjectTracker
from tracking.types import NUM_KEYPOINTS, AgentClass, AgentHistory, Keypoints, TrackState


def _reference_history(
    track_id, agent_class, t, rows, kps, t_ns, steps, dt_s, max_age_s=DEFAULT_MAX_AGE_S
):
    """The per-step implementation the fast path replaced (kept here as the reference)."""
    dt_ns = round(dt_s * 1e9)
    s_ns = t_ns - dt_ns * np.arange(steps - 1, -1, -1, dtype=np.int64)
    idx = np.searchsorted(t, s_ns, side="right") - 1
    updated = rows[:, UPDATED]
    max_age_ns = round(max_age_s * 1e9)
    for i, j in enumerate(idx.tolist()):
        oldest = s_ns[i] - max_age_ns
        while j >= 0 and updated[j] == 0.0 and t[j] >= oldest:
            j -= 1
        idx[i] = j if j >= 0 and updated[j] != 0.0 else -1
    safe = np.maximum(idx, 0)
    age_s = (s_ns - t[safe]) * 1e-9
    valid = (idx >= 0) & (age_s <= max_age_s + 1e-9)
    r = rows[safe]
    vel = r[:, [VX, VY]]
    xy = r[:, [X, Y]] + vel * age_s[:, None]
    yaw = (r[:, YAW] + r[:, YAW_RATE] * age_s + np.pi) % (2.0 * np.pi) - np.pi
    kp_xyz = np.zeros((steps, NUM_KEYPOINTS, 3))
    kp_conf = np.zeros((steps, NUM_KEYPOINTS))
    derived = []
    for v in np.flatnonzero(valid).tolist():
        kp = kps[safe[v]]
        if kp is None:
            continue
        kp_xyz[v] = kp.xyz_m
        kp_xyz[v, :, :2] += vel[v] * age_s[v]
        kp_conf[v] = kp.confidence
        derived.append(kp.derived)
    size = r[-1, 6:9] if valid[-1] else np.zeros(3)
    xy[~valid], vel[~valid], yaw[~valid] = 0.0, 0.0, 0.0
    return AgentHistory(
        track_id,
        agent_class,
        t_ns,
        dt_s,
        xy,
        vel,
        yaw,
        valid,
        kp_xyz,
        kp_conf,
        size,
        bool(derived) and all(derived),
    )


def _assert_same(a: AgentHistory, b: AgentHistory) -> None:
    for name in (
        "xy_m",
        "vel_mps",
        "yaw_rad",
        "valid",
        "keypoints_xyz_m",
        "keypoints_conf",
        "size_m",
    ):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.keypoints_derived == b.keypoints_derived


def _kp(rng: np.random.Generator, derived: bool) -> Keypoints:
    return Keypoints(rng.normal(size=(9, 3)), rng.uniform(size=9), derived)


def test_history_from_store_equals_reference_with_gaps_and_keypoints() -> None:
    rng = np.random.default_rng(3)
    buf = TrackBuffer(capacity=2)  # grows several times
    kps: list[Keypoints | None] = []
    t = 0
    for _ in range(80):
        t += int(rng.integers(50, 200)) * 1_000_000
        row = rng.normal(size=27)
        row[UPDATED] = float(rng.uniform() > 0.3)  # coasted stretches
        kp = None if rng.uniform() < 0.3 else _kp(rng, derived=bool(rng.uniform() < 0.5))
        buf.append(t, row, kp)
        kps.append(kp)
    ts, rows = buf.view()
    checked = 0
    for t_ns in np.linspace(int(ts[0]), int(ts[-1]) + 700_000_000, 60).astype(np.int64).tolist():
        for steps, dt_s in ((5, 0.5), (20, 0.1)):
            fast = history_from_store(
                7, AgentClass.PEDESTRIAN, ts, rows, buf.keypoints_view(), t_ns, steps, dt_s
            )
            ref = _reference_history(7, AgentClass.PEDESTRIAN, ts, rows, kps, t_ns, steps, dt_s)
            _assert_same(fast, ref)
            checked += int(fast.valid.any())
    assert checked > 50
    # the stored keypoints come back equal (values, flag)
    for i, kp in enumerate(kps):
        back = buf.keypoints(i)
        assert (back is None) == (kp is None)
        if kp is not None and back is not None:
            assert np.array_equal(back.xyz_m, kp.xyz_m)
            assert np.array_equal(back.confidence, kp.confidence)
            assert back.derived == kp.derived


def test_transform_keypoints_all_equals_one_by_one() -> None:
    rng = np.random.default_rng(5)
    kps = [_kp(rng, derived=bool(i % 2)) for i in range(7)]
    many = transform_keypoints_all(kps, 3.0, -2.0, 0.5, 2.4)
    for kp, got in zip(kps, many, strict=True):
        ref = transform_keypoints(kp, 3.0, -2.0, 0.5, 2.4)
        assert np.array_equal(got.xyz_m, ref.xyz_m)
        assert np.array_equal(got.confidence, ref.confidence)
        assert got.derived == ref.derived
        assert not got.xyz_m.flags.writeable
    assert transform_keypoints_all([], 0.0, 0.0, 0.0, 0.0) == []


def _drive(trk: MultiObjectTracker, seconds: float) -> list[float]:
    """Three agents seen in base_link (keypoints on) while the ego turns; returns frame times."""
    times = []
    for k in range(int(seconds * 10)):
        t = k * 0.1
        yaw = 0.02 * k
        trk.add_ego_pose(pose(t, 2.0 * t, 0.1 * t, yaw))
        dets = []
        for a in range(3):
            if a == 2 and 3.0 < t < 4.0:
                continue  # a gap: coasting, then masked history steps
            x, y = 10.0 + 3 * a + 0.5 * t * math.cos(yaw), -2.0 * a
            kp = derived_keypoints(AgentClass.VEHICLE, x, y, 0.0, 0.0, 4.0, 1.8, 1.5)
            dets.append(det(t, x, y, frame_id="base_link", keypoints=kp))
        trk.update(frame(t, dets, frame_id="base_link"))
        times.append(t)
    return times


def test_dropping_old_states_changes_no_recent_history() -> None:
    full, cut = MultiObjectTracker(TrackerConfig()), MultiObjectTracker(TrackerConfig())
    times = _drive(full, 12.0)
    _drive(cut, 12.0)
    cut.drop_states_before(round(6.0 * NS))
    n_full = sum(len(t.states) for t in full.active_tracks())
    n_cut = sum(len(t.states) for t in cut.active_tracks())
    assert n_cut < n_full  # something was dropped
    assert all(t.states[0].t_ns >= round(6.0 * NS) - NS for t in cut.active_tracks())
    for t_s in (8.0, 10.0, times[-1]):
        for steps, dt_s in ((5, 0.5), (20, 0.1)):
            a = full.histories(round(t_s * NS), steps, dt_s)
            b = cut.histories(round(t_s * NS), steps, dt_s)
            assert [h.track_id for h in a] == [h.track_id for h in b]
            assert any(h.keypoints_conf.any() for h in a)
            for ha, hb in zip(a, b, strict=True):
                _assert_same(ha, hb)
    assert cut.discard_finished(end=True) >= 3  # every track ended, none built
    assert cut.finished_tracks() == []


def test_batched_histories_equal_per_track_reference() -> None:
    trk = MultiObjectTracker(TrackerConfig())
    times = _drive(trk, 8.0)
    compared = 0
    for t_s in (0.3, 2.0, 3.55, 4.2, times[-1]):  # before confirmation, in and after the gap
        t_ns = round(t_s * NS)
        for steps, dt_s in ((5, 0.5), (20, 0.1)):
            batched = trk.histories(t_ns, steps, dt_s)
            for h in batched:
                lt = next(lt for lt in trk._live if lt.track_id == h.track_id)
                buf = trk._store.buffer(lt.key)
                ts, rows = buf.view()
                kps = [buf.keypoints(i) for i in range(buf.n)]
                ref = _reference_history(
                    h.track_id,
                    h.agent_class,
                    ts,
                    rows,
                    kps,
                    t_ns,
                    steps,
                    dt_s,
                    trk.config.history_max_age_s,
                )
                _assert_same(h, ref)
                assert not h.xy_m.flags.writeable and not h.keypoints_xyz_m.flags.writeable
                compared += 1
    assert compared > 20
    assert histories_from_stores([], 0, 5, 0.5) == []


def test_update_with_columns_equals_update_with_the_frame() -> None:
    """``DetectionColumns`` (what the direct readers give) track exactly like the frame,
    including the faults that are counted (unknown class, bad size, unknown frame)."""
    from tracking.ingest import DetectionColumns
    from tracking.types import DetectionFrame

    def feed(trk: MultiObjectTracker, as_columns: bool) -> None:
        rng = np.random.default_rng(3)
        for k in range(60):
            t = k * 0.1
            trk.add_ego_pose(pose(t, 2.0 * t, 0.1 * t, 0.02 * k))
            dets = [
                det(
                    t,
                    10.0 + 3 * a + 0.5 * t,
                    -2.0 * a + rng.normal(0, 0.05),
                    frame_id="base_link",
                    keypoints=derived_keypoints(
                        AgentClass.VEHICLE, 10.0, 0.0, 0.0, 0.0, 4.0, 1.8, 1.5
                    )
                    if a % 2
                    else None,
                )
                for a in range(4)
            ]
            if k % 7 == 0:  # faults, counted the same way
                dets.append(det(t, 1.0, 1.0, frame_id="lidar"))
                dets.append(det(t, 1.0, 1.0, AgentClass.UNKNOWN, frame_id="base_link"))
                dets.append(det(t, 1.0, 1.0, frame_id="base_link", size=(0.0, 1.0, 1.0)))
            f = DetectionFrame(round(t * NS), dets[0].frame_id, tuple(dets))
            trk.update(DetectionColumns.of(f) if as_columns else f)

    a, b = MultiObjectTracker(TrackerConfig()), MultiObjectTracker(TrackerConfig())
    feed(a, False)
    feed(b, True)
    assert a.stats.as_dict() == b.stats.as_dict() and a.stats.frames == 60
    ta, tb = a.finish(), b.finish()
    assert [t.track_id for t in ta] == [t.track_id for t in tb] and len(ta) >= 4
    for x, y in zip(ta, tb, strict=True):
        assert len(x.states) == len(y.states)
        for sa, sb in zip(x.states, y.states, strict=True):
            ka, kb = sa.keypoints, sb.keypoints
            bare = dataclasses.replace(sb, keypoints=None)
            assert dataclasses.replace(sa, keypoints=None) == bare
            assert (ka is None) == (kb is None)
            if ka is not None and kb is not None:
                assert np.array_equal(ka.xyz_m, kb.xyz_m) and ka.derived == kb.derived
                assert np.array_equal(ka.confidence, kb.confidence)


def _wide(rng: np.random.Generator, n: int, updated: np.ndarray) -> tuple[np.ndarray, list]:
    """[n, WIDE] random wide rows and their keypoints (None or a Keypoints) as TrackBuffer takes."""
    from tracking.store import KP_CONF, KP_FLAG, KP_XYZ, WIDE

    block = rng.normal(size=(n, WIDE))
    block[:, UPDATED] = updated
    kps: list[Keypoints | None] = []
    for i in range(n):
        kp = None if rng.uniform() < 0.3 else _kp(rng, derived=bool(rng.uniform() < 0.5))
        kps.append(kp)
        block[i, KP_XYZ:] = 0.0
        if kp is not None:
            block[i, KP_XYZ:KP_CONF] = kp.xyz_m.ravel()
            block[i, KP_CONF:KP_FLAG] = kp.confidence
            block[i, KP_FLAG] = 2.0 if kp.derived else 1.0
    return block, kps


def _same_buffers(a: TrackBuffer, b: TrackBuffer) -> None:
    (ta, ra), (tb, rb) = a.view(), b.view()
    assert np.array_equal(ta, tb) and np.array_equal(ra, rb)
    pairs: list[tuple[np.ndarray, np.ndarray]] = list(
        zip(a.keypoints_view(), b.keypoints_view(), strict=True)
    )
    for x, y in pairs:
        assert x.dtype == y.dtype and np.array_equal(x, y)


def test_frame_store_equals_one_buffer_per_track() -> None:
    """The shared frame store (slots reused, frames dropped and grown, long tracks moved out)
    holds, reads back and windows exactly what one ``TrackBuffer`` per track (the reference)
    holds."""
    from tracking.framestore import FrameStore
    from tracking.history_batch import histories_from_frames

    rng = np.random.default_rng(11)
    store = FrameStore(capacity=4, slots=2, max_frames=32)  # grows, compacts, moves out
    live: dict[int, TrackBuffer] = {}  # key -> the reference buffer of its track
    t, checked, moved = 0, 0, 0
    for k in range(500):
        t += int(rng.integers(50, 150)) * 1_000_000
        for key in [key for key in live if rng.uniform() < (0.04 if key % 5 else 0.002)]:
            _same_buffers(store.release(key), live.pop(key))  # a track leaves
        new = [store.open() for _ in range(int(rng.poisson(0.6 if k < 400 else 0.1)))]
        live.update((key, TrackBuffer(capacity=1)) for key in new)
        if not live:
            continue
        keys = list(live)
        updated = (rng.uniform(size=len(keys)) > 0.3) | np.isin(keys, new)
        block, kps = _wide(rng, len(keys), updated)
        store.append(t, keys, block, updated)
        for i, key in enumerate(keys):
            live[key].append(t, block[i, :27], kps[i])
        moved = max(moved, len(store.own))
        if rng.uniform() < 0.1:
            cut = t - int(rng.integers(0, 6_000_000_000))
            for key, buf in live.items():
                store.drop_before(key, cut, slack=4)
                buf.drop_before(cut, slack=4)
        if rng.uniform() < 0.3:
            t_ns = t - int(rng.integers(-100_000_000, 3_000_000_000))
            for steps, dt_s in ((5, 0.5), (20, 0.1)):
                tracks = [(key, AgentClass.VEHICLE, key) for key in live]
                fast = histories_from_frames(store, tracks, t_ns, steps, dt_s)
                ref = histories_from_stores(
                    [
                        (key, AgentClass.VEHICLE, *b.view(), b.keypoints_view())
                        for key, b in live.items()
                        if b.view()[0][0] <= t_ns
                    ],
                    t_ns,
                    steps,
                    dt_s,
                )
                assert [h.track_id for h in fast] == [h.track_id for h in ref]
                for a, b in zip(fast, ref, strict=True):
                    _assert_same(a, b)
                    assert not a.xy_m.flags.writeable and not a.keypoints_conf.flags.writeable
                    for f in dataclasses.fields(AgentHistory):
                        getattr(a, f.name)  # every field is set
                checked += sum(int(h.valid.any()) for h in fast)
    for key, buf in live.items():
        _same_buffers(store.buffer(key), buf)
        _same_states([store.newest(key)], [buf.state(buf.n - 1)])
        since = int(buf.view()[0][buf.n // 2])
        _same_states(store.buffer(key, since).to_states(), buf.to_states(since))
    assert checked > 200 and store.base > 0 and store.first.shape[0] > 2 and moved > 0
    assert store.t_ns.shape[0] <= 64  # bounded by max_frames, not by the oldest track


def _same_states(a: Sequence[TrackState], b: Sequence[TrackState]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert dataclasses.replace(x, keypoints=None) == dataclasses.replace(y, keypoints=None)
        assert (x.keypoints is None) == (y.keypoints is None)
        if x.keypoints is not None and y.keypoints is not None:
            assert np.array_equal(x.keypoints.xyz_m, y.keypoints.xyz_m)
            assert np.array_equal(x.keypoints.confidence, y.keypoints.confidence)
            assert x.keypoints.derived == y.keypoints.derived


def test_to_states_equals_the_keyword_built_states() -> None:
    """``TrackBuffer.to_states`` (states built field by field, keypoints as rows of one copy)
    equals ``TrackState(...)``/``Keypoints(...)`` built the plain way from the same rows."""
    from tracking.store import COV0, HEIGHT, LENGTH, WIDTH, Z

    rng = np.random.default_rng(12)
    buf = TrackBuffer(capacity=2)
    for k in range(40):
        row = rng.normal(size=27)
        row[UPDATED] = float(k % 3 != 0)
        kp = None if k % 4 == 1 else _kp(rng, derived=bool(k % 2))
        buf.append(1_000_000 * (k + 1), row, kp)
    t, rows = buf.view()
    xyz, conf, flag = buf.keypoints_view()
    ref = [
        TrackState(
            t_ns=int(t[i]),
            x_m=float(r[X]),
            y_m=float(r[Y]),
            vx_mps=float(r[VX]),
            vy_mps=float(r[VY]),
            yaw_rad=float(r[YAW]),
            length_m=float(r[LENGTH]),
            width_m=float(r[WIDTH]),
            height_m=float(r[HEIGHT]),
            z_m=float(r[Z]),
            yaw_rate_rps=float(r[YAW_RATE]),
            keypoints=None if flag[i] == 0 else Keypoints(xyz[i], conf[i], bool(flag[i] == 2)),
            position_cov_m2=(float(r[COV0]), float(r[COV0 + 1]), float(r[COV0 + 5])),
            updated=bool(r[UPDATED] != 0.0),
            state_cov=tuple(float(v) for v in r[COV0:]),
        )
        for i, r in enumerate(rows)
    ]
    for since in (None, int(t[17])):
        got = buf.to_states(since)
        want = ref if since is None else ref[17:]
        _same_states(got, want)
        assert all(type(s.x_m) is float and type(s.updated) is bool for s in got)
        kps = [s.keypoints for s in got if s.keypoints is not None]
        assert kps and not any(
            kp.xyz_m.flags.writeable or kp.confidence.flags.writeable for kp in kps
        )
    states = buf.to_states()
    before = states[0].keypoints.xyz_m.copy()  # type: ignore[union-attr]
    buf.kp_xyz[0] += 1.0  # the states' keypoints are copies, not views of the buffer
    assert np.array_equal(states[0].keypoints.xyz_m, before)  # type: ignore[union-attr]
