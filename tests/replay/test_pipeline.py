"""End to end through ``replay.pipeline.run`` on synthetic logs in all three formats.

Checks the output with the ``mcap`` library + ROS decoders, with rosbags and
with Rerun's MCAP reader: every original message byte-identical and in
log-time order, the ``/silm/`` channels decodable, the input unchanged.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import replaylogs as rl
from mcap.reader import make_reader

from replay.pipeline.config import RunConfig
from replay.pipeline.run import run
from replay.pipeline.summary import RunSummary
from tracking.types import AgentClass

CLASS_MAP = {1: AgentClass.VEHICLE, 2: AgentClass.PEDESTRIAN, 3: AgentClass.CYCLIST}
SPEC = rl.LogSpec(duration_s=12.0, agents=4)
SILM = ("/silm/tracks", "/silm/predictions", "/silm/metrics", "/silm/markers")


def _sha(path: Path) -> str:
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    h = hashlib.sha256()
    for f in files:
        h.update(f.read_bytes())
    return h.hexdigest()


def _records(path: Path) -> list[tuple[str, int, int, bytes]]:
    """Messages as the mcap reader merges them in log-time order (``/silm/`` chunks of a
    chunk-copied output overlap the input's in time, so file order is not log order)."""
    with path.open("rb") as f:
        return [
            (c.topic, m.log_time, m.publish_time, m.data)
            for _, c, m in make_reader(f).iter_messages(log_time_order=True)
        ]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, Path, RunSummary, str]]:
    d = tmp_path_factory.mktemp("pipeline")
    inputs = {
        "mcap": rl.write_mcap(d / "log.mcap", SPEC),
        "rosbag2": rl.write_rosbag2(d / "bag2", SPEC),
        "ros1": rl.write_ros1_bag(d / "ros1.bag", SPEC),
    }
    out = {}
    for kind, path in inputs.items():
        before = _sha(path)
        cfg = RunConfig(inputs=(path,), model="cv", class_map=CLASS_MAP if kind == "ros1" else {})
        summary = run(cfg)
        out[kind] = (path, cfg.output_path(), summary, before)
    return out


@pytest.mark.parametrize("kind", ["mcap", "rosbag2", "ros1"])
def test_output_beside_input_and_input_unchanged(runs: dict, kind: str) -> None:
    path, output, summary, before = runs[kind]
    assert output.name.endswith(".silm.mcap") and output.parent == path.parent and output.exists()
    assert _sha(path) == before == summary.input_sha256
    assert not list(path.parent.glob(".*.tmp"))  # temp file renamed


@pytest.mark.parametrize("kind", ["mcap", "rosbag2", "ros1"])
def test_every_original_message_byte_identical_in_log_time_order(runs: dict, kind: str) -> None:
    path, output, summary, _ = runs[kind]
    out = _records(output)
    times = [r[1] for r in out]
    assert times == sorted(times)
    copied = [r for r in out if not r[0].startswith("/silm/")]
    if kind == "mcap":
        original = _records(path)
    else:
        from replay.sources import open_log

        src = open_log(path)
        original = [
            (m.channel.topic, m.log_time_ns, m.publish_time_ns, m.data) for m in src.raw_messages()
        ]
        src.close()
    assert sorted(copied) == sorted(original)
    assert summary.messages_in == len(original)
    assert summary.messages_out == len(out)


@pytest.mark.parametrize("kind", ["mcap", "rosbag2", "ros1"])
def test_silm_channels_decode_with_mcap_decoders(runs: dict, kind: str) -> None:
    _, output, summary, _ = runs[kind]
    if kind == "ros1":
        from mcap_ros1.decoder import DecoderFactory as Ros1Factory

        factory: Any = Ros1Factory()
    else:
        from mcap_ros2.decoder import DecoderFactory as Ros2Factory

        factory = Ros2Factory()
    with output.open("rb") as f:
        reader = make_reader(f, decoder_factories=[factory])
        got: dict[str, list[Any]] = {t: [] for t in SILM}
        for _, ch, _, msg in reader.iter_decoded_messages(topics=list(SILM)):
            got[ch.topic].append(msg)
    assert all(len(v) == summary.scenes for v in got.values())
    assert summary.scenes >= 15
    preds = got["/silm/predictions"][5]
    metrics = got["/silm/metrics"][5]
    assert len(preds.objects) == metrics.predicted > 0
    obj = preds.objects[0]
    paths = obj.kinematics.predicted_paths
    assert len(paths) == 6 and len(paths[0].path) == 7  # current position + F = 6
    assert sum(p.confidence for p in paths) == pytest.approx(1.0, abs=1e-4)
    assert paths[0].confidence >= paths[-1].confidence
    step = paths[0].time_step  # ROS 2 Duration (nanosec) or genpy Duration (nsecs)
    assert getattr(step, "nanosec", getattr(step, "nsecs", None)) == 500_000_000
    start = obj.kinematics.initial_pose_with_covariance.pose.position
    assert (paths[0].path[0].position.x, paths[0].path[0].position.y) == (start.x, start.y)
    assert metrics.num_modes == 6 and metrics.miss_threshold_m == 2.0
    assert metrics.overall.agent_class == 255
    assert metrics.overall.scored == len(metrics.agents)
    markers = got["/silm/markers"][5].markers
    assert len(markers) == metrics.predicted
    assert len(markers[0].points) == len(markers[0].colors) == 6 * 6 * 2  # M modes x F segments


