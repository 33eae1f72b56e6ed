"""Histories of many tracks at one time, from their stores or the shared frame store.

The windows are those of :mod:`tracking.history` (see its doc), bit for bit;
the states are gathered for all tracks first and the arithmetic is done once.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import numpy.typing as npt

from tracking.framestore import FrameStore
from tracking.frozen import frozen_histories
from tracking.history import DEFAULT_MAX_AGE_S, newest_updated, step_times
from tracking.store import (
    KP_CONF,
    KP_DERIVED,
    KP_FLAG,
    KP_NONE,
    KP_XYZ,
    LENGTH,
    NCOL,
    VX,
    VY,
    YAW,
    YAW_RATE,
    IntArray,
    X,
    Y,
)
from tracking.types import NUM_KEYPOINTS, AgentClass, AgentHistory, BoolArray, FloatArray

StoredTrack = tuple[
    int, AgentClass, IntArray, FloatArray, tuple[FloatArray, FloatArray, npt.NDArray[np.int8]]
]
"""(track id, class, stamps [n], rows [n, NCOL], (keypoints, confidences, flags)) of a store."""


def histories_from_stores(
    tracks: Sequence[StoredTrack],
    t_ns: int,
    steps: int,
    dt_s: float,
    max_age_s: float = DEFAULT_MAX_AGE_S,
    labels: Mapping[int, int | None] | None = None,
) -> list[AgentHistory]:
    """:func:`history_from_store` of many tracks at one time, the arithmetic done for all at once.

    Args:
        tracks: the tracks' stored states (``TrackBuffer.view`` / ``keypoints_view``).
        labels: track id → fine label (``AgentHistory.label``); None where missing.
    """
    n = len(tracks)
    s_ns = step_times(t_ns, steps, dt_s, future=False)  # [T]
    max_age_ns = round(max_age_s * 1e9)
    idx = np.full((n, steps), -1, dtype=np.int64)
    t_at = np.zeros((n, steps), dtype=np.int64)  # [N, T] stamp of the state each step uses
    r = np.zeros((n, steps, NCOL))
    kx, kc = np.zeros((n, steps, NUM_KEYPOINTS, 3)), np.zeros((n, steps, NUM_KEYPOINTS))
    kf = np.zeros((n, steps), dtype=np.int8)
    for a, (_, _, t, rows, (xyz, conf, flag)) in enumerate(tracks):
        if not len(t):
            continue
        i = newest_updated(t, rows, s_ns, max_age_ns)
        safe = np.maximum(i, 0)
        idx[a], t_at[a], r[a] = i, t[safe], rows[safe]
        kx[a], kc[a], kf[a] = xyz[safe], conf[safe], flag[safe]
    ids = [(tid, cls) for tid, cls, *_ in tracks]
    return _histories_at(ids, t_ns, dt_s, s_ns, idx, t_at, r, (kx, kc, kf), max_age_s, labels)


def histories_from_frames(
    store: FrameStore,
    tracks: Sequence[tuple[int, AgentClass, int]],
    t_ns: int,
    steps: int,
    dt_s: float,
    max_age_s: float = DEFAULT_MAX_AGE_S,
    labels: Mapping[int, int | None] | None = None,
) -> list[AgentHistory]:
    """:func:`histories_from_stores` of the live tracks of a :class:`FrameStore`.

    The tracks share the store's frames, so the newest updated state of every
    (track, step) is found and gathered at once; a track whose first state is
    after ``t_ns`` is left out.

    Args:
        tracks: (track id, class, store key) of each track.
        labels: track id → fine label (``AgentHistory.label``); None where missing.
    """
    s_ns = step_times(t_ns, steps, dt_s, future=False)  # [T]
    own = store.own
    if own and any(key in own for *_, key in tracks):  # some moved out of the frames
        out = histories_from_frames(
            store, [tr for tr in tracks if tr[2] not in own], t_ns, steps, dt_s, max_age_s, labels
        )
        bufs = [(tid, cls, own[key]) for tid, cls, key in tracks if key in own]
        apart = [
            (tid, cls, *b.view(), b.keypoints_view()) for tid, cls, b in bufs if b.t_ns[0] <= t_ns
        ]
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
    # the newest detection-updated state at or before it (what the walk of newest_updated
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
    ids: Sequence[tuple[int, AgentClass]],
    t_ns: int,
    dt_s: float,
    s_ns: IntArray,
    idx: IntArray,
    t_at: IntArray,
    r: FloatArray,
    kp: tuple[FloatArray, FloatArray, npt.NDArray[np.generic]],
    max_age_s: float,
    labels: Mapping[int, int | None] | None = None,
) -> list[AgentHistory]:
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
        [i for i, _ in ids],
        [c for _, c in ids],
        [t_ns] * n,
        [dt_s] * n,
        xy,
        vel,
        yaw,
        valid,
        kp_xyz,
        kp_conf,
        size,
        derived.tolist(),
        None if labels is None else [labels.get(i) for i, _ in ids],
    )
