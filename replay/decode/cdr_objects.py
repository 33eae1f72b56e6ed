"""Where an autoware object keeps its fields in CDR: its classification, shape and layout.

The parts of an object the direct readers (:mod:`replay.decode.cdr_readers`) read alike: the
most probable class of its classification sequence, the dimensions after its footprint, and
the layout of one object of a run of equal objects (its size and field offsets).
"""

from __future__ import annotations

import struct
from typing import NamedTuple

from replay.decode.cdr import U32
from tracking.types import AUTOWARE_TO_CLASS, AgentClass

F32 = struct.Struct("<f")
_V3 = struct.Struct("<3d")
COV = 36 * 8
_ONE_CLASS = struct.Struct("<IB3xf")  # sequence length, then its first (label, probability)

# Offsets: see :mod:`replay.decode.cdr`.


def best_class(b: memoryview, p: int) -> tuple[AgentClass, int, int]:
    """Class and label of the most probable entry of the classification sequence at ``p``
    (4-aligned), and the offset after it (an unknown class: label 0)."""
    n, label, prob = _ONE_CLASS.unpack_from(b, p)  # the common case: one entry
    if n == 1:
        cls = AUTOWARE_TO_CLASS.get(label, AgentClass.UNKNOWN) if prob >= 0 else AgentClass.UNKNOWN
        return cls, label if cls is not AgentClass.UNKNOWN else 0, p + 12
    p += 4
    best, best_p = 0, -1.0
    for _ in range(n):
        label = b[p]
        p += 4  # u8 label, then the f32 probability, 4-aligned
        (prob,) = F32.unpack_from(b, p)
        p += 4
        if prob > best_p:
            best, best_p = label, prob
    cls = AUTOWARE_TO_CLASS.get(best, AgentClass.UNKNOWN) if best_p >= 0 else AgentClass.UNKNOWN
    return cls, best if cls is not AgentClass.UNKNOWN else 0, p


def dimensions(b: memoryview, p: int) -> tuple[float, float, float, int]:
    """``Shape`` at ``p``: the (x, y, z) of its dimensions and the offset after it."""
    p += 1  # type
    p += -p % 4
    (n,) = U32.unpack_from(b, p)
    p += 4 + 12 * n  # footprint Point32s
    p += -p % 8
    x, y, z = _V3.unpack_from(b, p)
    return float(x), float(y), float(z), p + 24


class Layout(NamedTuple):
    """One object of a run of equal objects: its size and where it keeps its fields (offsets
    from its start, which is where the walker begins it; in bytes)."""

    size: int  # from its start to the next object's start: a multiple of 8
    classes: int  # classification length (1), then label u8, 3 pad, probability f32
    pose: int  # 7 f64: position, orientation (x, y, z, w)
    footprint: int  # footprint length (u32), equal in every object of the run:
    footprint_len: int  # that length
    dims: int  # 3 f64


def object_layout(b: memoryview, s: int, tracked: bool) -> Layout | None:
    """The layout of the (tracked) object at ``s`` as the walker of
    :mod:`replay.decode.cdr_readers` walks it; None when it has not exactly one
    classification or its size is not a multiple of 8."""
    p = s + 16 if tracked else s  # UUID
    p += -p % 4
    cls = p + 4  # after existence_probability
    if U32.unpack_from(b, cls)[0] != 1:
        return None
    p = cls + 12
    p += -p % 8
    pose = p
    p += 56 + COV + (0 if tracked else 2)
    p += -p % 8
    p += 48 + COV  # twist with covariance
    p += (-p % 8 + 6 * 8 + COV + 2) if tracked else 2
    p += 1  # shape type
    p += -p % 4
    foot = p
    (n,) = U32.unpack_from(b, p)
    p += 4 + 12 * n
    p += -p % 8
    if (p + 24 - s) % 8:
        return None
    return Layout(p + 24 - s, cls - s, pose - s, foot - s, n, p - s)
