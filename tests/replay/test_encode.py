"""Encoders: the fast serialisers give rosbags' bytes; round trips through both decoders."""

from __future__ import annotations

import math
import struct
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from replay.encode import Encoder, cdr_writers
from replay.encode import messages as msgs
from replay.encode.records import Field, Records
from replay.pipeline.scores import AgentScore, aggregate
from tracking.types import AgentClass, AgentHistory

T_NS = 1_700_000_123_456_789_000
HORIZON = 3_000_000_000


def _histories(n: int = 5, t: int = 5) -> list[AgentHistory]:
    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        valid = np.ones(t, bool)
        valid[-1] = i != 3  # one track without a current step: not in /silm/tracks
        out.append(
            AgentHistory(
                track_id=10 + i,
                agent_class=AgentClass(i % 4),
                t_ns=T_NS,
                dt_s=0.5,
                xy_m=rng.normal(size=(t, 2)) * 10,
                vel_mps=rng.normal(size=(t, 2)),
                yaw_rad=rng.uniform(-3, 3, t),
                valid=valid,
                keypoints_xyz_m=np.zeros((t, 9, 3)),
                keypoints_conf=np.zeros((t, 9)),
                size_m=np.array([4.0, 1.9, 1.5]),
            )
        )
    return out


@pytest.fixture(scope="module")
def case() -> tuple:
    hs = _histories()
    rng = np.random.default_rng(1)
    xy = rng.normal(size=(len(hs), 6, 6, 2)) * 5
    pr = rng.dirichlet(np.ones(6), size=len(hs))
    scores = [
        AgentScore(h.track_id, None, h.agent_class, 0.5 + i, 1.5 + i, i % 2 == 0, i > 1)
        for i, h in enumerate(hs[:4])
    ]
    return hs, xy, pr, scores


@pytest.mark.parametrize("frame", ["map", "world"])
@pytest.mark.parametrize("ros_version", [2, 1])
def test_fast_bytes_equal_rosbags_serialisation(case: tuple, ros_version: int, frame: str) -> None:
    """Every /silm/ message, in the log's world frame (``map`` or another root)."""
    hs, xy, pr, scores = case
    enc = Encoder(ros_version)
    b, ros1, f = enc.builder, ros_version == 1, frame
    overall, per_class = aggregate(scores)
    moving = aggregate(scores, moving=True)
    ex = {hs[0].track_id: 0.25, hs[2].track_id: 0.999} if frame == "world" else None
    pairs = [
        (
            msgs.TRACKED,
            msgs.tracks_msg(b, T_NS, hs, frame=f, existence=ex),
            cdr_writers.tracks_bytes(ros1, T_NS, hs, frame=f, existence=ex),
        ),
        (
            msgs.PREDICTED,
            msgs.predictions_msg(b, T_NS, hs, xy, pr, 0.5, frame=f, existence=ex),
            cdr_writers.predictions_bytes(ros1, T_NS, hs, xy, pr, 0.5, frame=f, existence=ex),
        ),
        (
            msgs.METRICS,
            msgs.metrics_msg(
                b, T_NS, HORIZON, 6, 2.0, 5, overall, per_class, scores, moving, frame=f
            ),
            cdr_writers.metrics_bytes(
                ros1, T_NS, HORIZON, 6, 2.0, 5, overall, per_class, scores, moving, frame=f
            ),
        ),
        (
            msgs.MARKERS,
            msgs.markers_msg(b, T_NS, hs, xy, pr, 500_000_000, frame=f),
            cdr_writers.markers_bytes(ros1, T_NS, hs, xy, pr, 500_000_000, frame=f),
        ),
    ]
    for typename, obj, raw in pairs:
        assert enc.serialize(obj, typename) == raw, typename
        head = obj.markers[0].header if typename == msgs.MARKERS else obj.header
        assert head.frame_id == f, typename
        if ex is not None and typename in (msgs.TRACKED, msgs.PREDICTED):
            got = {bytes(o.object_id.uuid): o.existence_probability for o in obj.objects}
            assert got[msgs.uuid_bytes(hs[0].track_id)] == pytest.approx(0.25)


