"""Direct CDR reader of ``silm_msgs/KeypointsArray`` (see :mod:`replay.decode.cdr_readers`).

Entries of 9 points and 9 confidences are read as one run (:mod:`replay.decode.cdr`)
when every entry has the layout of the first; else entry by entry.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

import numpy as np

from replay.decode.cdr import U32, Fields, header, records, seq_len, string, walk_or_run
from replay.decode.keypoints import KeypointRun, KeypointsSet
from replay.decode.objects import DecodeContext
from tracking.keypoints import frozen_keypoints
from tracking.types import NUM_KEYPOINTS, Keypoints

_KP_HEAD = struct.Struct("<IB3xI")  # detection_index, category, (pad), points length


_Entry = tuple[int, Keypoints] | None
"""A keypoints entry: (detection index, keypoints), None when it has not 9 points."""


def _kp_entry(b: memoryview, p: int) -> tuple[_Entry, int]:
    """The ``AgentKeypoints`` at ``p`` and the offset after it."""
    p += -p % 4
    index, _, n = _KP_HEAD.unpack_from(b, p)
    p += 12
    if n:  # the points align to 8 only when there is one (as CDR writers and rosbags do)
        p += -p % 8
    xyz = np.frombuffer(b, "<f8", 3 * n, p)
    p += 24 * n
    p += -p % 4
    (m,) = U32.unpack_from(b, p)
    p += 4
    conf = np.frombuffer(b, "<f4", m, p)
    p += 4 * m
    derived = bool(b[p])
    p += 1
    if n != NUM_KEYPOINTS or m != NUM_KEYPOINTS:
        return None, p
    # copies: the message buffer is not kept
    pts, cf = xyz.reshape(n, 3).astype(np.float64), conf.astype(np.float64)
    pts.setflags(write=False)
    cf.setflags(write=False)
    return (index, frozen_keypoints(pts, cf, derived)), p


class _KpLayout(NamedTuple):
    """One ``AgentKeypoints`` of a run of equal ones (9 points, 9 confidences): offsets from
    its start (where :func:`_kp_entry` begins it), in bytes."""

    size: int  # from its start to the next one's start: a multiple of 8
    head: int  # detection_index u32, category u8, 3 pad, points length u32
    points: int  # 9 x 3 f64
    confidence: int  # confidence length u32, then 9 f32
    derived: int  # bool


def _kp_layout(b: memoryview, s: int) -> _KpLayout | None:
    """The layout of the entry at ``s``; None when it has not 9 points and 9 confidences or
    its size is not a multiple of 8."""
    head = s + -s % 4
    (n,) = U32.unpack_from(b, head + 8)
    p = head + 12
    p += -p % 8
    pts = p
    p += 24 * n
    p += -p % 4
    (m,) = U32.unpack_from(b, p)
    end = p + 4 + 4 * m + 1
    if n != NUM_KEYPOINTS or m != NUM_KEYPOINTS or (end - s) % 8:
        return None
    return _KpLayout(end - s, head - s, pts - s, p - s, end - 1 - s)


def _kp_run(data: bytes, b: memoryview, s: int, m: int) -> KeypointRun | None:
    """The ``m`` entries from offset ``s`` of ``b`` when every one has the layout of the first
    (checked: its lengths and the message length), else None."""
    try:
        lay = _kp_layout(b, s)
    except struct.error:  # truncated: the walker raises where it used to
        return None
    if lay is None or s + m * lay.size > len(b):
        return None
    h, c, k = lay.head, lay.confidence, NUM_KEYPOINTS
    fields: Fields = (
        ("index", "<u4", h),
        ("n_pts", "<u4", h + 8),
        ("pts", ("<f8", (k, 3)), lay.points),
        ("n_conf", "<u4", c),
        ("conf", ("<f4", (k,)), c + 4),
        ("derived", "u1", lay.derived),
    )
    rec = records(data, 4 + s, m, fields, lay.size)
    if rec["n_pts"].tolist().count(k) != m or rec["n_conf"].tolist().count(k) != m:
        return None
    return KeypointRun.of(rec["index"], rec["pts"], rec["conf"], rec["derived"])  # copies


def keypoints_array(data: bytes, ctx: DecodeContext) -> KeypointsSet:
    """CDR ``silm_msgs/KeypointsArray`` → keypoints by detection index (a run of equal entries
    as columns, :class:`~replay.decode.keypoints.KeypointRun`)."""
    b = memoryview(data)[4:]
    t_ns, frame, p = header(b)
    topic, p = string(b, p)
    count, p = seq_len(b, p)
    entries, run = walk_or_run(
        p, count, lambda s, m: _kp_run(data, b, s, m), lambda s: _kp_entry(b, s)
    )
    walked: dict[int, Keypoints] = dict(e for e in entries if e is not None)
    return KeypointsSet(t_ns, frame, topic, walked, run)
