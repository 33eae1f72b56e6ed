"""Ground truth for scoring: the column buffer gives, to the bit, what the per-object
dictionaries it replaced gave (kept here as the reference), on random windows of messages."""

from __future__ import annotations

import bisect
import dataclasses
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from replay.decode.ground_truth import GtColumns, GtFrame, GtObject
from replay.pipeline.truth import GtBuffer, gt_futures
from tracking.types import AgentClass

# ------------------------------------------------------------------ the reference
# (replay/pipeline/truth.py before the column form, verbatim but for names)


@dataclass
class _RefFrame:
    t_ns: int
    rows: dict[bytes, int]
    xy: Any


@dataclass
class _RefBuffer:
    max_gap_ns: int = 1_000_000_000
    match_m: float = 2.0
    frames: deque[_RefFrame] = field(default_factory=deque)

    def add(self, frame: GtFrame) -> None:
        rows = {o.key: i for i, o in enumerate(frame.objects)}
        xy = np.array([(o.x_m, o.y_m) for o in frame.objects], dtype=np.float64).reshape(-1, 2)
        times = [f.t_ns for f in self.frames]
        if frame.t_ns in times or (self.pruned and times and frame.t_ns < times[0]):
            return  # a repeated stamp, or one the window has passed
        self.frames.insert(bisect.bisect_left(times, frame.t_ns), _RefFrame(frame.t_ns, rows, xy))

    pruned: bool = False

    def prune(self, before_ns: int) -> None:
        while len(self.frames) > 1 and self.frames[1].t_ns < before_ns:
            self.frames.popleft()
            self.pruned = True

    def at(self, t_ns: int) -> dict[bytes, tuple[float, float]]:
        times = [f.t_ns for f in self.frames]
        i = bisect.bisect_left(times, t_ns)
        if i < len(times) and times[i] == t_ns:
            f = self.frames[i]
            return {k: (float(f.xy[r, 0]), float(f.xy[r, 1])) for k, r in f.rows.items()}
        if i == 0 or i == len(times) or times[i] - times[i - 1] > self.max_gap_ns:
            return {}
        a, b = self.frames[i - 1], self.frames[i]
        w = (t_ns - a.t_ns) / (b.t_ns - a.t_ns)
        out = {}
        for k, ra in a.rows.items():
            rb = b.rows.get(k)
            if rb is not None:
                p = (1.0 - w) * a.xy[ra] + w * b.xy[rb]
                out[k] = (float(p[0]), float(p[1]))
        return out

    def match(self, t_ns: int, xy_tracks: Any) -> list[bytes | None]:
        now = self.at(t_ns)
        if not now or not len(xy_tracks):
            return [None] * len(xy_tracks)
        keys = list(now)
        gt = np.array([now[k] for k in keys])
        cost = np.linalg.norm(xy_tracks[:, None, :] - gt[None, :, :], axis=-1)
        rows, cols = linear_sum_assignment(cost)
        out: list[bytes | None] = [None] * len(xy_tracks)
        for r, c in zip(rows.tolist(), cols.tolist(), strict=True):
            if cost[r, c] <= self.match_m:
                out[r] = keys[c]
        return out


def _ref_futures(gt: _RefBuffer, t_ns: int, xy_now: Any, steps: int, dt_s: float) -> Any:
    keys = gt.match(t_ns, xy_now)
    dt_ns = round(dt_s * 1e9)
    fut = np.zeros((len(keys), steps, 2))
    full = np.array([k is not None for k in keys], dtype=bool)
    for j in range(steps):
        at = gt.at(t_ns + (j + 1) * dt_ns)
        for i, k in enumerate(keys):
            if not full[i]:
                continue
            p = at.get(k)  # type: ignore[arg-type]
            if p is None:
                full[i] = False
            else:
                fut[i, j] = p
    return keys, fut, full


# ------------------------------------------------------------------ random windows

DT_NS = 100_000_000


def _key(i: int) -> bytes:
    return i.to_bytes(16, "little")


