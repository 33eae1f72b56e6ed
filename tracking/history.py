"""Fixed-rate windows of a track: the history (causal) and the future (for scoring).

History step ``i`` of ``T`` is at ``t_ns - (T - 1 - i) * dt``. Each step is
taken from the newest detection-updated filtered state at or before that
time (never a later one: no look-ahead), moved to the step time with its own
velocity (for a coasting track that is exactly the filter's prediction), and
is valid only if that state is at most ``max_age_s`` old: a track that has
coasted longer is masked rather than extrapolated. Keypoints come from the
same state, or are masked (confidence 0) where its detection had none.

The future is the ``F`` steps strictly after ``t_ns``, linearly interpolated
between the states around each time (pass a smoothed track for scoring),
valid only where the track covers that time.

The histories of many tracks at once are in :mod:`tracking.history_batch`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from tracking.frozen import frozen_histories, frozen_history
from tracking.store import (
    KP_DERIVED,
    KP_NONE,
    KP_OBSERVED,
    LENGTH,
    UPDATED,
    VX,
    VY,
    YAW,
    YAW_RATE,
    IntArray,
    X,
    Y,
    states_to_arrays,
)
from tracking.types import (
    NUM_KEYPOINTS,
    AgentClass,
    AgentHistory,
    BoolArray,
    FloatArray,
    Keypoints,
    Track,
)

__all__ = [
    "DEFAULT_MAX_AGE_S",
    "frozen_histories",  # re-exported from tracking.frozen (its documented path)
    "future_from_arrays",
    "history_from_arrays",
    "history_from_store",
    "keypoint_arrays",
    "newest_updated",
    "sample_future",
    "sample_history",
    "step_times",
]

DEFAULT_MAX_AGE_S = 0.5


def step_times(t_ns: int, steps: int, dt_s: float, future: bool) -> IntArray:
    """[T] stamps of a window's steps: the ``steps`` up to ``t_ns``, or after it (``future``)."""
    if steps < 1 or not dt_s > 0.0:
        raise ValueError(f"steps must be >= 1 and dt_s > 0, got {steps}, {dt_s}")
    dt_ns = round(dt_s * 1e9)
    if future:
        return t_ns + dt_ns * np.arange(1, steps + 1, dtype=np.int64)
    return t_ns - dt_ns * np.arange(steps - 1, -1, -1, dtype=np.int64)


def newest_updated(t: IntArray, rows: FloatArray, s_ns: IntArray, max_age_ns: int) -> IntArray:
    """[T] index of the newest detection-updated state at or before each time (-1: none).

    The walk back over coasted states stops once they are older than
    ``max_age_ns`` (such a step is invalid anyway), so it stays short; steps
    whose newest state was updated (the common case) need no walk.
    """
    idx = np.searchsorted(t, s_ns, side="right") - 1  # newest state <= step time
    updated = rows[:, UPDATED]
    if not len(t):
        return idx
    walk = np.flatnonzero((idx >= 0) & (updated[np.maximum(idx, 0)] == 0.0))
    for i in walk.tolist():
        j = int(idx[i])
        oldest = s_ns[i] - max_age_ns
        while j >= 0 and updated[j] == 0.0 and t[j] >= oldest:
            j -= 1
        idx[i] = j if j >= 0 and updated[j] != 0.0 else -1
    return idx


def keypoint_arrays(
    kps: Sequence[Keypoints | None],
) -> tuple[FloatArray, FloatArray, npt.NDArray[np.int8]]:
    """[n, 9, 3] points, [n, 9] confidences and [n] flags (:mod:`tracking.store`) of ``kps``."""
    n = len(kps)
    xyz, conf = np.zeros((n, NUM_KEYPOINTS, 3)), np.zeros((n, NUM_KEYPOINTS))
    flag = np.zeros(n, dtype=np.int8)
    for i, kp in enumerate(kps):
        if kp is not None:
            xyz[i], conf[i] = kp.xyz_m, kp.confidence
            flag[i] = KP_DERIVED if kp.derived else KP_OBSERVED
    return xyz, conf, flag


def history_from_arrays(
    track_id: int,
    agent_class: AgentClass,
    t: IntArray,
    rows: FloatArray,
    kps: Sequence[Keypoints | None],
    t_ns: int,
    steps: int,
    dt_s: float,
    max_age_s: float = DEFAULT_MAX_AGE_S,
    label: int | None = None,
) -> AgentHistory:
    """The history window of stored states (see the module doc).

    Args:
        t: [n] stamps of the states (ns, increasing).
        rows: [n, NCOL] states laid out as :mod:`tracking.store`.
        kps: [n] keypoints in map (or None) of the states.
    """
    xyz, conf, flag = keypoint_arrays(kps)
    return history_from_store(
        track_id, agent_class, t, rows, (xyz, conf, flag), t_ns, steps, dt_s, max_age_s, label
    )


