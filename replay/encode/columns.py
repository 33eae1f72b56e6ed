"""[N, ...] columns of the ``/silm/`` records (see :mod:`replay.encode.records`), from numpy.

Each function gives the bytes or values the one-object-at-a-time writers gave,
bit for bit: copies, the same numpy operations on arrays of the same shapes, or
``math`` where those wrote with ``math``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from replay.encode.messages import uuid_bytes
from tracking.types import AgentHistory

FloatArray = npt.NDArray[np.float64]

_SILM = np.frombuffer(b"silm", np.uint8)


def uuids(ids: list[int]) -> npt.NDArray[np.uint8]:
    """[N, 16] ``uuid_bytes`` of each track id."""
    if min(ids) >= 0 and max(ids) < 1 << 64:  # the 12 big-endian bytes: 4 zeros, a u64
        out = np.zeros((len(ids), 16), np.uint8)
        out[:, :4] = _SILM
        out[:, 8:] = np.array(ids, dtype=">u8").view(np.uint8).reshape(-1, 8)
        return out
    return np.frombuffer(b"".join(map(uuid_bytes, ids)), np.uint8).reshape(-1, 16)


def pairs(xy: FloatArray) -> npt.NDArray[np.void]:
    """[...] the float64 x y pairs of [..., 2] ``xy`` as 16-byte units (copied bit for bit)."""
    return np.ascontiguousarray(xy, dtype="<f8").view("V16")[..., 0]


def starts(histories: Sequence[AgentHistory]) -> FloatArray:
    """[N, 2] current positions."""
    return np.array([h.xy_m[-1] for h in histories], dtype=np.float64).reshape(-1, 2)


# A pose of a path: x y (one 16-byte unit to copy), z qx qy (zero), qz qw
_PATH_POSE = np.dtype([("xy", "V16"), ("zxy", "<f8", (3,)), ("qz", "<f8"), ("qw", "<f8")])


def path_records(
    start: FloatArray,
    xy: FloatArray,
    probs: FloatArray,
    orders: npt.NDArray[np.intp],
    sec: int,
    nsec: int,
) -> npt.NDArray[np.uint8]:
    """[N, K (16 + 56 (F+1))] the ``PredictedPath`` bytes of every agent's K paths, unpadded.

    Per path (most probable first): the path length (u32), the F+1 poses
    (x y z qx qy qz qw, yaw along the path, the first as the second),
    ``time_step`` and ``confidence``.

    Args:
        start: [N, 2] current positions.
        xy: [N, M, F, 2] predicted positions.
        probs: [N, M] mode probabilities.
        orders: [N, K] the modes to write, in order.
    """
    n, m_count, f1 = xy.shape[0], xy.shape[1], xy.shape[2] + 1
    k = orders.shape[1]
    pts = np.empty((n, m_count, f1, 2))  # [N, M, F+1, 2]
    pts[:, :, 0] = start[:, None]
    pts[:, :, 1:] = xy
    d = pts[:, :, 1:] - pts[:, :, :-1]  # [N, M, F, 2]
    yaw = np.empty((n, m_count, f1))  # [N, M, F+1]
    yaw[..., 1:] = np.arctan2(d[..., 1], d[..., 0])
    yaw[..., :1] = yaw[..., 1:2]
    half = yaw / 2.0
    dt = np.dtype(
        [("n", "<u4"), ("poses", _PATH_POSE, (f1,)), ("sec", "<i4"), ("nsec", "<u4"), ("p", "<f4")]
    )
    rec = np.zeros(n * k, dtype=dt)  # [N K]
    rec["n"] = f1
    rows = (np.arange(0, n * m_count, m_count)[:, None] + orders).ravel()  # [N K] rows of [N M]
    poses = rec["poses"]  # [N K, F+1]
    poses["xy"] = pairs(pts).reshape(n * m_count, f1).take(rows, axis=0)
    poses["qz"] = np.sin(half).reshape(n * m_count, f1).take(rows, axis=0)
    poses["qw"] = np.cos(half).reshape(n * m_count, f1).take(rows, axis=0)
    rec["sec"], rec["nsec"] = sec, nsec
    rec["p"] = probs.reshape(-1).take(rows)
    return rec.view(np.uint8).reshape(n, k * dt.itemsize)