def _frames(rng: np.random.Generator, n: int) -> list[GtFrame]:
    """``n`` messages of up to 12 objects (of 15) moving on: stamps mostly 0.1 s apart, with
    repeats, steps back, gaps over 1 s, odd stamps; some empty, some with a key twice."""
    t, out = 0, []
    base = rng.normal(0.0, 6.0, (15, 2))
    for _ in range(n):
        u = rng.uniform()
        t += (
            0
            if u < 0.08
            else -DT_NS
            if u < 0.12
            else 1_500_000_000
            if u < 0.17
            else int(rng.integers(1, 3 * DT_NS))
            if u < 0.3
            else DT_NS
        )
        m = 0 if rng.uniform() < 0.07 else int(rng.integers(1, 13))
        ids = rng.choice(15, size=m, replace=False).tolist()
        if m > 1 and rng.uniform() < 0.25:
            ids.insert(int(rng.integers(0, m + 1)), ids[int(rng.integers(0, m))])  # a repeat
        xy = base[ids] + t * 1e-9 * 1.3 + rng.normal(0.0, 0.05, (len(ids), 2))
        objs = tuple(
            GtObject(_key(i), AgentClass.VEHICLE, float(x), float(y))
            for i, (x, y) in zip(ids, xy.tolist(), strict=True)
        )
        out.append(GtFrame(t, "map", objs))
    return out


def _tracks(rng: np.random.Generator, ref: _RefBuffer, t_ns: int) -> Any:
    """[N, 2] positions near some objects at ``t_ns`` (some on an object, some far off)."""
    now = list(ref.at(t_ns).values())
    n = int(rng.integers(0, 14))
    xy = rng.normal(0.0, 8.0, (n, 2))
    for i in range(n):
        if now and rng.uniform() < 0.7:
            xy[i] = now[int(rng.integers(0, len(now)))] + rng.normal(0.0, 0.8, 2)
    return xy


def _same(a: Any, b: Any) -> None:
    assert a[0] == b[0]
    for x, y in zip(a[1:], b[1:], strict=True):
        assert (x.dtype, x.shape, x.tobytes()) == (y.dtype, y.shape, y.tobytes())


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("columns", [False, True], ids=["frames", "columns"])
def test_buffer_equals_the_dictionary_reference(seed: int, columns: bool) -> None:
    rng = np.random.default_rng(seed)
    ref, new = _RefBuffer(), GtBuffer()
    frames = _frames(rng, 60)
    checked = 0
    for i, f in enumerate(frames):
        ref.add(f)
        new.add(GtColumns.of(f) if columns else f)
        if i < 5 or rng.uniform() < 0.5:
            continue
        stamps = [g.t_ns for g in frames[max(0, i - 10) : i]]
        t = (
            stamps[int(rng.integers(0, len(stamps)))]
            if rng.uniform() < 0.5
            else int(rng.integers(min(stamps) - DT_NS, max(stamps) + DT_NS))
        )
        assert new.at(t) == ref.at(t)
        assert list(new.at(t)) == list(ref.at(t))  # the order the match sees
        xy = _tracks(rng, ref, t)
        assert new.match(t, xy) == ref.match(t, xy)
        steps = int(rng.integers(0, 8))
        _same(gt_futures(new, t, xy, steps, 0.1), _ref_futures(ref, t, xy, steps, 0.1))
        checked += 1
        if rng.uniform() < 0.3:
            cut = t - int(rng.integers(0, 20)) * DT_NS
            ref.prune(cut)
            new.prune(cut)
    assert checked > 5


def test_futures_stop_at_the_first_unobserved_step() -> None:
    """Object 1 leaves after 0.2 s, object 2 is seen at every step, object 3 never matched."""
    gt = GtBuffer()
    for j in range(6):
        ks = [_key(1), _key(2)] if j <= 2 else [_key(2)]
        xy = np.array([[0.0 + j, 0.0], [10.0, j * 1.0]])[-len(ks) :]
        gt.add(GtColumns(j * DT_NS, "map", ks, [AgentClass.VEHICLE] * len(ks), xy))
    keys, fut, full = gt_futures(gt, 0, np.array([[0.1, 0.0], [10.0, 0.1], [50.0, 50.0]]), 4, 0.1)
    assert keys == [_key(1), _key(2), None]
    assert full.tolist() == [False, True, False]
    assert fut[0].tolist() == [[1.0, 0.0], [2.0, 0.0], [0.0, 0.0], [0.0, 0.0]]
    assert fut[1].tolist() == [[10.0, 1.0], [10.0, 2.0], [10.0, 3.0], [10.0, 4.0]]
    assert not fut[2].any()


def test_a_repeated_key_keeps_its_last_row_and_first_place() -> None:
    gt = GtBuffer()
    keys = [_key(5), _key(6), _key(5)]
    xy = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])
    gt.add(GtColumns(0, "map", keys, [AgentClass.VEHICLE] * 3, xy))
    assert gt.at(0) == {_key(5): (2.0, 2.0), _key(6): (1.0, 1.0)}
    assert list(gt.at(0)) == [_key(5), _key(6)]
    gt.add(GtColumns(0, "map", [_key(7)], [AgentClass.VEHICLE], np.zeros((1, 2))))  # same stamp
    assert list(gt.at(0)) == [_key(5), _key(6)]


