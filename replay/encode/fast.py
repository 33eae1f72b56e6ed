"""Direct serialisers of the four ``/silm/`` messages (CDR little-endian or ROS 1), no objects.

Building rosbags message objects for every pose and serialising them costs
tens of milliseconds per prediction time; these functions write the same
bytes straight from numpy arrays (a pose path is one ``tobytes``). The field
layouts are those of :mod:`replay.msgs` (ROS 2 Humble / ROS 1 Noetic bases);
``tests/replay/test_encode.py`` checks the bytes equal rosbags' serialisation
of the objects :mod:`replay.encode.messages` builds, for both ROS versions.

CDR: a 4-byte encapsulation header (``00 01 00 00``), then each primitive
aligned to its size relative to the end of that header; strings are
length-prefixed with a NUL. ROS 1: no header, no alignment, no NUL, and
``Header`` has a leading ``seq``.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from replay.encode.messages import uuid_bytes
from replay.pipeline.scores import AgentScore, ClassScore
from tracking.types import CLASS_TO_AUTOWARE, AgentClass, AgentHistory

FloatArray = npt.NDArray[np.float64]
_ZEROS36 = bytes(36 * 8)
_U32 = struct.Struct("<I")
_I32 = struct.Struct("<i")
_F32 = struct.Struct("<f")
_F64 = struct.Struct("<d")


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
        self.b += _F32.pack(v)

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


def _pose_raw(x: float, y: float, z: float, yaw: float) -> bytes:
    return struct.pack("<7d", x, y, z, 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


def _classification(o: Out, cls: AgentClass) -> None:
    o.u32(1)
    o.u8(CLASS_TO_AUTOWARE[AgentClass(cls)])
    o.f32(1.0)


def _shape(o: Out, size: FloatArray) -> None:
    o.u8(0)  # BOUNDING_BOX
    o.u32(0)  # footprint: no points
    o.f64s(struct.pack("<3d", float(size[0]), float(size[1]), float(size[2])))


def tracks_bytes(ros1: bool, t_ns: int, histories: Sequence[AgentHistory]) -> bytes:
    """``TrackedObjects`` (see :func:`replay.encode.messages.tracks_msg`)."""
    o = Out(ros1)
    o.header(t_ns, "map")
    live = [h for h in histories if h.valid[-1]]
    o.u32(len(live))
    for h in live:
        o.b += uuid_bytes(h.track_id)
        o.f32(1.0)
        _classification(o, h.agent_class)
        x, y = float(h.xy_m[-1][0]), float(h.xy_m[-1][1])
        yaw = float(h.yaw_rad[-1])
        vx, vy = float(h.vel_mps[-1][0]), float(h.vel_mps[-1][1])
        c, s = math.cos(yaw), math.sin(yaw)
        o.f64s(_pose_raw(x, y, 0.0, yaw) + _ZEROS36)  # pose_with_covariance
        o.u8(2)  # orientation_availability AVAILABLE
        twist = struct.pack("<6d", c * vx + s * vy, -s * vx + c * vy, 0.0, 0.0, 0.0, 0.0)
        o.f64s(twist + _ZEROS36)  # twist (object frame) + covariance
        o.f64s(bytes(6 * 8) + _ZEROS36)  # acceleration_with_covariance
        o.u8(0)  # is_stationary
        _shape(o, h.size_m)
    return o.bytes()


def _path_blocks(start: FloatArray, xy: FloatArray) -> FloatArray:
    """[N, M, F+1, 7] poses (x y z qx qy qz qw) of each agent's M paths from its ``start``.

    Args:
        start: [N, 2] current positions.
        xy: [N, M, F, 2] predicted positions.
    """
    n, m_count = xy.shape[0], xy.shape[1]
    pts = np.concatenate([np.broadcast_to(start[:, None, None, :], (n, m_count, 1, 2)), xy],
                         axis=2)  # [N, M, F+1, 2]  # fmt: skip
    d = np.diff(pts, axis=2)  # [N, M, F, 2]
    yaw = np.arctan2(d[..., 1], d[..., 0])
    yaw = np.concatenate([yaw[..., :1], yaw], axis=2)  # [N, M, F+1]
    block = np.zeros((*pts.shape[:3], 7), dtype="<f8")
    block[..., :2] = pts
    block[..., 5] = np.sin(yaw / 2.0)
    block[..., 6] = np.cos(yaw / 2.0)
    return block


def _marker_vertices(start: FloatArray, xy: FloatArray) -> FloatArray:
    """[N, M * F * 2, 3] LINE_LIST vertices of every agent (as ``messages.marker_points``)."""
    n, m_count, f_count = xy.shape[0], xy.shape[1], xy.shape[2]
    path = np.concatenate([np.broadcast_to(start[:, None, None, :], (n, m_count, 1, 2)), xy],
                          axis=2)  # [N, M, F+1, 2]  # fmt: skip
    seg = np.stack([path[:, :, :-1], path[:, :, 1:]], axis=3).reshape(n, m_count * f_count * 2, 2)
    out = np.full((n, m_count * f_count * 2, 3), 0.2, dtype="<f8")
    out[..., :2] = seg
    return out


def _starts(histories: Sequence[AgentHistory]) -> FloatArray:
    """[N, 2] current positions."""
    return np.array([h.xy_m[-1] for h in histories], dtype=np.float64).reshape(-1, 2)


_TIME_F32 = struct.Struct("<iIf")  # Duration (sec, nanosec), then a float32
_ZEROS_KIN = bytes(6 * 8) + _ZEROS36  # a zero twist/acceleration and its covariance


def _head(ros1: bool, cls: AgentClass) -> bytes:
    """existence_probability 1.0 and a one-entry classification, from a 4-aligned offset."""
    o = Out(ros1)
    o.f32(1.0)
    _classification(o, cls)
    return bytes(o.b[0 if ros1 else 4 :])


_HEADS = {(r, c): _head(r, c) for r in (False, True) for c in AgentClass}


def _mode_records(blocks: FloatArray, probs: FloatArray, orders: npt.NDArray[np.intp],
                  sec: int, nsec: int) -> tuple[bytes, int]:  # fmt: skip
    """The ``PredictedPath`` bytes of every agent's paths (most probable first), unpadded.

    Per path: the path length (u32), the F+1 poses, ``time_step`` and ``confidence``.
    Returns the bytes of all agents, agent after agent, and the length of one agent's.
    """
    n, k = orders.shape
    f1 = blocks.shape[2]
    dt = np.dtype([("n", "<u4"), ("poses", "<f8", (f1, 7)), ("sec", "<i4"), ("nsec", "<u4"),
                   ("p", "<f4")])  # fmt: skip
    rec = np.zeros((n, k), dtype=dt)
    rec["n"] = f1
    rows = np.arange(n)[:, None]
    rec["poses"] = blocks[rows, orders]
    rec["sec"], rec["nsec"] = sec, nsec
    rec["p"] = probs[rows, orders]
    return rec.tobytes(), k * dt.itemsize


def predictions_bytes(ros1: bool, t_ns: int, histories: Sequence[AgentHistory],
                      xy_map: FloatArray, probs: FloatArray, dt_s: float) -> bytes:  # fmt: skip
    """``PredictedObjects`` (see :func:`replay.encode.messages.predictions_msg`).

    The paths of all agents are laid out by one numpy record array: after the path
    count (4-aligned) only the first path's poses may need 4 bytes of CDR padding, the
    path records after it (16 + 56 (F+1) bytes) keep the poses 8-aligned.
    """
    o = Out(ros1)
    o.header(t_ns, "map")
    o.u32(len(histories))
    step_ns = round(dt_s * 1e9)
    sec, nsec = int(step_ns // 1_000_000_000), int(step_ns % 1_000_000_000)
    f1 = xy_map.shape[2] + 1
    b = o.b
    starts = _starts(histories)  # [N, 2]
    blocks = _path_blocks(starts, xy_map) if len(histories) else np.zeros((0, 0, f1, 7))
    orders = np.argsort(-probs, axis=1)[:, :10] if len(histories) else np.zeros((0, 0), np.intp)
    paths, per_agent = _mode_records(blocks, probs, orders, sec, nsec)
    k = orders.shape[1]
    for i, h in enumerate(histories):
        b += uuid_bytes(h.track_id)  # 16 bytes: the offset stays 4-aligned
        b += _HEADS[ros1, AgentClass(h.agent_class)]
        x, y = starts[i].tolist()
        pose = _pose_raw(x, y, 0.0, float(h.yaw_rad[-1]))
        o.f64s(pose + _ZEROS36 + _ZEROS_KIN + _ZEROS_KIN)  # pose, initial twist, acceleration
        o.u32(k)
        mine = paths[i * per_agent:(i + 1) * per_agent]
        if k and not ros1 and (len(b) - 4) % 8 == 0:  # poses after the first u32: pad to 8
            b += mine[:4]
            b += bytes(4)
            b += mine[4:]
        else:
            b += mine
        _shape(o, h.size_m)
    return o.bytes()


def _class_metrics(o: Out, s: ClassScore) -> None:
    nan = float("nan")
    o.u8(s.agent_class)
    o.u32(s.scored)
    o.f32(s.min_ade_m if s.scored else nan)
    o.f32(s.min_fde_m if s.scored else nan)
    o.f32(s.miss_rate if s.scored else nan)


def metrics_bytes(ros1: bool, t_ns: int, horizon_ns: int, num_modes: int, miss_threshold_m: float,
                  predicted: int, overall: ClassScore, per_class: Sequence[ClassScore],
                  agents: Sequence[AgentScore]) -> bytes:  # fmt: skip
    """``PredictionMetrics`` (see :func:`replay.encode.messages.metrics_msg`)."""
    o = Out(ros1)
    o.header(t_ns, "map")
    o.time(horizon_ns)
    o.u8(num_modes)
    o.f32(miss_threshold_m)
    o.u32(predicted)
    _class_metrics(o, overall)
    o.u32(len(per_class))
    for s in per_class:
        _class_metrics(o, s)
    o.u32(len(agents))
    for a in agents:
        o.b += uuid_bytes(a.track_id)
        o.u32(a.track_id)
        o.u8(int(a.agent_class))
        o.f32(a.min_ade_m)
        o.f32(a.min_fde_m)
        o.u8(int(bool(a.miss)))
    return o.bytes()


def _marker_tail(ros1: bool) -> bytes:
    """The constant fields after a marker's colours (a 4-aligned offset; none wider)."""
    o = Out(ros1)
    if not ros1:
        o.string("")  # texture_resource
        o.header(0, "")  # texture: CompressedImage header
        o.string("")  # format
        o.u32(0)  # data
        o.u32(0)  # uv_coordinates
    o.string("")  # text
    o.string("")  # mesh_resource
    if not ros1:
        o.string("")  # mesh_file.filename
        o.u32(0)  # mesh_file.data
    o.u8(0)  # mesh_use_embedded_materials
    return bytes(o.b[0 if ros1 else 4 :])


