"""The states of every live track in one frame-major array (:class:`FrameStore`).

Rows are the wide rows of :mod:`tracking.store` (state, then keypoints). Each
frame appends the rows of all live tracks with one scatter; the histories of
all tracks are one gather (:func:`tracking.history.histories_from_frames`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from tracking.store import WIDE, IntArray, TrackBuffer
from tracking.types import BoolArray, FloatArray, TrackState


class FrameStore:
    """The states of every live track, frame-major: one scatter a frame, one gather a history.

    A live track stores a state at every frame from its first on, so the live
    tracks share one time axis: frame ``f`` (numbered from the first frame ever)
    of the track in slot ``s`` is ``data[f - base, s]``, a wide row (the state row
    of :mod:`tracking.store`, then its keypoints). A track is known by the key
    :meth:`open` gives; a
    slot is free again once its track has left (the store writes only new
    frames, so the old ones stay as they were). When the arrays are full, the
    frames no track reaches back to are dropped before the arrays grow; past
    ``max_frames`` frames, the tracks that hold the oldest frames in place move
    to a :class:`TrackBuffer` of their own instead (memory stays about the sum
    of the tracks' lengths, as with one buffer a track).

    Attributes:
        t_ns: [capacity] frame stamps (rows ``0 .. n - 1`` used).
        data: [capacity, slots, WIDE] wide rows.
        newest_updated: [capacity, slots] frame number of the newest
            detection-updated state at or before each frame (of whichever track
            held the slot then).
        first: [slots] frame number of each slot's oldest kept state (``FREE``: free).
        base: frame number of row 0.
        n: rows used.
        slot_of: key -> slot of the tracks in the frames.
        own: key -> the buffer of a track moved out of the frames.
    """

    FREE = 2**62

    def __init__(self, capacity: int = 512, slots: int = 16, max_frames: int = 1024) -> None:
        self.t_ns: IntArray = np.zeros(capacity, dtype=np.int64)
        self.data: FloatArray = np.empty((capacity, slots, WIDE))  # read only where written
        self.newest_updated: IntArray = np.full((capacity, slots), -1, dtype=np.int64)
        self.first: IntArray = np.full(slots, self.FREE, dtype=np.int64)
        self.base = 0
        self.n = 0
        self.slot_of: dict[int, int] = {}
        self.own: dict[int, TrackBuffer] = {}
        self._max_frames = max_frames
        self._free = list(range(slots - 1, -1, -1))  # popped from the end: lowest first
        self._next_key = 0

    def open(self) -> int:
        """The key of a new track, whose first state is the next frame appended."""
        if not self._free:
            self._grow_slots()
        slot = self._free.pop()
        self.first[slot] = self.base + self.n
        key = self._next_key
        self._next_key += 1
        self.slot_of[key] = slot
        return key

    def release(self, key: int) -> TrackBuffer:
        """The states of a track that has left, in a buffer of its own; the store forgets it."""
        buf = self.own.pop(key, None)
        if buf is None:
            buf = self.buffer(key)
            self._free_slot(self.slot_of.pop(key))
        return buf

    def forget(self, key: int) -> None:
        """Forget a track that has left, and its states."""
        if self.own.pop(key, None) is None:
            self._free_slot(self.slot_of.pop(key))

    def _free_slot(self, slot: int) -> None:
        self.first[slot] = self.FREE
        self._free.append(slot)

    def append(self, t_ns: int, keys: Sequence[int], block: FloatArray, updated: BoolArray) -> None:
        """Store one frame: ``block`` [N, WIDE] rows of the tracks ``keys`` [N].

        Args:
            updated: [N] the rows updated by a detection at ``t_ns``.
        """
        if self.n == self.t_ns.shape[0]:
            self._make_room()
        if self.own:
            in_frames = []
            for i, key in enumerate(keys):
                if key in self.own:
                    self.own[key].append_wide(t_ns, block[i])
                else:
                    in_frames.append(i)
            keys = [keys[i] for i in in_frames]
            block, updated = block[in_frames], updated[in_frames]
        slot_of = self.slot_of
        slots = np.fromiter(map(slot_of.__getitem__, keys), dtype=np.intp, count=len(keys))
        k = self.n
        self.t_ns[k] = t_ns
        self.data[k][slots] = block  # (a view, then a one-axis scatter: numpy's fast path)
        prev = self.newest_updated[k - 1][slots] if k else -1
        self.newest_updated[k][slots] = np.where(updated, self.base + k, prev)
        self.n = k + 1

    def _make_room(self) -> None:
        """Drop the frames before every track's first state, or double the capacity."""
        n = self.n
        drop = self._droppable()
        if drop < max(n // 2, 1) and n >= self._max_frames:
            # the tracks that hold the oldest half in place move out of the frames
            cut = self.base + n // 2
            for key, slot in list(self.slot_of.items()):
                if self.first[slot] < cut:
                    self.own[key] = self.buffer(key)
                    self._free_slot(self.slot_of.pop(key))
            drop = self._droppable()
        if drop >= max(n // 2, 1):
            for a in (self.t_ns, self.data, self.newest_updated):
                a[: n - drop] = a[drop:n]
            self.base += drop
            self.n = n - drop
            return
        cap = 2 * self.t_ns.shape[0]
        for name in ("t_ns", "data", "newest_updated"):
            old = getattr(self, name)
            new = np.empty((cap, *old.shape[1:]), dtype=old.dtype)
            new[:n] = old[:n]
            if name == "newest_updated":
                new[n:] = -1
            setattr(self, name, new)

    def _droppable(self) -> int:
        used = self.first[self.first != self.FREE]
        return (int(used.min()) if len(used) else self.base + self.n) - self.base

    def _grow_slots(self) -> None:
        s, n = self.first.shape[0], self.n
        data = np.empty((self.data.shape[0], 2 * s, WIDE))  # pages touched only as written
        data[:n, :s] = self.data[:n]  # the frames not appended yet are never read
        newest = np.full((self.data.shape[0], 2 * s), -1, dtype=np.int64)
        newest[:n, :s] = self.newest_updated[:n]
        first = np.full(2 * s, self.FREE, dtype=np.int64)
        first[:s] = self.first
        self.data, self.newest_updated, self.first = data, newest, first
        self._free.extend(range(2 * s - 1, s - 1, -1))

    def states(self, key: int) -> tuple[IntArray, FloatArray]:
        """The stamps [n] and wide rows [n, WIDE] of a track in the frames (views)."""
        slot = self.slot_of[key]
        lo = int(self.first[slot]) - self.base
        return self.t_ns[lo : self.n], self.data[lo : self.n, slot]

    def buffer(self, key: int, since_ns: int | None = None) -> TrackBuffer:
        """A :class:`TrackBuffer` copy of the states (at or after ``since_ns``) of a track."""
        own = self.own.get(key)
        if own is not None:
            return own.copy(since_ns)
        t, wide = self.states(key)
        i = 0 if since_ns is None else int(np.searchsorted(t, since_ns))
        return TrackBuffer.of_wide(t[i:], wide[i:])

    def newest(self, key: int) -> TrackState:
        """The newest state of a track."""
        own = self.own.get(key)
        if own is not None:
            return own.state(own.n - 1)
        t, wide = self.states(key)
        return TrackBuffer.of_wide(t[-1:], wide[-1:]).state(0)

    def drop_before(self, key: int, t_ns: int, slack: int = 32) -> None:
        """:meth:`TrackBuffer.drop_before` of a track (the same states go)."""
        own = self.own.get(key)
        if own is not None:
            own.drop_before(t_ns, slack)
            return
        t, _ = self.states(key)
        n, slack = len(t), max(slack, 1)
        if n <= slack or t[slack - 1] >= t_ns:
            return  # fewer than ``slack`` states are due
        self.first[self.slot_of[key]] += min(int(np.searchsorted(t, t_ns)), n - 1)
