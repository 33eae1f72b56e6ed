"""CDR primitives shared by the direct readers, and runs of equal records.

Offsets are relative to the end of the 4-byte CDR encapsulation header; a reader
walks one message with a local offset ``p`` (no per-field method calls) and aligns a
primitive to its size with ``p += -p % n``.

Most messages hold a run of items of one size (one classification, the same
footprint length, nine keypoints). When an item's size is a multiple of 8, CDR
alignment (relative to the payload start) repeats, so every later item with the same
sequence lengths has the same layout: :func:`records` views them all at once and
:func:`walk_or_run` chooses between the run and the walk.
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

U32 = struct.Struct("<I")
_HDR = struct.Struct("<iII")  # stamp sec, nanosec, frame_id length


def header(b: memoryview) -> tuple[int, str, int]:
    """``std_msgs/Header`` at offset 0: (stamp ns, frame_id, offset after it)."""
    sec, nsec, n = _HDR.unpack_from(b, 0)
    if nsec >= 1_000_000_000:
        raise ValueError(f"header stamp nanosec {nsec} is not below 1e9")
    frame = bytes(b[12 : 12 + max(n - 1, 0)]).decode()
    return int(sec) * 1_000_000_000 + int(nsec), frame, 12 + n


def seq_len(b: memoryview, p: int) -> tuple[int, int]:
    """A CDR sequence/string length at ``p`` (4-aligned first): (length, offset after it)."""
    p += -p % 4
    (n,) = U32.unpack_from(b, p)
    return n, p + 4


def string(b: memoryview, p: int) -> tuple[str, int]:
    n, p = seq_len(b, p)
    return bytes(b[p : p + max(n - 1, 0)]).decode(), p + n


Fields = tuple[tuple[str, Any, int], ...]
"""Fields of a record: (name, numpy format, offset in the record)."""


def records(data: bytes, offset: int, m: int, fields: Fields, size: int) -> np.ndarray:
    """[m] view of the ``m`` records of ``size`` bytes at ``offset`` of ``data``."""
    return np.ndarray((m,), _record_dtype(fields, size), data, offset)


@functools.lru_cache(maxsize=64)
def _record_dtype(fields: Fields, size: int) -> np.dtype[np.void]:
    names, formats, offsets = zip(*fields, strict=True)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": size})


_T = TypeVar("_T")
_R = TypeVar("_R")
MIN_RUN = 6
"""Fewer items are walked: taking a run costs about as much as walking 6 (measured)."""


def walk_or_run(
    p: int,
    count: int,
    run_at: Callable[[int, int], _R | None],
    walk: Callable[[int], tuple[_T, int]],
) -> tuple[list[_T], _R | None]:
    """The ``count`` items from ``p``: as a run of equal items from item 0, or from item 1
    (item 0, which may be aligned unlike the rest, walked), or all walked (so are fewer than
    ``MIN_RUN``): (walked, run)."""
    walked: list[_T] = []
    run = run_at(p, count) if count >= MIN_RUN else None
    if run is None and count > MIN_RUN:
        item, p = walk(p)
        walked.append(item)
        run = run_at(p, count - 1)
    if run is None:
        for _ in range(count - len(walked)):
            item, p = walk(p)
            walked.append(item)
    return walked, run