def test_round_trip_values(case: tuple) -> None:
    hs, xy, pr, scores = case
    enc = Encoder(2)
    raw = cdr_writers.predictions_bytes(False, T_NS, hs, xy, pr, 0.5)
    msg: Any = enc.store.deserialize_cdr(raw, msgs.PREDICTED)
    assert msg.header.stamp.sec == T_NS // 10**9 and msg.header.frame_id == "map"
    obj = msg.objects[2]
    assert bytes(obj.object_id.uuid) == msgs.uuid_bytes(12)
    best = int(np.argmax(pr[2]))
    path = obj.kinematics.predicted_paths[0]
    assert path.confidence == pytest.approx(pr[2, best], rel=1e-6)
    got = np.array([[p.position.x, p.position.y] for p in path.path])
    assert np.allclose(got[0], hs[2].xy_m[-1]) and np.allclose(got[1:], xy[2, best])
    overall, per_class = aggregate(scores)
    moving = aggregate(scores, moving=True)
    m: Any = enc.store.deserialize_cdr(
        cdr_writers.metrics_bytes(
            False, T_NS, 3_000_000_000, 6, 2.0, 5, overall, per_class, scores, moving
        ),
        msgs.METRICS,
    )
    # the UNKNOWN agent (the first) has its class row, and is left out of overall
    assert m.overall.scored == 3 and m.overall.min_ade_m == pytest.approx(2.5)
    assert [(c.agent_class, c.scored) for c in m.per_class if c.agent_class == 0] == [(0, 1)]
    assert [a.miss for a in m.agents] == [True, False, True, False]
    assert [a.moving for a in m.agents] == [False, False, True, True]
    assert m.overall_moving.scored == 2 and m.overall_moving.min_ade_m == pytest.approx(3.0)
    tracks: Any = enc.store.deserialize_cdr(cdr_writers.tracks_bytes(False, T_NS, hs), msgs.TRACKED)
    assert len(tracks.objects) == 4  # the track without a current step is left out


def test_schemas_for_both_profiles() -> None:
    for v, enc_name in ((2, "ros2msg"), (1, "ros1msg")):
        name, encoding, data = Encoder(v).schema(msgs.PREDICTED)
        assert encoding == enc_name
        assert name.endswith("PredictedObjects")
        assert b"MSG: autoware_perception_msgs/PredictedPath" in data
        assert b"[<=" not in data  # upstream's unbounded paths (and poses), as ROS 1 has them


@pytest.mark.parametrize("ros_version", [2, 1])
@pytest.mark.parametrize("n, modes, steps", [(1, 6, 6), (3, 3, 4), (7, 12, 5), (0, 6, 6)])
def test_predictions_bytes_equal_rosbags_for_other_shapes(
    ros_version: int, n: int, modes: int, steps: int
) -> None:
    """Paths laid out by one record array: every count of agents, modes (> 10 cut), steps."""
    hs = _histories(n=max(n, 1))[:n]
    rng = np.random.default_rng(n + modes)
    xy = rng.normal(size=(n, modes, steps, 2)) * 5
    pr = rng.dirichlet(np.ones(modes), size=n) if n else np.zeros((0, modes))
    enc = Encoder(ros_version)
    obj = msgs.predictions_msg(enc.builder, T_NS, hs, xy, pr, 0.5)
    assert enc.serialize(obj, msgs.PREDICTED) == cdr_writers.predictions_bytes(
        ros_version == 1, T_NS, hs, xy, pr, 0.5
    )


@pytest.mark.parametrize("ros_version", [2, 1])
@pytest.mark.parametrize("n", [0, 1, 2, 40])
def test_tracks_bytes_equal_rosbags_for_any_count(ros_version: int, n: int) -> None:
    """One object field by field, the rest from its template: every count, both versions."""
    hs = _histories(n=max(n, 1))[:n] if n < 5 else _histories(n=n)
    enc = Encoder(ros_version)
    obj = msgs.tracks_msg(enc.builder, T_NS, hs)
    assert enc.serialize(obj, msgs.TRACKED) == cdr_writers.tracks_bytes(ros_version == 1, T_NS, hs)


def _varied(ids: list[int], seed: int, t: int = 4) -> list[AgentHistory]:
    """Histories with the given track ids and varied classes, sizes, yaws, velocities."""
    rng = np.random.default_rng(seed)
    return [
        AgentHistory(
            track_id=tid,
            agent_class=AgentClass(int(rng.integers(4))),
            t_ns=T_NS,
            dt_s=0.1,
            xy_m=rng.normal(size=(t, 2)) * 50,
            vel_mps=rng.normal(size=(t, 2)) * 5,
            yaw_rad=rng.uniform(-7, 7, t),
            valid=rng.random(t) < 0.8,
            keypoints_xyz_m=np.zeros((t, 9, 3)),
            keypoints_conf=np.zeros((t, 9)),
            size_m=rng.uniform(0.3, 12, 3),
        )
        for tid in ids
    ]


# track ids: the uuid's u64 fast path, its edges, and past 2**64 (one uuid_bytes at a time)
ID_SETS = [[0], [7, 2**31, 2**63], [2**64 - 1, 5], [2**64, 3, 2**90 + 1], list(range(100, 141))]


@pytest.mark.parametrize("ros_version", [2, 1])
@pytest.mark.parametrize("ids", ID_SETS)
def test_tracks_and_predictions_equal_rosbags_for_any_track_id(
    ros_version: int, ids: list[int]
) -> None:
    hs = _varied(ids, seed=len(ids))
    rng = np.random.default_rng(len(ids))
    xy = rng.normal(size=(len(hs), 4, 3, 2)) * 5
    pr = rng.dirichlet(np.ones(4), size=len(hs))
    enc, ros1 = Encoder(ros_version), ros_version == 1
    obj = msgs.tracks_msg(enc.builder, T_NS, hs)
    assert enc.serialize(obj, msgs.TRACKED) == cdr_writers.tracks_bytes(ros1, T_NS, hs)
    obj = msgs.predictions_msg(enc.builder, T_NS, hs, xy, pr, 0.1)
    assert enc.serialize(obj, msgs.PREDICTED) == cdr_writers.predictions_bytes(
        ros1, T_NS, hs, xy, pr, 0.1
    )


