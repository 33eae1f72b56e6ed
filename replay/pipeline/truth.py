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
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from scipy.optimize import linear_sum_assignment

from replay.decode.ground_truth import GtColumns, GtFrame
from tracking import TrackingError
from tracking.history import sample_future
from tracking.smoother import smooth_track
from tracking.types import Track

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.intp]


@dataclass
class _GtFrame:
    t_ns: int
    keys: list[bytes]  # [U] distinct object keys, in order of first sight in the message
    rows: dict[bytes, int]  # object key -> its row of xy (its index in keys)
    xy: FloatArray  # [U, 2] map; a key that repeats in the message keeps its last row
    dropped: int = 0  # objects left out: no finite, sane position

    def find(self, keys: Sequence[bytes]) -> IntArray:
        """[K] row of each key (-1: not in this message)."""
        get = self.rows.get
        return np.array([get(k, -1) for k in keys], dtype=np.intp)


MAX_ABS_M = 1.0e7
"""A ground-truth position beyond this (m, either axis) is absurd: the object is left out."""


def _frame(cols: GtColumns) -> _GtFrame:
    """The buffer's form of one message: the last row of a repeated key wins (as a dict);
    an object without a finite (or with an absurd) position is not in the message."""
    xy = np.asarray(cols.xy, dtype=np.float64).reshape(-1, 2)
    with np.errstate(invalid="ignore"):
        finite = np.all(np.abs(xy) <= MAX_ABS_M, axis=1)  # [n] (NaN compares False)
    dropped = 0
    if not finite.all():
        rows: list[int] = np.flatnonzero(finite).tolist()
        dropped = len(cols.keys) - len(rows)
        cols = cols._replace(keys=[cols.keys[i] for i in rows])
        xy = xy[finite]
    last = {k: i for i, k in enumerate(cols.keys)}
    if len(last) == len(cols.keys):
        return _GtFrame(cols.t_ns, list(cols.keys), last, xy, dropped)
    keys = list(last)
    return _GtFrame(
        cols.t_ns, keys, {k: j for j, k in enumerate(keys)}, xy[list(last.values())], dropped
    )


class _Span(NamedTuple):
    """Where a time falls: one message (exact stamp, ``b`` None) or between two (weight
    ``w`` of ``b``); None from :meth:`GtBuffer.span` when no message covers it."""

    a: _GtFrame
    b: _GtFrame | None
    w: float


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
    skipped_messages: int = 0  # a repeated stamp, or older than the window: left out
    bad_objects: int = 0  # objects without a finite, sane position: left out
    pruned: bool = False  # messages were forgotten: one older than the first is too late

    def add(self, frame: GtColumns | GtFrame) -> None:
        """Add one ground-truth message. One older than the newest (its log time out of
        place) is put in stamp order; one repeating a stamp, or older than the window
        kept, is left out (``skipped_messages``)."""
        i = len(self.frames)
        if self.frames and frame.t_ns <= self.frames[-1].t_ns:
            i = bisect.bisect_left([f.t_ns for f in self.frames], frame.t_ns)
            if (i == 0 and self.pruned) or self.frames[i].t_ns == frame.t_ns:
                self.skipped_messages += 1
                return  # a repeated stamp (keep the first) or one the window has passed
        cols = GtColumns.of(frame) if isinstance(frame, GtFrame) else frame
        kept = _frame(cols)
        self.bad_objects += kept.dropped
        if i == len(self.frames):
            self.frames.append(kept)
        else:
            self.frames.insert(i, kept)

    def prune(self, before_ns: int) -> None:
        """Forget messages older than ``before_ns`` (keeping one to interpolate from)."""
        while len(self.frames) > 1 and self.frames[1].t_ns < before_ns:
            self.frames.popleft()
            self.pruned = True

    def span(self, t_ns: int, times: Sequence[int] | None = None) -> _Span | None:
        """The message(s) around ``t_ns`` (``times``: the frames' stamps, if at hand)."""
        if times is None:
            times = [f.t_ns for f in self.frames]
        i = bisect.bisect_left(times, t_ns)
        if i < len(times) and times[i] == t_ns:
            return _Span(self.frames[i], None, 0.0)
        if i == 0 or i == len(times) or times[i] - times[i - 1] > self.max_gap_ns:
            return None
        a, b = self.frames[i - 1], self.frames[i]
        return _Span(a, b, (t_ns - a.t_ns) / (b.t_ns - a.t_ns))

    def at_arrays(self, t_ns: int) -> tuple[list[bytes], FloatArray]:
        """Every object's key and [G, 2] position at ``t_ns`` (interpolated between the
        messages around it), in the order of :meth:`at`."""
        sp = self.span(t_ns)
        if sp is None:
            return [], np.zeros((0, 2))
        a, b, w = sp
        if b is None:
            return a.keys, a.xy
        rb = b.find(a.keys)
        ok = rb >= 0
        keys = [k for k, o in zip(a.keys, ok.tolist(), strict=True) if o]
        return keys, (1.0 - w) * a.xy[ok] + w * b.xy[rb[ok]]  # [G, 2]

    def at(self, t_ns: int) -> dict[bytes, tuple[float, float]]:
        """Every object's position at ``t_ns`` (interpolated between the messages around it)."""
        keys, xy = self.at_arrays(t_ns)
        return dict(zip(keys, map(tuple, xy.tolist()), strict=True))

    def match(self, t_ns: int, xy_tracks: FloatArray) -> list[bytes | None]:
        """Ground-truth object of each track position ``xy_tracks`` [N, 2] at ``t_ns``."""
        keys, gt = self.at_arrays(t_ns)  # [G, 2]
        if not keys or not len(xy_tracks):
            return [None] * len(xy_tracks)
        cost = np.linalg.norm(xy_tracks[:, None, :] - gt[None, :, :], axis=-1)  # [N, G]
        rows, cols = linear_sum_assignment(cost)
        out: list[bytes | None] = [None] * len(xy_tracks)
        for r, c in zip(rows.tolist(), cols.tolist(), strict=True):
            if cost[r, c] <= self.match_m:
                out[r] = keys[c]
        return out