_MARKER_TAIL = {r: _marker_tail(r) for r in (False, True)}


def markers_bytes(ros1: bool, t_ns: int, histories: Sequence[AgentHistory], xy_map: FloatArray,
                  probs: FloatArray, lifetime_ns: int) -> bytes:  # fmt: skip
    """``MarkerArray`` (see :func:`replay.encode.messages.markers_msg`)."""
    o = Out(ros1)
    m_count, f_count = xy_map.shape[1], xy_map.shape[2]
    per_mode = 2 * f_count
    o.u32(len(histories))
    fixed = _pose_raw(0.0, 0.0, 0.0, 0.0) + struct.pack("<3d", 0.15, 0.0, 0.0)
    white = struct.pack("<4f", 1.0, 1.0, 1.0, 1.0)
    # header + ns: from a 4-aligned offset, nothing wider than 4 bytes
    prefix = Out(ros1)
    prefix.header(t_ns, "map")
    prefix.string("silm/predictions")
    head = prefix.b[0 if ros1 else 4 :]
    life = struct.pack("<iI", int(lifetime_ns // 1_000_000_000), int(lifetime_ns % 1_000_000_000))
    tail = _MARKER_TAIL[ros1]
    n_cols = m_count * per_mode
    starts = _starts(histories)
    # vertex colour by mode confidence, as messages._colour: [N, M, 4] rgba
    c = np.minimum(np.maximum(probs, 0.0), 1.0)  # [N, M]
    rgba = np.stack([c, 0.2 + 0.3 * (1 - np.abs(2 * c - 1)), 1.0 - c, 0.3 + 0.7 * c], axis=-1)
    cols = np.repeat(rgba.astype("<f4"), per_mode, axis=1)  # [N, M * 2F, 4]
    verts = _marker_vertices(starts, xy_map)  # [N, M * F * 2, 3]
    for i, h in enumerate(histories):
        o.align(4)
        o.b += head
        o.i32(int(h.track_id))
        o.b += struct.pack("<ii", 5, 0)  # LINE_LIST, ADD (4-aligned after the i32)
        o.f64s(fixed)  # pose, scale
        o.b += white  # colour (aligned: after float64s)
        o.b += life  # lifetime (aligned: after float32s)
        o.u8(0)  # frame_locked
        o.u32(verts.shape[1])
        o.f64s(verts[i].tobytes())
        o.u32(n_cols)
        o.b += cols[i].tobytes()
        o.b += tail  # after float32s: 4-aligned
    return o.bytes()