@pytest.mark.parametrize("ros_version", [2, 1])
@pytest.mark.parametrize(
    "n, modes, steps", [(0, 6, 6), (1, 1, 1), (2, 3, 4), (7, 12, 5), (40, 6, 6), (3, 2, 0)]
)
def test_markers_bytes_equal_rosbags_for_other_shapes(
    ros_version: int, n: int, modes: int, steps: int
) -> None:
    """Every count of agents, modes and steps; confidences outside [0, 1] clipped the same."""
    hs = _varied(list(range(5, 5 + n)), seed=n)
    rng = np.random.default_rng(n + modes)
    xy = rng.normal(size=(n, modes, steps, 2)) * 5
    pr = rng.uniform(-0.5, 1.5, size=(n, modes))
    enc = Encoder(ros_version)
    obj = msgs.markers_msg(enc.builder, T_NS, hs, xy, pr, 123_456_789)
    assert enc.serialize(obj, msgs.MARKERS) == cdr_writers.markers_bytes(
        ros_version == 1, T_NS, hs, xy, pr, 123_456_789
    )


def test_out_of_range_values_raise_as_one_field_at_a_time() -> None:
    """Marker ids past int32: struct.error; a class that is no AgentClass: ValueError."""
    hs = _varied([1, 2**31], seed=0)
    xy, pr = np.zeros((2, 2, 2, 2)), np.full((2, 2), 0.5)
    with pytest.raises(struct.error):
        cdr_writers.markers_bytes(False, T_NS, hs, xy, pr, 0)
    bad = [replace(hs[0], agent_class=9, valid=np.ones(4, bool))]  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="AgentClass"):
        cdr_writers.tracks_bytes(False, T_NS, bad)
    with pytest.raises(ValueError, match="AgentClass"):
        cdr_writers.predictions_bytes(False, T_NS, bad, xy[:1], pr[:1], 0.1)


def _one_at_a_time(
    ros1: bool, prefix: int, fields: tuple[Field, ...], rows: list[list[np.ndarray]]
) -> bytes:
    """The records written field after field, each aligned as it comes (the old writers' way)."""
    o = cdr_writers.Out(ros1)
    o.b += bytes(prefix)
    for row in rows:
        for (_, fmt, _, align), value in zip(fields, row, strict=True):
            o.align(align or np.dtype(fmt).itemsize)
            o.b += value.tobytes()
    return o.bytes()


@pytest.mark.parametrize("seed", range(40))
def test_records_equal_a_field_at_a_time_writer(seed: int) -> None:
    """Random fields (scalars, arrays, blobs aligned wider, empty arrays), offsets and counts."""
    rng = np.random.default_rng(seed)
    fmts = ["u1", "<u4", "<i4", "<f4", "<f8"]
    fields: tuple[Field, ...] = tuple(
        (
            f"f{i}",
            fmt,
            () if rng.random() < 0.5 else (int(rng.integers(4)),),
            int(rng.choice([4, 8])) if fmt == "u1" and rng.random() < 0.3 else 0,
        )
        for i, fmt in enumerate(rng.choice(fmts, size=int(rng.integers(1, 9))))
    )
    n, prefix = int(rng.integers(5)), int(rng.integers(10))
    rows = [
        [
            rng.integers(0, 255, size=shape).astype(fmt)
            if np.dtype(fmt).kind in "ui"
            else rng.normal(size=shape).astype(fmt)
            for _, fmt, shape, _ in fields
        ]
        for _ in range(n)
    ]
    for ros1 in (False, True):
        o = cdr_writers.Out(ros1)
        o.b += bytes(prefix)
        out = Records(fields, n, ros1, len(o.b) - (0 if ros1 else 4))
        for j, (name, *_) in enumerate(fields):
            if n:
                out.rec[name] = np.stack([row[j] for row in rows])
        assert b"".join([o.b, *out.parts()]) == _one_at_a_time(ros1, prefix, fields, rows)


@pytest.mark.parametrize("ros_version", [2, 1])
def test_metrics_beyond_float32_are_inf_not_a_traceback(case: tuple, ros_version: int) -> None:
    """bench/fuzz.py seed 19 case 5765 (a garbled ground-truth position): a minADE above
    float32's range made the direct writer raise OverflowError (a traceback); rosbags'
    serialisation casts it to inf, and so does the direct writer now."""
    scores = case[3]
    huge = [replace(s, min_ade_m=1e300, min_fde_m=-1e300) for s in scores]
    overall, per_class = aggregate(huge)
    moving = aggregate(huge, moving=True)
    raw = cdr_writers.metrics_bytes(
        ros_version == 1, T_NS, HORIZON, 6, 2.0, 5, overall, per_class, huge, moving
    )
    assert struct.pack("<f", math.inf) in raw and struct.pack("<f", -math.inf) in raw
