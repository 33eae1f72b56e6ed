"""A growing message buffer in CDR (little-endian, aligned) or ROS 1 (unaligned) layout.

The direct serialisers of :mod:`replay.encode.cdr_writers` write their headers and
variable fields through :class:`Out`; :func:`message_offset` says where the records of
:mod:`replay.encode.records` that follow a buffer start in the message.
"""

from __future__ import annotations

import math
import struct

_U32 = struct.Struct("<I")
_I32 = struct.Struct("<i")
_F32 = struct.Struct("<f")


class Out:
    """A growing message buffer with CDR alignment (or none, for ROS 1)."""

    __slots__ = ("b", "ros1")

    def __init__(self, ros1: bool) -> None:
        self.ros1 = ros1
        self.b = bytearray() if ros1 else bytearray(b"\x00\x01\x00\x00")

    def align(self, n: int) -> None:
        if not self.ros1:
            pad = -(len(self.b) - 4) % n
            if pad:
                self.b += bytes(pad)

    def u8(self, v: int) -> None:
        self.b.append(v & 0xFF)

    def u32(self, v: int) -> None:
        self.align(4)
        self.b += _U32.pack(v)

    def i32(self, v: int) -> None:
        self.align(4)
        self.b += _I32.pack(v)

    def f32(self, v: float) -> None:
        self.align(4)
        try:
            self.b += _F32.pack(v)
        except OverflowError:  # beyond float32 (a metric of absurd input): inf, as numpy casts
            self.b += _F32.pack(math.copysign(math.inf, v))

    def f64s(self, raw: bytes) -> None:
        """Pre-packed little-endian float64s."""
        self.align(8)
        self.b += raw

    def string(self, s: str) -> None:
        data = s.encode()
        if self.ros1:
            self.u32(len(data))
            self.b += data
        else:
            self.u32(len(data) + 1)
            self.b += data + b"\x00"

    def time(self, t_ns: int) -> None:
        self.i32(int(t_ns // 1_000_000_000))
        self.u32(int(t_ns % 1_000_000_000))

    def header(self, t_ns: int, frame_id: str) -> None:
        if self.ros1:
            self.u32(0)  # seq
        self.time(t_ns)
        self.string(frame_id)

    def bytes(self) -> bytes:
        return bytes(self.b)


def message_offset(b: bytearray, ros1: bool) -> int:
    """The message offset of the end of ``b`` (CDR counts from the end of its header)."""
    return len(b) if ros1 else len(b) - 4
