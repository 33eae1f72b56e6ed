"""The filterpy filter bank (one filterpy filter per track) equals the batched one.

The tracker with ``filter_backend="filterpy"`` gives the same tracks (ids, classes,
stages, every state to 1e-9) as the default batched bank on a Protocol D-like stream:
a synthetic one here (no data needed) and KITTI sequence 0012 with the seeded
Protocol D noise of ``bench/tracking_kitti.py`` (skipped without the data).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from tracking.config import TrackerConfig
from tracking.filterpy_bank import FilterpyBank
from tracking.filters import FilterBank
from tracking.tracker import MultiObjectTracker
from tracking.types import AgentClass, Detection, DetectionFrame, EgoPose, Track, TrackState

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / ".." / "shared" / "data" / "kitti_tracking"
SHORT_SEQ = "0012"  # 78 frames
sys.path.insert(0, str(ROOT / "bench"))

import tracking_kitti as bench  # noqa: E402

needs_data = pytest.mark.skipif(
    not (DATA / "label_02" / f"{SHORT_SEQ}.txt").exists(),
    reason=f"KITTI tracking data not found at {DATA}",
)
NS = 1_000_000_000
Step = tuple[tuple[EgoPose, ...], DetectionFrame]  # the poses fed before a frame, the frame
CTRV = (AgentClass.VEHICLE, AgentClass.CYCLIST)
_CLASSES = (AgentClass.VEHICLE, AgentClass.PEDESTRIAN, AgentClass.CYCLIST)
_FLOATS = (
    "x_m",
    "y_m",
    "vx_mps",
    "vy_mps",
    "yaw_rad",
    "yaw_rate_rps",
    "length_m",
    "width_m",
    "height_m",
    "z_m",
)


def _stream(seed: int, n_agents: int = 12, n_frames: int = 120) -> list[Step]:
    """Protocol D-like frames in ``base_link``: agents moving (some turning, some reversing
    their box heading), σ 0.3 m / 0.1 rad noise, 10 % dropped, false positives near the
    ego, agents entering and leaving, a moving and turning ego."""
    rng = np.random.default_rng(seed)
    cls = [_CLASSES[i % 3] for i in range(n_agents)]
    xy0 = rng.uniform(-35.0, 35.0, (n_agents, 2))
    speed = rng.uniform(0.0, 8.0, n_agents)
    yaw0 = rng.uniform(-math.pi, math.pi, n_agents)
    turn = rng.normal(0.0, 0.2, n_agents)
    life = np.sort(rng.integers(0, n_frames, (n_agents, 2)), axis=1)
    life[: n_agents // 2, 0] = 0
    pos = xy0.copy()  # [n_agents, 2] true positions in map (m)
    out: list[Step] = []
    for k in range(n_frames):
        t_s = 0.1 * k
        yaw = yaw0 + turn * t_s  # constant turn rate: circles of radius speed / turn
        if k:
            pos += 0.1 * speed[:, None] * np.column_stack([np.cos(yaw), np.sin(yaw)])
        ego_xy, ego_yaw = np.array([6.0 * t_s, 0.5 * t_s * t_s]), 0.05 * t_s
        c, s = math.cos(ego_yaw), math.sin(ego_yaw)
        dets = []
        for i in range(n_agents):
            if not life[i, 0] <= k <= life[i, 1] or rng.random() < 0.1:
                continue
            # map -> base_link, with σ 0.3 m noise; one box heading in ten is off by pi
            dx, dy = pos[i] + rng.normal(0.0, 0.3, 2) - ego_xy
            box_yaw = yaw[i] + (math.pi if rng.random() < 0.1 else 0.0) + rng.normal(0.0, 0.1)
            dets.append(_det(k, c * dx + s * dy, -s * dx + c * dy, box_yaw - ego_yaw, cls[i]))
        # false positives (in base_link): half of them score above the birth threshold
        for _ in range(rng.poisson(0.05 * n_agents)):
            r, a = 40.0 * math.sqrt(rng.random()), rng.uniform(-math.pi, math.pi)
            fp_cls, score = _CLASSES[int(rng.integers(3))], float(rng.choice([0.5, 0.7]))
            dets.append(
                _det(k, r * math.cos(a), r * math.sin(a), rng.uniform(-3, 3), fp_cls, score=score)
            )
        rng.shuffle(dets)
        t_ns = k * NS // 10
        pose = EgoPose(
            t_ns=t_ns, x_m=float(ego_xy[0]), y_m=float(ego_xy[1]), z_m=0.0, yaw_rad=ego_yaw
        )
        out.append(((pose,), DetectionFrame(t_ns, "base_link", tuple(dets))))
    return out


def _det(k: int, x: float, y: float, yaw: float, cls: AgentClass, score: float = 0.9) -> Detection:
    return Detection(
        t_ns=k * NS // 10,
        frame_id="base_link",
        x_m=x,
        y_m=y,
        z_m=-0.8 + 0.01 * k,
        length_m=4.0,
        width_m=1.8,
        height_m=1.5,
        yaw_rad=yaw,
        agent_class=cls,
        score=score,
    )


def _run(
    frames: list[Step], cfg: TrackerConfig
) -> tuple[MultiObjectTracker, list[list[tuple[int, TrackState]]], list[Track]]:
    trk = MultiObjectTracker(cfg)
    latest = []
    for poses, f in frames:
        for pose in poses:
            trk.add_ego_pose(pose)
        trk.update(f)
        latest.append(trk.latest_states(confirmed_only=False))
    return trk, latest, trk.finish()


def _values(st: TrackState) -> np.ndarray:
    return np.array(
        [getattr(st, f) for f in _FLOATS] + list(st.position_cov_m2) + list(st.state_cov)
    )


def _assert_same_states(a: TrackState, b: TrackState) -> None:
    assert (a.t_ns, a.updated) == (b.t_ns, b.updated)
    np.testing.assert_allclose(_values(a), _values(b), rtol=1e-9, atol=1e-9)


def _assert_same_runs(frames: list[Step], cfg: TrackerConfig) -> int:
    """Both backends over ``frames``: the same stats, tracks and states; the number of tracks."""
    ta, la, fa = _run(frames, dataclasses.replace(cfg, filter_backend="batched"))
    tb, lb, fb = _run(frames, dataclasses.replace(cfg, filter_backend="filterpy"))
    assert isinstance(tb._bank, FilterpyBank) and isinstance(ta._bank, FilterBank)
    assert ta.stats.as_dict() == tb.stats.as_dict()
    for fra, frb in zip(la, lb, strict=True):  # every frame's live tracks
        assert [i for i, _ in fra] == [i for i, _ in frb]
        for (_, sa), (_, sb) in zip(fra, frb, strict=True):
            _assert_same_states(sa, sb)
    key = [(t.track_id, t.agent_class, t.status, t.label, len(t.states)) for t in fa]
    assert key == [(t.track_id, t.agent_class, t.status, t.label, len(t.states)) for t in fb]
    for a, b in zip(fa, fb, strict=True):
        for sa, sb in zip(a.states, b.states, strict=True):
            _assert_same_states(sa, sb)
    return len(fa)


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("ctrv", [(), CTRV], ids=["cv", "ctrv"])
def test_filterpy_backend_gives_the_same_tracks(seed: int, ctrv: tuple[AgentClass, ...]) -> None:
    stream = _stream(seed)
    n = _assert_same_runs(stream, TrackerConfig(ctrv_classes=ctrv))
    assert n >= 6  # the stream made tracks (and the flips below happened)
    trk, _, _ = _run(stream, TrackerConfig(ctrv_classes=ctrv, filter_backend="filterpy"))
    assert trk.stats.heading_flips > 0 and trk.stats.tracks_deleted > 0


@pytest.mark.data
@needs_data
@pytest.mark.parametrize("ctrv", [False, True], ids=["cv", "ctrv"])
def test_filterpy_backend_equals_batched_on_kitti_protocol_d(ctrv: bool) -> None:
    seq = bench.load_sequence(DATA, SHORT_SEQ)
    frames = bench.noisy_frames(seq, 0)
    # poses arrive a frame ahead of the detections, as in the bench
    poses = [seq.poses[:2], *((p,) for p in seq.poses[2:]), ()]
    assert _assert_same_runs(list(zip(poses, frames, strict=True)), bench.bench_config(ctrv)) > 0


def test_bank_operations_match_row_by_row() -> None:
    """add / predict / update / keep in any order: every view and the flips equal."""
    rng = np.random.default_rng(3)
    cfg = TrackerConfig(ctrv_classes=(AgentClass.CYCLIST,))
    a, b = FilterBank(cfg), FilterpyBank(cfg)
    for step in range(60):
        if step % 7 == 0:
            n = int(rng.integers(1, 4))
            cls = rng.integers(0, 4, n).astype(np.int64)
            args = (
                cls,
                rng.normal(0, 20, (n, 2)),
                rng.uniform(-3, 3, n),
                rng.uniform(1, 4, (n, 3)),
                rng.normal(0, 1, n),
            )
            a.add(*args)
            b.add(*args)
        dt = float(rng.uniform(0.05, 0.3))
        a.predict(dt)
        b.predict(dt)
        rows = np.flatnonzero(rng.random(len(a)) < 0.8)
        m = len(rows)
        xy = a.x[rows, :2] + rng.normal(0, 0.3, (m, 2))
        upd = (rows, xy, rng.uniform(-3, 3, m), rng.uniform(1, 4, (m, 3)), rng.normal(0, 1, m))
        assert a.update(*upd) == b.update(*upd)
        if step % 11 == 10:
            keep = rng.random(len(a)) < 0.7
            a.keep(keep)
            b.keep(keep)
        np.testing.assert_array_equal(a.cls, b.cls)
        np.testing.assert_array_equal(a.ctrv, b.ctrv)
        for name in ("x", "P", "h", "Ph", "s", "Ps", "z", "R_pos"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-9, atol=1e-9)
        upd_mask = rng.random(len(a)) < 0.5
        np.testing.assert_allclose(a.rows(upd_mask), b.rows(upd_mask), rtol=1e-9, atol=1e-9)
    a.keep(np.zeros(0, dtype=bool))
    b.keep(np.zeros(0, dtype=bool))
    assert len(a) == len(b) == 0 and b.x.shape == (0, 4) and b.rows(np.zeros(0, bool)).shape[0] == 0


def test_filter_backend_is_validated_and_batched_by_default() -> None:
    assert TrackerConfig().filter_backend == "batched"
    assert type(MultiObjectTracker()._bank) is FilterBank
    with pytest.raises(ValueError, match="filter_backend"):
        TrackerConfig(filter_backend="numba")  # type: ignore[arg-type]
