"""Fixed-layout CDR records of many objects at once: one numpy record array per layout.

The objects of a ``/silm/`` message have the same fields and sizes (the
strings are constants, the sequences have one length per message), so their
bytes are those of a numpy structured array whose field offsets carry the CDR
padding. The padding of a record only depends on its start offset modulo its
widest alignment (8 with a float64), and its end modulo that does not (the
widest field is aligned whatever the start): every record after the first has
one layout. :class:`Records` fills one array in that layout and moves the
fields of the first record into its own (a few byte slices).

CDR offsets here count from the end of the 4-byte encapsulation header; ROS 1
has no padding at all.
"""

from __future__ import annotations

import functools

import numpy as np

# name, element format ("<f8", "<u4", "u1", "V16", ...), element shape (() for one), alignment
# (0: the element size; a byte blob or "V" unit holding wider fields gives theirs)
Field = tuple[str, str, tuple[int, ...], int]


def _align(fmt: str, align: int) -> int:
    a = align or np.dtype(fmt).itemsize
    assert a in (1, 2, 4, 8), f"{fmt}: give a CDR alignment"  # "V16" and wider: theirs
    return a


@functools.lru_cache(maxsize=128)
def modulus(fields: tuple[Field, ...], ros1: bool) -> int:
    """The widest alignment of ``fields`` (1 for ROS 1): the layout repeats with it."""
    return 1 if ros1 else max((_align(fmt, align) for _, fmt, _, align in fields), default=1)


@functools.lru_cache(maxsize=128)
def layout(fields: tuple[Field, ...], start: int, ros1: bool) -> np.dtype[np.void]:
    """The record dtype of ``fields`` for a record at a message offset ``start``.

    Each field is aligned as CDR aligns it from that offset (not at all for ROS 1);
    the record ends with its last field (the next record pads for itself).
    Call with ``start`` modulo :func:`modulus`: the same layout for the same remainder.
    """
    off = start
    names, formats, offsets = [], [], []
    for name, fmt, shape, align in fields:
        if not ros1:
            off += -off % _align(fmt, align)
        names.append(name)
        formats.append((fmt, shape) if shape else fmt)
        offsets.append(off - start)
        off += np.dtype((fmt, shape) if shape else fmt).itemsize
    return np.dtype(
        {"names": names, "formats": formats, "offsets": offsets, "itemsize": off - start}
    )


class Records:
    """``n`` records of ``fields`` to append to a message at a given offset.

    Fill the fields of :attr:`rec` (padding and unset fields are zero), then
    join the message's bytes before ``offset`` and the :meth:`parts`.
    """

    __slots__ = ("_main", "plan", "rec")

    def __init__(self, fields: tuple[Field, ...], n: int, ros1: bool, offset: int) -> None:
        """Plan the layouts of the records.

        Args:
            fields: the fields of one record, in message order.
            n: the number of records.
            ros1: no padding (ROS 1) instead of CDR's.
            offset: the message offset of the first record (after the CDR header).
        """
        mod = modulus(fields, ros1)
        first = layout(fields, offset % mod, ros1)
        s = (offset + first.itemsize) % mod  # where the second record starts
        self._main = layout(fields, s, ros1)  # and every record after it
        assert (s + self._main.itemsize) % mod == s  # alignments: powers of 2
        # (layout, records) runs; parts moves the first record into its layout
        self.plan = [(first, 1), (self._main, n - 1)] if n else []
        self.rec = np.zeros(n, self._main)

    def parts(self) -> list[bytes | memoryview]:
        """The records' bytes, in pieces (to ``b"".join`` after the message's bytes before them)."""
        out: list[bytes | memoryview] = []
        i = 0
        for dt, count in self.plan:
            part = self.rec[i : i + count]
            if dt is not self._main:  # the first record: its fields moved
                raw, moved = part.tobytes(), bytearray(dt.itemsize)
                for src, dst, size in _moves(self._main, dt):
                    moved[dst : dst + size] = raw[src : src + size]
                out.append(bytes(moved))
            else:
                out.append(part.data)  # a memoryview: no copy before the join
            i += count
        return out


@functools.lru_cache(maxsize=128)
def _moves(src: np.dtype[np.void], dst: np.dtype[np.void]) -> tuple[tuple[int, int, int], ...]:
    """(source offset, destination offset, bytes) runs that copy a record's fields between layouts.

    Fields next to each other in both layouts are one run.
    """
    assert src.names is not None and src.fields is not None and dst.fields is not None
    runs: list[list[int]] = []
    for name in src.names:  # in message order
        fmt, src_off = src.fields[name][:2]
        dst_off = dst.fields[name][1]
        last = runs[-1] if runs else None
        if last and last[0] + last[2] == src_off and last[1] + last[2] == dst_off:
            last[2] += fmt.itemsize
        else:
            runs.append([src_off, dst_off, fmt.itemsize])
    return tuple((a, d, n) for a, d, n in runs)
