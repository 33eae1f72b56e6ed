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
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np
import numpy.typing as npt

from tracking.framestore import FrameStore
from tracking.store import (
    KP_CONF,
    KP_DERIVED,
    KP_FLAG,
    KP_NONE,
    KP_OBSERVED,
    KP_XYZ,
    LENGTH,
    NCOL,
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

DEFAULT_MAX_AGE_S = 0.5


def _step_times(t_ns: int, steps: int, dt_s: float, future: bool) -> IntArray:
    if steps < 1 or not dt_s > 0.0:
        raise ValueError(f"steps must be >= 1 and dt_s > 0, got {steps}, {dt_s}")
    dt_ns = round(dt_s * 1e9)
    if future:
        return t_ns + dt_ns * np.arange(1, steps + 1, dtype=np.int64)
    return t_ns - dt_ns * np.arange(steps - 1, -1, -1, dtype=np.int64)


def _newest_updated(t: IntArray, rows: FloatArray, s_ns: IntArray, max_age_ns: int) -> IntArray:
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
    s_ns = _step_times(t_ns, steps, dt_s, future=False)  # [T]
    idx = _newest_updated(t, rows, s_ns, round(max_age_s * 1e9))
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
    return _frozen_history(
        track_id, agent_class, t_ns, dt_s, xy, vel, yaw, valid, kp_xyz, kp_conf, size, derived,
        label,
    )


StoredTrack = tuple[
    int, AgentClass, IntArray, FloatArray, tuple[FloatArray, FloatArray, npt.NDArray[np.int8]]
]
"""(track id, class, stamps [n], rows [n, NCOL], (keypoints, confidences, flags)) of a store."""


def histories_from_stores(
    tracks: Sequence[StoredTrack], t_ns: int, steps: int, dt_s: float,
    max_age_s: float = DEFAULT_MAX_AGE_S, labels: Mapping[int, int | None] | None = None,
) -> list[AgentHistory]:  # fmt: skip
    """:func:`history_from_store` of many tracks at one time, the arithmetic done for all at once.

    Args:
        tracks: the tracks' stored states (``TrackBuffer.view`` / ``keypoints_view``).
        labels: track id → fine label (``AgentHistory.label``); None where missing.
    """
    n = len(tracks)
    s_ns = _step_times(t_ns, steps, dt_s, future=False)  # [T]
    max_age_ns = round(max_age_s * 1e9)
    idx = np.full((n, steps), -1, dtype=np.int64)
    t_at = np.zeros((n, steps), dtype=np.int64)  # [N, T] stamp of the state each step uses
    r = np.zeros((n, steps, NCOL))
    kx, kc = np.zeros((n, steps, NUM_KEYPOINTS, 3)), np.zeros((n, steps, NUM_KEYPOINTS))
    kf = np.zeros((n, steps), dtype=np.int8)
    for a, (_, _, t, rows, (xyz, conf, flag)) in enumerate(tracks):
        if not len(t):
            continue
        i = _newest_updated(t, rows, s_ns, max_age_ns)
        safe = np.maximum(i, 0)
        idx[a], t_at[a], r[a] = i, t[safe], rows[safe]
        kx[a], kc[a], kf[a] = xyz[safe], conf[safe], flag[safe]
    ids = [(tid, cls) for tid, cls, *_ in tracks]
    return _histories_at(ids, t_ns, dt_s, s_ns, idx, t_at, r, (kx, kc, kf), max_age_s, labels)


def histories_from_frames(
    store: FrameStore, tracks: Sequence[tuple[int, AgentClass, int]], t_ns: int, steps: int,
    dt_s: float, max_age_s: float = DEFAULT_MAX_AGE_S,
    labels: Mapping[int, int | None] | None = None,
) -> list[AgentHistory]:  # fmt: skip
    """:func:`histories_from_stores` of the live tracks of a :class:`FrameStore`.

    The tracks share the store's frames, so the newest updated state of every
    (track, step) is found and gathered at once; a track whose first state is
    after ``t_ns`` is left out.

    Args:
        tracks: (track id, class, store key) of each track.
        labels: track id → fine label (``AgentHistory.label``); None where missing.
    """
    s_ns = _step_times(t_ns, steps, dt_s, future=False)  # [T]
    own = store.own
    if own and any(key in own for *_, key in tracks):  # some moved out of the frames
        out = histories_from_frames(
            store, [tr for tr in tracks if tr[2] not in own], t_ns, steps, dt_s, max_age_s, labels
        )
        bufs = [(tid, cls, own[key]) for tid, cls, key in tracks if key in own]
        apart = [(tid, cls, *b.view(), b.keypoints_view()) for tid, cls, b in bufs
                 if b.t_ns[0] <= t_ns]  # fmt: skip
        out += histories_from_stores(apart, t_ns, steps, dt_s, max_age_s, labels)
        order = {tid: i for i, (tid, *_) in enumerate(tracks)}
        return sorted(out, key=lambda h: order[h.track_id])
    if not tracks:
        return []
    slots = np.array([store.slot_of[key] for *_, key in tracks], dtype=np.intp)  # [N]
    t = store.t_ns[: store.n]  # [K] frame stamps
    first = store.first[slots] - store.base  # [N] row of each track's oldest state
    here = t[first] <= t_ns
    if np.count_nonzero(here) < len(here):
        slots, first = slots[here], first[here]
        tracks = [tr for tr, h in zip(tracks, here.tolist(), strict=True) if h]
        if not tracks:
            return []
    col = slots[:, None]
    # the newest state at or before each step time, or -1 before the track's first
    j = np.searchsorted(t, s_ns, side="right") - 1  # [T]
    at = np.where(j >= first[:, None], j, -1)  # [N, T]
    # the newest detection-updated state at or before it (what the walk of _newest_updated
    # finds; where the walk gives up early, the state is too old and the step invalid anyway,
    # and an invalid step's outputs do not depend on its state)
    u = store.newest_updated[np.maximum(at, 0), col] - store.base  # [N, T]
    ok = (at >= 0) & (u >= first[:, None])
    idx = np.where(ok, u, -1)
    safe = np.where(ok, u, first[:, None])  # a track's oldest state where there is none
    w = store.data[safe, col]  # [N, T, WIDE]
    n = len(tracks)
    kx = w[..., KP_XYZ:KP_CONF].reshape(n, len(s_ns), NUM_KEYPOINTS, 3)
    kp = (kx, w[..., KP_CONF:KP_FLAG], w[..., KP_FLAG])
    ids = [(tid, cls) for tid, cls, _ in tracks]
    return _histories_at(ids, t_ns, dt_s, s_ns, idx, t[safe], w, kp, max_age_s, labels)


def _histories_at(
    ids: Sequence[tuple[int, AgentClass]], t_ns: int, dt_s: float, s_ns: IntArray,
    idx: IntArray, t_at: IntArray, r: FloatArray,
    kp: tuple[FloatArray, FloatArray, npt.NDArray[np.generic]], max_age_s: float,
    labels: Mapping[int, int | None] | None = None,
) -> list[AgentHistory]:  # fmt: skip
    """The histories of gathered states, the arithmetic done for all tracks at once.

    Args:
        ids: (track id, class) of the N tracks.
        s_ns: [T] step times.
        idx: [N, T] the state each step uses (-1: none).
        t_at: [N, T] its stamp.
        r: [N, T, >= NCOL] its row (:mod:`tracking.store` layout first).
        kp: [N, T, 9, 3] its keypoints, [N, T, 9] confidences, [N, T] ``KP_*`` flags.
    """
    kx, kc, kf = kp
    age_s = (s_ns[None, :] - t_at) * 1e-9  # [N, T]
    valid: BoolArray = (idx >= 0) & (age_s <= max_age_s + 1e-9)
    vel = r[..., VX : VY + 1].copy()  # [N, T, 2]
    shift = vel * age_s[..., None]  # motion from the state to the step time
    xy = r[..., X : Y + 1] + shift
    yaw = r[..., YAW] + r[..., YAW_RATE] * age_s
    yaw = (yaw + np.pi) % (2.0 * np.pi) - np.pi
    has = valid & (kf != KP_NONE)  # [N, T] steps with keypoints (zeros elsewhere)
    has_kp = has[..., None]  # [N, T, 1]
    kp_xyz = np.array(kx, dtype=np.float64)  # [N, T, 9, 3] (a copy)
    kp_xyz[..., :2] += shift[:, :, None, :]
    kp_xyz[~has] = 0.0
    kp_conf = np.where(has_kp, kc, 0.0)  # [N, T, 9]
    n_has = has.sum(axis=1)
    derived = (n_has > 0) & ((has & (kf == KP_DERIVED)).sum(axis=1) == n_has)
    size = np.where(valid[:, -1:], r[:, -1, LENGTH : LENGTH + 3], 0.0)  # [N, 3]
    inv = ~valid
    xy[inv], vel[inv], yaw[inv] = 0.0, 0.0, 0.0
    n = len(ids)
    return frozen_histories(
        [i for i, _ in ids], [c for _, c in ids], [t_ns] * n, [dt_s] * n,
        xy, vel, yaw, valid, kp_xyz, kp_conf, size, derived.tolist(),
        None if labels is None else [labels.get(i) for i, _ in ids],
    )  # fmt: skip


def frozen_histories(
    track_ids: Sequence[int], classes: Sequence[AgentClass], t_ns: Sequence[int],
    dt_s: Sequence[float], xy: FloatArray, vel: FloatArray, yaw: FloatArray, valid: BoolArray,
    kp_xyz: FloatArray, kp_conf: FloatArray, size: FloatArray, derived: Sequence[bool],
    labels: Sequence[int | None] | None = None,
) -> list[AgentHistory]:  # fmt: skip
    """N histories whose arrays are read-only views of the [N, ...] arrays given.

    ``labels``: the fine label of each history (``AgentHistory.label``; None: all None).

    The arrays must have ``AgentHistory``'s shapes with a leading agent axis (xy [N, T, 2],
    vel [N, T, 2], yaw [N, T], valid [N, T] bool, kp_xyz [N, T, 9, 3], kp_conf [N, T, 9],
    size [N, 3], float64): they are not checked or copied, and are made read-only.
    """
    arrays = (xy, vel, yaw, valid, kp_xyz, kp_conf, size)
    for a in arrays:
        a.setflags(write=False)  # each history's arrays are read-only views of these
    labs = [None] * len(track_ids) if labels is None else labels
    return [
        _frozen_history(*row)
        for row in zip(track_ids, classes, t_ns, dt_s, *arrays, derived, labs, strict=True)
    ]


def _frozen_history(
    track_id: int, agent_class: AgentClass, t_ns: int, dt_s: float, xy: FloatArray,
    vel: FloatArray, yaw: FloatArray, valid: BoolArray, kp_xyz: FloatArray,
    kp_conf: FloatArray, size: FloatArray, derived: bool, label: int | None = None,
) -> AgentHistory:  # fmt: skip
    """An ``AgentHistory`` of read-only arrays with the right shapes and dtypes, as they are.

    The fields are set through their slots' descriptors, as ``object.__setattr__`` would
    (the frozen class refuses plain assignment); ``__post_init__`` is not run.
    """
    h = _new(AgentHistory)
    _SET_ID(h, track_id)
    _SET_CLASS(h, agent_class)
    _SET_T(h, t_ns)
    _SET_DT(h, dt_s)
    _SET_XY(h, xy)
    _SET_VEL(h, vel)
    _SET_YAW(h, yaw)
    _SET_VALID(h, valid)
    _SET_KP_XYZ(h, kp_xyz)
    _SET_KP_CONF(h, kp_conf)
    _SET_SIZE(h, size)
    _SET_DERIVED(h, derived)
    _SET_LABEL(h, label)
    return h


def _setter(name: str) -> Callable[[AgentHistory, object], None]:
    return AgentHistory.__dict__[name].__set__


_new = object.__new__
_SET_ID, _SET_CLASS, _SET_T, _SET_DT = map(_setter, ("track_id", "agent_class", "t_ns", "dt_s"))
_SET_XY, _SET_VEL, _SET_YAW, _SET_VALID = map(_setter, ("xy_m", "vel_mps", "yaw_rad", "valid"))
_SET_KP_XYZ, _SET_KP_CONF = _setter("keypoints_xyz_m"), _setter("keypoints_conf")
_SET_SIZE, _SET_DERIVED = _setter("size_m"), _setter("keypoints_derived")
_SET_LABEL = _setter("label")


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
        track.track_id, track.agent_class, t, rows, kps, t_ns, steps, dt_s, max_age_s,
        track.label,
    )


def future_from_arrays(
    t: IntArray, rows: FloatArray, t_ns: int, steps: int, dt_s: float
) -> tuple[FloatArray, BoolArray]:
    """[F, 2] positions and [F] validity of the steps after ``t_ns`` (see module doc)."""
    return _future(t, rows[:, X], rows[:, Y], t_ns, steps, dt_s)


def _future(
    t: IntArray, x: FloatArray, y: FloatArray, t_ns: int, steps: int, dt_s: float
) -> tuple[FloatArray, BoolArray]:
    s_ns = _step_times(t_ns, steps, dt_s, future=True)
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
