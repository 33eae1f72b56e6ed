"""Direct serialisers of the four ``/silm/`` messages (CDR little-endian or ROS 1), no objects.

Building rosbags message objects for every pose and serialising them costs
tens of milliseconds per prediction time; these functions write the same
bytes straight from numpy arrays: the objects of a message are the records of
one structured array (:mod:`replay.encode.records`), filled a column at a time
(:mod:`replay.encode.columns`). The field layouts are those of
:mod:`replay.msgs` (ROS 2 Humble / ROS 1 Noetic bases);
``tests/replay/test_encode.py`` checks the bytes equal rosbags' serialisation
of the objects :mod:`replay.encode.messages` builds, for both ROS versions.

CDR: a 4-byte encapsulation header (``00 01 00 00``), then each primitive
aligned to its size relative to the end of that header; strings are
length-prefixed with a NUL. ROS 1: no header, no alignment, no NUL, and
``Header`` has a leading ``seq`` (the buffer :class:`replay.encode.cdr_buffer.Out`).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping, Sequence

import numpy as np
import numpy.typing as npt

from replay.encode.cdr_buffer import Out, message_offset
from replay.encode.columns import pairs, path_records, starts, uuids
from replay.encode.messages import uuid_bytes
from replay.encode.records import Field, Records
from replay.encode.score_values import AgentScore, ClassScore
from tracking.types import AgentHistory, label_or_default

FloatArray = npt.NDArray[np.float64]
_I32 = struct.Struct("<i")


def _pose_raw(x: float, y: float, z: float, yaw: float) -> bytes:
    return struct.pack("<7d", x, y, z, 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


# The per-object fields (see records.Field) of TrackedObject and PredictedObject. Fields left
# out of the filling below stay zero.
_HEAD_FIELDS: tuple[Field, ...] = (
    ("uuid", "u1", (16,), 0),
    ("existence", "<f4", (), 0),  # existence_probability (the track's, else 1.0)
    ("n_classes", "<u4", (), 0),  # a one-entry classification: label, probability 1.0
    ("label", "u1", (), 0),
    ("class_p", "<f4", (), 0),
)
_SHAPE_FIELDS: tuple[Field, ...] = (
    ("shape_type", "u1", (), 0),  # BOUNDING_BOX
    ("footprint", "<u4", (), 0),  # no points
    ("dims", "<f8", (3,), 0),  # length, width, height (m)
)
_TRACK_FIELDS: tuple[Field, ...] = (
    *_HEAD_FIELDS,
    ("pose", "<f8", (43,), 0),  # x y z qx qy qz qw, covariance (zero)
    ("kin", "<f8", (84,), 0),  # twist (object frame), covariance; acceleration, covariance
    ("orientation", "u1", (), 0),  # orientation_availability
    ("stationary", "u1", (), 0),
    *_SHAPE_FIELDS,
)


def _fill_object(
    rec: npt.NDArray[np.void], hs: Sequence[AgentHistory], existence: Mapping[int, float] | None
) -> FloatArray:
    """The fields the two objects share (uuid, existence, classification, shape); returns
    [N] yaw_rad."""
    rec["uuid"] = uuids([h.track_id for h in hs])
    rec["existence"] = 1.0 if existence is None else [existence.get(h.track_id, 1.0) for h in hs]
    rec["n_classes"], rec["class_p"] = 1, 1.0
    rec["label"] = [label_or_default(h.label, h.agent_class) for h in hs]
    rec["dims"] = [h.size_m for h in hs]
    return np.array([h.yaw_rad[-1] for h in hs], dtype=np.float64)


def _fill_pose(pose: FloatArray, xy: FloatArray, yaw: FloatArray) -> None:
    """[N, >=7] poses (x y 0, the yaw as a quaternion about z) as ``_pose_raw`` packs them."""
    half = (yaw / 2.0).tolist()
    pose[:, :2] = xy
    pose[:, 5] = list(map(math.sin, half))  # math, not numpy: the same bits as _pose_raw
    pose[:, 6] = list(map(math.cos, half))


def tracks_bytes(
    ros1: bool,
    t_ns: int,
    histories: Sequence[AgentHistory],
    *,
    frame: str = "map",
    existence: Mapping[int, float] | None = None,
) -> bytes:
    """``TrackedObjects`` (see :func:`replay.encode.messages.tracks_msg`).

    The objects are the records of one numpy array (see :mod:`replay.encode.records`).
    """
    o = Out(ros1)
    o.header(t_ns, frame)
    live = [h for h in histories if h.valid[-1]]
    o.u32(len(live))
    if not live:
        return o.bytes()
    out = Records(_TRACK_FIELDS, len(live), ros1, message_offset(o.b, ros1))
    rec = out.rec
    yaw = _fill_object(rec, live, existence)
    _fill_pose(rec["pose"], starts(live), yaw)
    rec["orientation"] = 2  # AVAILABLE
    yaws = yaw.tolist()
    c = np.array(list(map(math.cos, yaws)))
    s = np.array(list(map(math.sin, yaws)))
    vel = np.array([h.vel_mps[-1] for h in live], dtype=np.float64).reshape(-1, 2)  # [N, 2] map
    kin = rec["kin"]
    kin[:, 0] = c * vel[:, 0] + s * vel[:, 1]  # map -> object frame
    kin[:, 1] = -s * vel[:, 0] + c * vel[:, 1]
    return b"".join([o.b, *out.parts()])


def _predicted_fields(k: int, f1: int) -> tuple[Field, ...]:
    """PredictedObject with K paths of F+1 poses.

    After the path count only the first path's poses may need CDR padding; the
    path records after them (16 + 56 (F+1) bytes) keep the poses 8-aligned, so
    the paths after the first length are one byte blob aligned as its poses.
    """
    paths: tuple[Field, ...] = (
        (("n0", "<u4", (), 0), ("paths", "u1", (k * (16 + 56 * f1) - 4,), 8)) if k else ()
    )
    return (
        *_HEAD_FIELDS,
        ("kin", "<f8", (127,), 0),  # pose, covariance; initial twist, acceleration (zero)
        ("k", "<u4", (), 0),
        *paths,
        *_SHAPE_FIELDS,
    )


def predictions_bytes(
    ros1: bool,
    t_ns: int,
    histories: Sequence[AgentHistory],
    xy_map: FloatArray,
    probs: FloatArray,
    dt_s: float,
    *,
    frame: str = "map",
    existence: Mapping[int, float] | None = None,
) -> bytes:
    """``PredictedObjects`` (see :func:`replay.encode.messages.predictions_msg`).

    The objects are the records of one numpy array (see :mod:`replay.encode.records`),
    their paths laid out by another.
    """
    o = Out(ros1)
    o.header(t_ns, frame)
    n = len(histories)
    o.u32(n)
    if not n:
        return o.bytes()
    step_ns = round(dt_s * 1e9)
    sec, nsec = int(step_ns // 1_000_000_000), int(step_ns % 1_000_000_000)
    f1 = xy_map.shape[2] + 1
    xy0 = starts(histories)  # [N, 2]
    orders = np.argsort(-probs, axis=1)[:, :10]  # [N, K]
    k = orders.shape[1]
    out = Records(_predicted_fields(k, f1), n, ros1, message_offset(o.b, ros1))
    rec = out.rec
    yaw = _fill_object(rec, histories, existence)
    _fill_pose(rec["kin"], xy0, yaw)
    rec["k"] = k
    if k:
        paths = path_records(xy0, xy_map, probs, orders, sec, nsec)
        rec["n0"] = f1
        rec["paths"] = paths[:, 4:]
    return b"".join([o.b, *out.parts()])


def _class_metrics(o: Out, s: ClassScore) -> None:
    nan = float("nan")
    o.u8(s.agent_class)
    o.u32(s.scored)
    o.f32(s.min_ade_m if s.scored else nan)
    o.f32(s.min_fde_m if s.scored else nan)
    o.f32(s.miss_rate if s.scored else nan)


def metrics_bytes(
    ros1: bool,
    t_ns: int,
    horizon_ns: int,
    num_modes: int,
    miss_threshold_m: float,
    predicted: int,
    overall: ClassScore,
    per_class: Sequence[ClassScore],
    agents: Sequence[AgentScore],
    moving: tuple[ClassScore, Sequence[ClassScore]],
    *,
    frame: str = "map",
) -> bytes:
    """``PredictionMetrics`` (see :func:`replay.encode.messages.metrics_msg`)."""
    o = Out(ros1)
    o.header(t_ns, frame)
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
        o.u8(int(bool(a.moving)))
    _class_metrics(o, moving[0])
    o.u32(len(moving[1]))
    for s in moving[1]:
        _class_metrics(o, s)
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


# A LINE_LIST segment: two points (x y z); each x y pair is one 16-byte unit to copy
_SEGMENT = np.dtype([("a", "V16"), ("az", "<f8"), ("b", "V16"), ("bz", "<f8")])
_Z_SEGMENT = np.frombuffer(struct.pack("<6d", 0.0, 0.0, 0.2, 0.0, 0.0, 0.2), "V48")  # [1], z 0.2


def _marker_fields(head: int, m_count: int, f_count: int, tail: int) -> tuple[Field, ...]:
    """Marker (LINE_LIST) with M paths of F segments, ``head`` and ``tail`` bytes of constants."""
    return (
        ("head", "u1", (head,), 4),  # header, ns: nothing wider than 4 bytes
        ("id", "<i4", (), 0),
        ("type", "<i4", (), 0),
        ("action", "<i4", (), 0),  # ADD
        ("fixed", "<f8", (10,), 0),  # pose (identity), scale
        ("colour", "<f4", (4,), 0),
        ("life_s", "<i4", (), 0),
        ("life_ns", "<u4", (), 0),
        ("locked", "u1", (), 0),  # frame_locked
        ("n_points", "<u4", (), 0),
        ("points", "V48", (m_count, f_count), 8),  # _SEGMENTs
        ("n_colours", "<u4", (), 0),
        ("colours", "V16", (m_count, 2 * f_count), 4),  # float32 rgba of each vertex
        ("tail", "u1", (tail,), 4),
    )


_MARKER_FIXED = np.frombuffer(
    _pose_raw(0.0, 0.0, 0.0, 0.0) + struct.pack("<3d", 0.15, 0.0, 0.0), "<f8"
)


def _marker_ids(histories: Sequence[AgentHistory]) -> list[int]:
    ids = [int(h.track_id) for h in histories]
    for i in (min(ids), max(ids)):
        _I32.pack(i)  # out of int32: struct.error, as one field at a time
    return ids


def markers_bytes(
    ros1: bool,
    t_ns: int,
    histories: Sequence[AgentHistory],
    xy_map: FloatArray,
    probs: FloatArray,
    lifetime_ns: int,
    *,
    frame: str = "map",
) -> bytes:
    """``MarkerArray`` (see :func:`replay.encode.messages.markers_msg`).

    The markers are the records of one numpy array (see :mod:`replay.encode.records`).
    """
    o = Out(ros1)
    n, m_count, f_count = len(histories), xy_map.shape[1], xy_map.shape[2]
    o.u32(n)
    if not n:
        return o.bytes()
    # header + ns: from a 4-aligned offset, nothing wider than 4 bytes
    prefix = Out(ros1)
    prefix.header(t_ns, frame)
    prefix.string("silm/predictions")
    head = prefix.b[0 if ros1 else 4 :]
    tail = _MARKER_TAIL[ros1]
    fields = _marker_fields(len(head), m_count, f_count, len(tail))
    out = Records(fields, n, ros1, message_offset(o.b, ros1))
    rec = out.rec
    rec["head"] = np.frombuffer(head, np.uint8)
    rec["id"] = _marker_ids(histories)
    rec["type"], rec["fixed"], rec["colour"] = 5, _MARKER_FIXED, 1.0  # LINE_LIST, white
    rec["life_s"] = int(lifetime_ns // 1_000_000_000)
    rec["life_ns"] = int(lifetime_ns % 1_000_000_000)
    rec["n_points"] = rec["n_colours"] = m_count * f_count * 2
    # segment f of a path: from its point f to f + 1 (point 0: the start); [N, M, F] V16 x y
    rec["points"] = _Z_SEGMENT
    pts = rec["points"].view(_SEGMENT)  # [N, M, F]
    xy = pairs(xy_map)  # [N, M, F]
    pts["a"][:, :, :1] = pairs(starts(histories))[:, None, None]
    pts["a"][:, :, 1:] = xy[:, :, :-1]
    pts["b"] = xy
    # vertex colour by mode confidence, as messages._colour: [N, M, 4] rgba
    c = np.minimum(np.maximum(probs, 0.0), 1.0)  # [N, M]
    rgba = np.empty((n, m_count, 4), "<f4")  # float64 -> float32 as astype
    rgba[..., 0] = c
    rgba[..., 1] = 0.2 + 0.3 * (1 - np.abs(2 * c - 1))
    rgba[..., 2] = 1.0 - c
    rgba[..., 3] = 0.3 + 0.7 * c
    rec["colours"] = rgba.view("V16")  # [N, M, 1]: one per vertex
    rec["tail"] = np.frombuffer(tail, np.uint8)
    return b"".join([o.b, *out.parts()])
