"""Where the scored agents really went: the ground-truth channel or the tracker's smoothed future.

:class:`GtBuffer` keeps a bounded window of ground-truth messages (``map``);
tracks are matched to objects at the prediction time (Hungarian, gated at
``match_m``). :func:`tracker_future` samples a track's RTS-smoothed
states over a short window around the future.
"""

from __future__ import annotations

import bisect
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from scipy.optimize import linear_sum_assignment

from replay.decode.ground_truth import GtFrame
from tracking import TrackingError
from tracking.history import sample_future
from tracking.smoother import smooth_track
from tracking.types import Track

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass
class _GtFrame:
    t_ns: int
    rows: dict[bytes, int]  # object key -> row of xy
    xy: FloatArray  # [n, 2] map


@dataclass
class GtBuffer:
    """Ground-truth positions over a sliding window of messages.

    Attributes:
        max_gap_ns: two messages farther apart than this do not cover the time between them.
        match_m: largest track-to-object distance at the prediction time (m).
    """

    max_gap_ns: int = 1_000_000_000
    match_m: float = 2.0
    frames: deque[_GtFrame] = field(default_factory=deque)

    def add(self, frame: GtFrame) -> None:
        """Add one ground-truth message (messages come in stamp order)."""
        rows = {o.key: i for i, o in enumerate(frame.objects)}
        xy = np.array([(o.x_m, o.y_m) for o in frame.objects], dtype=np.float64).reshape(-1, 2)
        if self.frames and frame.t_ns <= self.frames[-1].t_ns:
            return  # duplicate or out-of-order stamp: keep the first
        self.frames.append(_GtFrame(frame.t_ns, rows, xy))

    def prune(self, before_ns: int) -> None:
        """Forget messages older than ``before_ns`` (keeping one to interpolate from)."""
        while len(self.frames) > 1 and self.frames[1].t_ns < before_ns:
            self.frames.popleft()

    def at(self, t_ns: int) -> dict[bytes, tuple[float, float]]:
        """Every object's position at ``t_ns`` (interpolated between the messages around it)."""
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

    def match(self, t_ns: int, xy_tracks: FloatArray) -> list[bytes | None]:
        """Ground-truth object of each track position ``xy_tracks`` [N, 2] at ``t_ns``."""
        now = self.at(t_ns)
        if not now or not len(xy_tracks):
            return [None] * len(xy_tracks)
        keys = list(now)
        gt = np.array([now[k] for k in keys])  # [G, 2]
        cost = np.linalg.norm(xy_tracks[:, None, :] - gt[None, :, :], axis=-1)  # [N, G]
        rows, cols = linear_sum_assignment(cost)
        out: list[bytes | None] = [None] * len(xy_tracks)
        for r, c in zip(rows.tolist(), cols.tolist(), strict=True):
            if cost[r, c] <= self.match_m:
                out[r] = keys[c]
        return out


def tracker_future(
    track: Track, t_ns: int, steps: int, dt_s: float
) -> tuple[FloatArray, BoolArray]:
    """The smoothed track's [F, 2] positions after ``t_ns`` and [F] validity.

    Only the states from 2 s before ``t_ns`` to 1 s after the horizon are
    smoothed (a fixed-lag window; long tracks stay cheap).
    """
    horizon_ns = round(steps * dt_s * 1e9)
    lo, hi = t_ns - 2_000_000_000, t_ns + horizon_ns + 1_000_000_000
    states = tuple(s for s in track.states if lo <= s.t_ns <= hi)
    if len(states) < 2:
        return np.zeros((steps, 2)), np.zeros(steps, dtype=bool)
    window = Track(track.track_id, track.agent_class, track.status, states)
    try:
        smoothed = smooth_track(window)
    except TrackingError:
        return np.zeros((steps, 2)), np.zeros(steps, dtype=bool)
    return sample_future(smoothed, t_ns, steps, dt_s)


def gt_futures(
    gt: GtBuffer, t_ns: int, xy_now: FloatArray, steps: int, dt_s: float
) -> tuple[list[bytes | None], FloatArray, BoolArray]:
    """Matched object keys, [N, F, 2] futures and [N] fully-observed flags from ground truth."""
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


def stack_futures(futs: Sequence[tuple[FloatArray, BoolArray]]) -> tuple[FloatArray, BoolArray]:
    """[N, F, 2] and [N] fully-observed flags from per-agent (xy, valid) pairs."""
    if not futs:
        return np.zeros((0, 0, 2)), np.zeros(0, dtype=bool)
    return np.stack([f[0] for f in futs]), np.array([bool(f[1].all()) for f in futs])