def test_cv_on_constant_velocity_agents_scores_near_zero(runs: dict) -> None:
    for kind in ("mcap", "rosbag2", "ros1"):
        s = runs[kind][2]
        assert s.agents_scored > 0.5 * s.agents_predicted
        assert s.metrics["overall"]["min_ade_m"] < 0.05
        assert s.metrics["overall"]["miss_rate"] == 0.0
        assert set(s.metrics["per_class"]) == {"vehicle", "pedestrian", "cyclist"}
        assert s.decode_failures == {}
    assert runs["mcap"][2].scoring.startswith("ground truth")
    assert runs["ros1"][2].scoring == "tracker smoothed future"
    assert runs["mcap"][2].batches < runs["mcap"][2].scenes  # batched forward passes


def test_metadata_attachments_and_run_record(runs: dict) -> None:
    path, output, summary, _ = runs["mcap"]
    with output.open("rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    with output.open("rb") as f:
        att = [a.name for a in make_reader(f).iter_attachments()]
    assert meta["recorder"] == {"vehicle": "test-car", "note": "synthetic"}
    assert att == ["calibration.yaml"]
    rec = meta["silm_replay_run"]
    assert rec["input_sha256"] == _sha(path)
    assert json.loads(rec["metrics"]) == json.loads(json.dumps(summary.metrics))
    assert json.loads(rec["model"])["name"] == "constant-velocity"
    assert "rosbags" in json.loads(rec["versions"])
    assert json.loads(rec["config"])["model"] == "cv"


def test_rosbags_reads_the_output(runs: dict) -> None:
    from rosbags.highlevel import AnyReader

    from replay.msgs import ros2_typestore

    _, output, summary, _ = runs["mcap"]
    with AnyReader([output], default_typestore=ros2_typestore()) as reader:
        conns = [c for c in reader.connections if c.topic in SILM]
        assert {c.topic for c in conns} == set(SILM)
        n = 0
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            n += 1
            if conn.topic == "/silm/metrics":
                assert msg.overall.scored >= 0  # type: ignore[attr-defined]
        assert n == 4 * summary.scenes


@pytest.mark.skipif(not rl.HAVE_RERUN_CLI, reason="rerun CLI not installed")
def test_rerun_mcap_reader_decodes_silm_channels(runs: dict, tmp_path: Path) -> None:
    _, output, summary, _ = runs["mcap"]
    rows: dict[str, int] = {}
    first: dict[str, Any] = {}
    for chunk in rl.rerun_chunks(output, tmp_path):
        if chunk.entity_path in SILM:
            batch = chunk.to_record_batch()
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + batch.num_rows
            col = next(n for n in batch.schema.names if n.endswith(":message"))
            first.setdefault(chunk.entity_path, batch.column(col)[0].as_py()[0])
    assert rows == {t: summary.scenes for t in SILM}
    assert first["/silm/metrics"]["num_modes"] == 6
    assert len(first["/silm/predictions"]["objects"]) > 0


def test_start_end_window_and_rate(tmp_path: Path) -> None:
    log = rl.write_mcap(tmp_path / "w.mcap", SPEC)
    s = run(
        RunConfig(
            inputs=(log,),
            output=tmp_path / "w1.mcap",
            model="cv",
            start_s=2.0,
            end_s=9.0,
            rate_hz=4.0,
            hash_input=False,
        )
    )
    out = _records(tmp_path / "w1.mcap")
    t0 = rl.T0_NS
    copied = [r for r in out if not r[0].startswith("/silm/")]
    assert all(t0 + 2e9 <= r[1] < t0 + 9e9 for r in copied)
    assert s.messages_in == len(copied) == 6 * 70  # 7 s at 10 Hz, 6 channels
    assert s.model["prediction_rate_hz"] == 4.0
    stamps = sorted({r[1] for r in out if r[0] == "/silm/metrics"})
    assert set(np.diff(stamps).tolist()) == {250_000_000}
    absolute = run(
        RunConfig(
            inputs=(log,),
            output=tmp_path / "w2.mcap",
            model="cv",
            start_s=rl.T0_NS / 1e9 + 2.0,
            end_s=rl.T0_NS / 1e9 + 9.0,
            hash_input=False,
        )
    )
    assert absolute.messages_in == s.messages_in


@pytest.mark.parametrize("chunk_copy", [False, True])
def test_memory_stays_flat_reorder_buffer_bounded(tmp_path: Path, chunk_copy: bool) -> None:
    peaks = []
    for dur in (12.0, 36.0):
        log = rl.write_mcap(
            tmp_path / f"m{dur}.mcap", rl.LogSpec(duration_s=dur, agents=3), chunk_size=16 * 1024
        )
        s = run(
            RunConfig(
                inputs=(log,),
                output=tmp_path / f"m{dur}.out.mcap",
                model="cv",
                max_wait_s=1.0,
                hash_input=False,
                chunk_copy=chunk_copy,
            )
        )
        peaks.append(s.peak_buffered)
    assert 0 < peaks[1] <= 1.1 * peaks[0]  # bounded by the lag, not by the log length


def test_silm_checkpoint_through_the_same_path(tmp_path: Path) -> None:
    import torch

    from silm.checkpoint import file_sha256, save_checkpoint
    from silm.config import SILMConfig
    from silm.model import SILM

    torch.manual_seed(0)
    ckpt = tmp_path / "tiny.pt"
    save_checkpoint(
        ckpt, SILM(SILMConfig(hidden_dim=16, si_dim=8, num_heads=2)), meta={"why": "test"}
    )
    log = rl.write_mcap(tmp_path / "s.mcap", rl.LogSpec(duration_s=8.0, agents=3))
    out = tmp_path / "s.out.mcap"
    s = run(RunConfig(inputs=(log,), output=out, checkpoint=ckpt, batch_size=4))
    assert s.model["name"] == "silm" and s.model["checkpoint_sha256"] == file_sha256(ckpt)
    assert s.scenes > 0 and s.batches >= s.scenes / 4
    assert np.isfinite(s.metrics["overall"]["min_ade_m"])
    with out.open("rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert meta["silm_replay_run"]["checkpoint_sha256"] == file_sha256(ckpt)


def test_ego_from_tf_only(tmp_path: Path) -> None:
    log = rl.write_mcap(tmp_path / "tf.mcap", rl.LogSpec(duration_s=8.0, agents=3))
    from replay.decode.roles import RoleOverrides

    s = run(
        RunConfig(
            inputs=(log,),
            output=tmp_path / "tf.out.mcap",
            model="cv",
            roles=RoleOverrides(ego="/tf"),
            hash_input=False,
        )
    )
    assert s.roles["ego"] == "/tf (tf2_msgs/msg/TFMessage)"
    assert s.agents_scored > 0 and s.metrics["overall"]["min_ade_m"] < 0.05
    assert s.tracker["no_pose_frames"] == 0


@pytest.mark.parametrize("chunk_copy", [False, True])
def test_buffer_flushes_through_stretches_without_role_messages(
    tmp_path: Path, chunk_copy: bool
) -> None:
    """Detections stop after 6 s; 30 s of /chatter follow: the buffer must not hold them all."""
    cut = rl.T0_NS + 6_000_000_000
    log = rl.write_mcap(
        tmp_path / "tail.mcap",
        rl.LogSpec(duration_s=36.0, agents=2),
        keep=lambda topic, t: topic == "/chatter" or t < cut,
    )
    s = run(
        RunConfig(
            inputs=(log,),
            output=tmp_path / "tail.out.mcap",
            model="cv",
            max_wait_s=1.0,
            hash_input=False,
            chunk_copy=chunk_copy,
        )
    )
    assert s.messages_out == s.messages_in + 4 * s.scenes
    head = rl.write_mcap(
        tmp_path / "head.mcap", rl.LogSpec(duration_s=36.0, agents=2), keep=lambda topic, t: t < cut
    )
    s0 = run(
        RunConfig(
            inputs=(head,),
            output=tmp_path / "head.out.mcap",
            model="cv",
            max_wait_s=1.0,
            hash_input=False,
            chunk_copy=chunk_copy,
        )
    )
    # the tail adds at most its lag window (~7.5 s x 10 Hz of /chatter), not all 300 messages
    assert s.peak_buffered <= s0.peak_buffered + 100 < s.messages_in - 150
    with (tmp_path / "tail.out.mcap").open("rb") as f:  # record by record: file order too
        reader = make_reader(f)
        times = [m.log_time for _, _, m in reader.iter_messages(log_time_order=chunk_copy)]
    assert times == sorted(times)