def test_empty_buffer_and_empty_messages_match_nothing() -> None:
    gt = GtBuffer()
    keys, fut, full = gt_futures(gt, 0, np.zeros((2, 2)), 3, 0.1)
    assert keys == [None, None] and fut.shape == (2, 3, 2) and not full.any()
    gt.add(GtColumns(0, "map", [], [], np.zeros((0, 2))))
    assert gt.at(0) == {} and gt.match(0, np.zeros((1, 2))) == [None]


def test_tracker_future_ends_at_the_last_detection() -> None:
    """A coasted tail (the object left the sensor's view) is not an observed future."""
    from replay.pipeline.truth import tracker_future
    from tracking.types import Track, TrackState, TrackStatus

    cov = tuple(np.diag([0.1, 0.1, 0.5, 0.5]).ravel().tolist())
    states = tuple(
        TrackState(
            t_ns=k * 100_000_000,
            x_m=2.0 * k / 10,
            y_m=0.0,
            vx_mps=2.0,
            vy_mps=0.0,
            yaw_rad=0.0,
            length_m=4.0,
            width_m=2.0,
            height_m=1.5,
            updated=k <= 20,
            state_cov=cov,
        )  # detected up to 2.0 s, then coasted
        for k in range(61)
    )
    track = Track(1, AgentClass.VEHICLE, TrackStatus.COASTING, states)
    fut, valid = tracker_future(track, 500_000_000, 6, 0.5)  # steps at 1.0 … 3.5 s
    assert valid.tolist() == [True, True, True, False, False, False]
    np.testing.assert_allclose(fut[:3, 0], [2.0, 3.0, 4.0], atol=1e-6)
    # a short gap between detections is smoothed over, not cut
    gap = tuple(dataclasses.replace(s, updated=not 10 <= i < 14) for i, s in enumerate(states[:41]))
    _, valid = tracker_future(
        Track(1, AgentClass.VEHICLE, TrackStatus.CONFIRMED, gap), 500_000_000, 6, 0.5
    )
    assert valid.tolist() == [True] * 6


def test_an_object_without_a_finite_position_is_not_matched() -> None:
    """NaN/Inf in a ground-truth position (issue #16 item 6) used to reach
    linear_sum_assignment: ValueError, a traceback."""
    gt = GtBuffer()
    for j in range(4):
        xy = np.array([[np.nan, 0.0], [10.0, j * 1.0], [np.inf, 1.0]])
        keys = [_key(1), _key(2), _key(3)]
        gt.add(GtColumns(j * DT_NS, "map", keys, [AgentClass.VEHICLE] * 3, xy))
    keys, fut, full = gt_futures(gt, 0, np.array([[0.0, 0.0], [10.0, 0.0]]), 3, 0.1)
    assert keys == [None, _key(2)]
    assert full.tolist() == [False, True] and np.isfinite(fut).all()
    assert set(gt.at(0)) == {_key(2)}


def test_tracker_futures_smooth_once_for_every_scene() -> None:
    """One smoothing over the scenes' joint window: each scene's future as valid as alone,
    and as close to the truth (the longer window only adds detections)."""
    from replay.pipeline.truth import tracker_future, tracker_futures
    from tracking.types import Track, TrackState, TrackStatus

    rng = np.random.default_rng(3)
    cov = tuple(np.diag([0.1, 0.1, 0.5, 0.5]).ravel().tolist())
    states = tuple(
        TrackState(
            t_ns=k * 100_000_000,
            x_m=0.1 * k + rng.normal(0, 0.05),
            y_m=0.05 * k,
            vx_mps=1.0,
            vy_mps=0.5,
            yaw_rad=0.0,
            length_m=4.0,
            width_m=2.0,
            height_m=1.5,
            state_cov=cov,
        )
        for k in range(120)
    )
    track = Track(1, AgentClass.VEHICLE, TrackStatus.CONFIRMED, states)
    times = [2_000_000_000, 2_500_000_000, 6_000_000_000]
    for t_ns, (fut, valid) in zip(times, tracker_futures(track, times, 6, 0.5), strict=True):
        alone, alone_valid = tracker_future(track, t_ns, 6, 0.5)
        assert valid.tolist() == alone_valid.tolist() == [True] * 6
        steps = t_ns / 1e8 + 5 * np.arange(1, 7)  # [F] the true positions' k
        truth = np.stack([0.1 * steps, 0.05 * steps], axis=1)
        assert np.abs(fut - truth).mean() <= np.abs(alone - truth).mean() + 0.01