def smoothed_window(track: Track, lo_ns: int, hi_ns: int) -> Track | None:
    """The track's states in ``[lo_ns, hi_ns]``, RTS-smoothed, up to its last detection.

    The track's coasted tail — predicted-only states after its last detection — is no
    future the log observed: it is left out (else an object that left the sensor's view
    would be scored against the filter's own extrapolation). None: fewer than two states.
    """
    states = tuple(s for s in track.states if lo_ns <= s.t_ns <= hi_ns)
    last = max((i for i, s in enumerate(states) if s.updated), default=-1)
    states = states[: last + 1]
    if len(states) < 2:
        return None
    try:
        return smooth_track(Track(track.track_id, track.agent_class, track.status, states))
    except TrackingError:
        return None


SMOOTH_BEFORE_NS = 2_000_000_000  # a future is smoothed from this long before its time
SMOOTH_AFTER_NS = 1_000_000_000  # ... to this long after its horizon


def tracker_future(
    track: Track, t_ns: int, steps: int, dt_s: float
) -> tuple[FloatArray, BoolArray]:
    """The smoothed track's [F, 2] positions after ``t_ns`` and [F] validity.

    Only the states from 2 s before ``t_ns`` to 1 s after the horizon are
    smoothed (a fixed-lag window; long tracks stay cheap), up to the track's last
    detection (:func:`smoothed_window`).
    """
    return tracker_futures(track, [t_ns], steps, dt_s)[0]


def tracker_futures(
    track: Track, times_ns: Sequence[int], steps: int, dt_s: float
) -> list[tuple[FloatArray, BoolArray]]:
    """:func:`tracker_future` at each of ``times_ns``, the track smoothed once for all.

    The window runs from 2 s before the first time to 1 s after the last one's
    horizon: one smoothing of the track per scoring pass, not one per scene it is in.
    """
    horizon_ns = round(steps * dt_s * 1e9)
    lo, hi = min(times_ns) - SMOOTH_BEFORE_NS, max(times_ns) + horizon_ns + SMOOTH_AFTER_NS
    smoothed = smoothed_window(track, lo, hi)
    if smoothed is None:
        return [(np.zeros((steps, 2)), np.zeros(steps, dtype=bool)) for _ in times_ns]
    return [sample_future(smoothed, t, steps, dt_s) for t in times_ns]


def gt_futures(
    gt: GtBuffer, t_ns: int, xy_now: FloatArray, steps: int, dt_s: float
) -> tuple[list[bytes | None], FloatArray, BoolArray]:
    """Matched object keys, [N, F, 2] futures and [N] fully-observed flags from ground truth.

    An agent is fully observed when its object is in the message(s) around every future
    step; the steps before its first unobserved one are filled in, the rest stay zero.
    """
    keys = gt.match(t_ns, xy_now)
    dt_ns = round(dt_s * 1e9)
    fut = np.zeros((len(keys), steps, 2))
    idx = [i for i, k in enumerate(keys) if k is not None]
    if not idx or not steps:
        return keys, fut, np.array([k is not None for k in keys], dtype=bool)
    matched = [k for k in keys if k is not None]  # [K]
    times = [f.t_ns for f in gt.frames]
    found: dict[int, IntArray] = {}  # id of a frame -> [K] rows of the matched keys

    def rows(f: _GtFrame) -> IntArray:
        r = found.get(id(f))
        if r is None:
            r = found[id(f)] = f.find(matched)
        return r

    xy = np.zeros((len(matched), steps, 2))  # [K, F, 2]
    seen = np.zeros((len(matched), steps), dtype=bool)  # [K, F]
    for j in range(steps):
        sp = gt.span(t_ns + (j + 1) * dt_ns, times)
        if sp is None:
            continue
        a, b, w = sp
        ra = rows(a)
        if b is None:
            ok = ra >= 0
            xy[ok, j] = a.xy[ra[ok]]
        else:
            rb = rows(b)
            ok = (ra >= 0) & (rb >= 0)
            xy[ok, j] = (1.0 - w) * a.xy[ra[ok]] + w * b.xy[rb[ok]]
        seen[:, j] = ok
    upto = np.logical_and.accumulate(seen, axis=1)  # [K, F] observed at every step so far
    xy[~upto] = 0.0
    fut[idx] = xy
    full = np.zeros(len(keys), dtype=bool)
    full[idx] = upto[:, -1]
    return keys, fut, full


def stack_futures(futs: Sequence[tuple[FloatArray, BoolArray]]) -> tuple[FloatArray, BoolArray]:
    """[N, F, 2] and [N] fully-observed flags from per-agent (xy, valid) pairs."""
    if not futs:
        return np.zeros((0, 0, 2)), np.zeros(0, dtype=bool)
    return np.stack([f[0] for f in futs]), np.array([bool(f[1].all()) for f in futs])
