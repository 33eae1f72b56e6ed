"""Where the scored agents really went: the ground-truth channel or the tracker's smoothed future.

:class:`GtBuffer` keeps a bounded window of ground-truth positions (``map``)
per object; tracks are matched to objects at the prediction time (Hungarian,
gated at ``match_m``). :func:`tracker_future` samples a track's RTS-smoothed
states over a short window around the future.
"""

from __future__ import annotations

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
class GtBuffer:
    """Ground-truth positions per object over a sliding window.

    Attributes:
        max_gap_ns: two samples farther apart than this do not cover the time between them.
        match_m: largest track-to-object distance at the prediction time (m).
    """

    max_gap_ns: int = 1_000_000_000
    match_m: float = 2.0
    tracks: dict[bytes, deque[tuple[int, float, float]]] = field(default_factory=dict)
    latest_ns: int = -(2**62)

    def add(self, frame: GtFrame) -> None:
        """Add one ground-truth message."""
        for o in frame.objects:
            self.tracks.setdefault(o.key, deque()).append((frame.t_ns, o.x_m, o.y_m))
        self.latest_ns = max(self.latest_ns, frame.t_ns)

    def prune(self, before_ns: int) -> None:
        """Forget samples older than ``before_ns`` (keeping one to interpolate from)."""
        for key in list(self.tracks):
            d = self.tracks[key]
            while len(d) > 1 and d[1][0] < before_ns:
                d.popleft()
            if d and d[-1][0] < before_ns:
                del self.tracks[key]

    def positions(
        self, key: bytes, times_ns: npt.NDArray[np.int64]
    ) -> tuple[FloatArray, BoolArray]:
        """[S, 2] interpolated positions of one object and [S] validity."""
        d = self.tracks.get(key)
        if not d:
            return np.zeros((len(times_ns), 2)), np.zeros(len(times_ns), dtype=bool)
        arr = np.array(d, dtype=np.float64)  # [n, 3]: t, x, y
        t = arr[:, 0]
        idx = np.searchsorted(t, times_ns, side="left")
        exact = (idx < len(t)) & (t[np.minimum(idx, len(t) - 1)] == times_ns)
        lo, hi = np.clip(idx - 1, 0, len(t) - 1), np.clip(idx, 0, len(t) - 1)
        inside = (idx > 0) & (idx < len(t)) & ((t[hi] - t[lo]) <= self.max_gap_ns)
        valid = exact | inside
        xy = np.stack([np.interp(times_ns, t, arr[:, 1]), np.interp(times_ns, t, arr[:, 2])], 1)
        xy[~valid] = 0.0
        return xy, valid

    def match(self, t_ns: int, xy_tracks: FloatArray) -> list[bytes | None]:
        """Ground-truth object of each track position ``xy_tracks`` [N, 2] at ``t_ns``."""
        keys = list(self.tracks)
        if not keys or not len(xy_tracks):
            return [None] * len(xy_tracks)
        at = np.array([t_ns], dtype=np.int64)
        gt = np.zeros((len(keys), 2))
        ok = np.zeros(len(keys), dtype=bool)
        for j, k in enumerate(keys):
            p, v = self.positions(k, at)
            gt[j], ok[j] = p[0], v[0]
        cost = np.linalg.norm(xy_tracks[:, None, :] - gt[None, :, :], axis=-1)  # [N, G]
        cost[:, ~ok] = 1e6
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
    times = t_ns + round(dt_s * 1e9) * np.arange(1, steps + 1, dtype=np.int64)
    fut = np.zeros((len(keys), steps, 2))
    full = np.zeros(len(keys), dtype=bool)
    for i, k in enumerate(keys):
        if k is None:
            continue
        fut[i], v = gt.positions(k, times)
        full[i] = bool(v.all())
    return keys, fut, full


def stack_futures(futs: Sequence[tuple[FloatArray, BoolArray]]) -> tuple[FloatArray, BoolArray]:
    """[N, F, 2] and [N] fully-observed flags from per-agent (xy, valid) pairs."""
    if not futs:
        return np.zeros((0, 0, 2)), np.zeros(0, dtype=bool)
    return np.stack([f[0] for f in futs]), np.array([bool(f[1].all()) for f in futs])