def history_from_store(
    track_id: int,
    agent_class: AgentClass,
    t: IntArray,
    rows: FloatArray,
    keypoints: tuple[FloatArray, FloatArray, npt.NDArray[np.int8]],
    t_ns: int,
    steps: int,
    dt_s: float,
    max_age_s: float = DEFAULT_MAX_AGE_S,
    label: int | None = None,
) -> AgentHistory:
    """:func:`history_from_arrays` with the keypoints as arrays (``TrackBuffer.keypoints_view``).

    Args:
        keypoints: [n, 9, 3] points in map, [n, 9] confidences, [n] ``KP_*`` flags.
    """
    s_ns = step_times(t_ns, steps, dt_s, future=False)  # [T]
    idx = newest_updated(t, rows, s_ns, round(max_age_s * 1e9))
    safe = np.maximum(idx, 0)
    age_s = (s_ns - t[safe]) * 1e-9 if len(t) else np.zeros(steps)
    valid: BoolArray = (idx >= 0) & (age_s <= max_age_s + 1e-9)
    r = rows[safe] if len(t) else np.zeros((steps, rows.shape[1]))
    vel = r[:, [VX, VY]]
    shift = vel * age_s[:, None]  # [T, 2] motion from the state to the step time
    xy = r[:, [X, Y]] + shift
    yaw = r[:, YAW] + r[:, YAW_RATE] * age_s
    yaw = (yaw + np.pi) % (2.0 * np.pi) - np.pi
    kp_xyz = np.zeros((steps, NUM_KEYPOINTS, 3))
    kp_conf = np.zeros((steps, NUM_KEYPOINTS))
    derived = False
    vi = np.flatnonzero(valid)
    if len(vi):
        flags = keypoints[2][safe[vi]]
        has = flags != KP_NONE
        sel, src = vi[has], safe[vi][has]
        if len(sel):
            kp_xyz[sel] = keypoints[0][src]
            kp_xyz[sel, :, :2] += shift[sel][:, None, :]
            kp_conf[sel] = keypoints[1][src]
            derived = bool((flags[has] == KP_DERIVED).all())
    size = r[-1, LENGTH : LENGTH + 3].copy() if valid[-1] else np.zeros(3)
    inv = ~valid
    xy[inv], vel[inv], yaw[inv] = 0.0, 0.0, 0.0
    for a in (xy, vel, yaw, valid, kp_xyz, kp_conf, size):
        a.setflags(write=False)  # frozen in place instead of copied (as __post_init__ would)
    return frozen_history(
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
        derived,
        label,
    )


def sample_history(
    track: Track, t_ns: int, steps: int, dt_s: float, max_age_s: float = DEFAULT_MAX_AGE_S
) -> AgentHistory:
    """A fixed-rate history of ``track`` ending at ``t_ns``, causal, with its mask.

    Args:
        track: the track (its filtered states).
        t_ns: stamp of the current (last) step.
        steps: number of steps ``T``.
        dt_s: step length (s).
        max_age_s: a step is valid only if a state lies at most this before it.

    Returns:
        The window; ``valid[i]`` is False where the track did not exist or
        its newest state was too old.
    """
    t, rows, kps = states_to_arrays(track.states)
    return history_from_arrays(
        track.track_id, track.agent_class, t, rows, kps, t_ns, steps, dt_s, max_age_s, track.label
    )


def future_from_arrays(
    t: IntArray, rows: FloatArray, t_ns: int, steps: int, dt_s: float
) -> tuple[FloatArray, BoolArray]:
    """[F, 2] positions and [F] validity of the steps after ``t_ns`` (see module doc)."""
    return _future(t, rows[:, X], rows[:, Y], t_ns, steps, dt_s)


def _future(
    t: IntArray, x: FloatArray, y: FloatArray, t_ns: int, steps: int, dt_s: float
) -> tuple[FloatArray, BoolArray]:
    s_ns = step_times(t_ns, steps, dt_s, future=True)
    if len(t) == 0:
        return np.zeros((steps, 2)), np.zeros(steps, dtype=bool)
    valid: BoolArray = (s_ns >= t[0]) & (s_ns <= t[-1])
    ts = (t - t[0]).astype(np.float64)
    ss = (s_ns - t[0]).astype(np.float64)
    xy = np.empty((steps, 2))
    xy[:, 0], xy[:, 1] = np.interp(ss, ts, x), np.interp(ss, ts, y)
    xy[~valid] = 0.0
    return xy, valid


def sample_future(track: Track, t_ns: int, steps: int, dt_s: float) -> tuple[FloatArray, BoolArray]:
    """The ``steps`` positions of ``track`` strictly after ``t_ns``, every ``dt_s``.

    Args:
        track: the track, normally smoothed (:func:`tracking.smoother.smooth_track`).
        t_ns: the current stamp; the first future step is ``t_ns + dt``.
        steps: number of future steps ``F``.
        dt_s: step length (s).

    Returns:
        ``xy_map`` [F, 2] (m, zeros where invalid) and ``valid`` [F], True only
        where the track covers the step time.
    """
    states = track.states
    n = len(states)
    t = np.fromiter((s.t_ns for s in states), dtype=np.int64, count=n)
    xy = np.array([(s.x_m, s.y_m) for s in states], dtype=np.float64).reshape(n, 2)
    return _future(t, xy[:, 0], xy[:, 1], t_ns, steps, dt_s)
