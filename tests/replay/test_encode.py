"""Encoders: the fast serialisers give rosbags' bytes; round trips through both decoders."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from replay.encode import Encoder, fast
from replay.encode import messages as msgs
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
        out.append(AgentHistory(
            track_id=10 + i, agent_class=AgentClass(i % 4), t_ns=T_NS, dt_s=0.5,
            xy_m=rng.normal(size=(t, 2)) * 10, vel_mps=rng.normal(size=(t, 2)),
            yaw_rad=rng.uniform(-3, 3, t), valid=valid, keypoints_xyz_m=np.zeros((t, 9, 3)),
            keypoints_conf=np.zeros((t, 9)), size_m=np.array([4.0, 1.9, 1.5]),
        ))  # fmt: skip
    return out


@pytest.fixture(scope="module")
def case() -> tuple:
    hs = _histories()
    rng = np.random.default_rng(1)
    xy = rng.normal(size=(len(hs), 6, 6, 2)) * 5
    pr = rng.dirichlet(np.ones(6), size=len(hs))
    scores = [AgentScore(h.track_id, None, h.agent_class, 0.5 + i, 1.5 + i, i % 2 == 0)
              for i, h in enumerate(hs[:4])]  # fmt: skip
    return hs, xy, pr, scores


@pytest.mark.parametrize("ros_version", [2, 1])
def test_fast_bytes_equal_rosbags_serialisation(case: tuple, ros_version: int) -> None:
    hs, xy, pr, scores = case
    enc = Encoder(ros_version)
    b, ros1 = enc.builder, ros_version == 1
    overall, per_class = aggregate(scores)
    pairs = [
        (msgs.TRACKED, msgs.tracks_msg(b, T_NS, hs), fast.tracks_bytes(ros1, T_NS, hs)),
        (msgs.PREDICTED, msgs.predictions_msg(b, T_NS, hs, xy, pr, 0.5),
         fast.predictions_bytes(ros1, T_NS, hs, xy, pr, 0.5)),
        (msgs.METRICS, msgs.metrics_msg(b, T_NS, HORIZON, 6, 2.0, 5, overall, per_class, scores),
         fast.metrics_bytes(ros1, T_NS, HORIZON, 6, 2.0, 5, overall, per_class, scores)),
        (msgs.MARKERS, msgs.markers_msg(b, T_NS, hs, xy, pr, 500_000_000),
         fast.markers_bytes(ros1, T_NS, hs, xy, pr, 500_000_000)),
    ]  # fmt: skip
    for typename, obj, raw in pairs:
        assert enc.serialize(obj, typename) == raw, typename


def test_round_trip_values(case: tuple) -> None:
    hs, xy, pr, scores = case
    enc = Encoder(2)
    raw = fast.predictions_bytes(False, T_NS, hs, xy, pr, 0.5)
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
    m: Any = enc.store.deserialize_cdr(
        fast.metrics_bytes(False, T_NS, 3_000_000_000, 6, 2.0, 5, overall, per_class, scores),
        msgs.METRICS,
    )
    assert m.overall.scored == 4 and m.overall.min_ade_m == pytest.approx(2.0)
    assert [a.miss for a in m.agents] == [True, False, True, False]
    tracks: Any = enc.store.deserialize_cdr(fast.tracks_bytes(False, T_NS, hs), msgs.TRACKED)
    assert len(tracks.objects) == 4  # the track without a current step is left out


def test_schemas_for_both_profiles() -> None:
    for v, enc_name in ((2, "ros2msg"), (1, "ros1msg")):
        name, encoding, data = Encoder(v).schema(msgs.PREDICTED)
        assert encoding == enc_name
        assert name.endswith("PredictedObjects")
        assert b"MSG: autoware_perception_msgs/PredictedPath" in data
        assert (b"[<=10]" in data) == (v == 2)


@pytest.mark.parametrize("ros_version", [2, 1])
@pytest.mark.parametrize("n, modes, steps", [(1, 6, 6), (3, 3, 4), (7, 12, 5), (0, 6, 6)])
def test_predictions_bytes_equal_rosbags_for_other_shapes(ros_version: int, n: int, modes: int,
                                                          steps: int) -> None:  # fmt: skip
    """Paths laid out by one record array: every count of agents, modes (> 10 cut), steps."""
    hs = _histories(n=max(n, 1))[:n]
    rng = np.random.default_rng(n + modes)
    xy = rng.normal(size=(n, modes, steps, 2)) * 5
    pr = rng.dirichlet(np.ones(modes), size=n) if n else np.zeros((0, modes))
    enc = Encoder(ros_version)
    obj = msgs.predictions_msg(enc.builder, T_NS, hs, xy, pr, 0.5)
    assert enc.serialize(obj, msgs.PREDICTED) == fast.predictions_bytes(
        ros_version == 1, T_NS, hs, xy, pr, 0.5)


@pytest.mark.parametrize("ros_version", [2, 1])
@pytest.mark.parametrize("n", [0, 1, 2, 40])
def test_tracks_bytes_equal_rosbags_for_any_count(ros_version: int, n: int) -> None:
    """One object field by field, the rest from its template: every count, both versions."""
    hs = _histories(n=max(n, 1))[:n] if n < 5 else _histories(n=n)
    enc = Encoder(ros_version)
    obj = msgs.tracks_msg(enc.builder, T_NS, hs)
    assert enc.serialize(obj, msgs.TRACKED) == fast.tracks_bytes(ros_version == 1, T_NS, hs)
