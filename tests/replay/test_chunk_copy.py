"""Chunk-copied output: input chunks byte for byte, /silm/ chunks overlapping them, readers.

A multi-chunk input (small chunks) is replayed twice, copying its chunks and
record by record; both outputs must carry the same messages, and the copied
one must hold every input chunk (and its message indexes) unchanged and be read
in log-time order by the mcap reader, rosbags and Rerun.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import replaylogs as rl
from mcap.reader import SeekingReader, make_reader
from mcap.records import ChunkIndex
from mcap.writer import Writer

from replay.pipeline.config import RunConfig
from replay.pipeline.run import run
from replay.pipeline.summary import RunSummary
from replay.sources import open_log
from replay.sources.mcap_chunks import chunk_copy_problem
from tracking.types import AgentClass

CLASS_MAP = {1: AgentClass.VEHICLE, 2: AgentClass.PEDESTRIAN, 3: AgentClass.CYCLIST}
SILM = ("/silm/tracks", "/silm/predictions", "/silm/metrics", "/silm/markers")
SPEC = rl.LogSpec(duration_s=12.0, agents=4)


def _all(path: Path) -> list[tuple[str, int, int, int, bytes]]:
    with path.open("rb") as f:
        return [
            (c.topic, m.log_time, m.publish_time, m.sequence, m.data)
            for _, c, m in make_reader(f).iter_messages(log_time_order=True)
        ]


def _chunk_indexes(path: Path) -> list[ChunkIndex]:
    with path.open("rb") as f:
        summary = SeekingReader(f).get_summary()
    assert summary is not None
    return list(summary.chunk_indexes)


@pytest.fixture(scope="module")
def pair(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    d = tmp_path_factory.mktemp("chunkcopy")
    log = rl.write_mcap(d / "log.mcap", SPEC, chunk_size=16 * 1024)
    out: dict[str, Any] = {"log": log}
    for copy in (True, False):
        path = d / f"out_{copy}.mcap"
        cfg = RunConfig(inputs=(log,), output=path, model="cv", chunk_copy=copy)
        out["copied" if copy else "records"] = (path, run(cfg))
    return out


def test_input_chunks_copied_byte_for_byte(pair: dict[str, Any]) -> None:
    log, (out, _) = pair["log"], pair["copied"]
    ins, outs = _chunk_indexes(log), _chunk_indexes(out)
    assert len(ins) >= 8
    data_in, data_out = log.read_bytes(), out.read_bytes()
    copied = 0
    for ci in ins:
        blob = data_in[
            ci.chunk_start_offset : ci.chunk_start_offset
            + ci.chunk_length
            + ci.message_index_length
        ]
        match = [
            co
            for co in outs
            if co.chunk_start_offset < len(data_out)
            and data_out[co.chunk_start_offset : co.chunk_start_offset + len(blob)] == blob
        ]
        assert len(match) == 1
        co = match[0]
        shift = co.chunk_start_offset - ci.chunk_start_offset
        assert co.message_index_offsets == {
            k: v + shift for k, v in ci.message_index_offsets.items()
        }
        copied += 1
    assert copied == len(ins)
    silm_chunks = len(outs) - len(ins)
    assert silm_chunks > 0
    # /silm/ chunks overlap input chunks in log time: the readers must merge them
    spans = [(c.message_start_time, c.message_end_time) for c in ins]
    extra = [c for c in outs if (c.message_start_time, c.message_end_time) not in spans]
    assert any(a < e.message_end_time and e.message_start_time < b for e in extra for a, b in spans)


def test_same_messages_as_record_by_record(pair: dict[str, Any]) -> None:
    (copied, s1), (records, s0) = pair["copied"], pair["records"]
    a, b = _all(copied), _all(records)
    assert [r[1] for r in a] == sorted(r[1] for r in a)
    assert sorted(a) == sorted(b)
    assert [r for r in a if r[0] in SILM] == [r for r in b if r[0] in SILM]
    original = _all(pair["log"])
    assert sorted(r for r in a if r[0] not in SILM) == sorted(original)
    assert s1.messages_out == s0.messages_out == len(a)
    assert s1.metrics == s0.metrics and s1.scenes == s0.scenes > 10


def test_summary_statistics_metadata_attachments(pair: dict[str, Any]) -> None:
    out, summary = pair["copied"]
    with out.open("rb") as f:
        reader = SeekingReader(f)
        s = reader.get_summary()
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        att = [(a.name, a.data) for a in reader.iter_attachments()]
    assert s is not None and s.statistics is not None
    st = s.statistics
    assert st.message_count == summary.messages_out
    assert st.chunk_count == len(s.chunk_indexes)
    assert st.channel_count == len(s.channels) and st.schema_count == len(s.schemas)
    counts = dict(st.channel_message_counts)
    by_topic = {s.channels[cid].topic: n for cid, n in counts.items()}
    assert all(by_topic[t] == summary.scenes for t in SILM)
    with pair["log"].open("rb") as f:
        s_in = SeekingReader(f).get_summary()
    assert s_in is not None
    for cid, ch in s_in.channels.items():  # input ids and schemas kept
        assert s.channels[cid] == ch and s.schemas[ch.schema_id] == s_in.schemas[ch.schema_id]
    assert min(c.id for c in s.channels.values() if c.topic in SILM) > max(s_in.channels)
    assert meta["recorder"] == {"vehicle": "test-car", "note": "synthetic"}
    assert "silm_replay_run" in meta and st.metadata_count == 2
    assert att == [("calibration.yaml", b"lidar: {x: 1.0}\n")] and st.attachment_count == 1


def test_mcap_ros2_decoders_read_the_silm_channels(pair: dict[str, Any]) -> None:
    from mcap_ros2.decoder import DecoderFactory

    out, summary = pair["copied"]
    with out.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        n = {t: 0 for t in SILM}
        last = -1
        for _, ch, m, msg in reader.iter_decoded_messages(log_time_order=True):
            assert m.log_time >= last
            last = m.log_time
            if ch.topic in n:
                n[ch.topic] += 1
            if ch.topic == "/silm/metrics":
                assert msg.num_modes == 6
    assert n == {t: summary.scenes for t in SILM}


def test_rosbags_reads_everything_in_log_time_order(pair: dict[str, Any]) -> None:
    from rosbags.highlevel import AnyReader

    from replay.msgs import ros2_typestore

    out, summary = pair["copied"]
    with AnyReader([out], default_typestore=ros2_typestore()) as reader:
        times, silm = [], 0
        for conn, t, raw in reader.messages():
            times.append(t)
            if conn.topic in SILM:
                reader.deserialize(raw, conn.msgtype)
                silm += 1
    assert times == sorted(times) and len(times) == summary.messages_out
    assert silm == 4 * summary.scenes


@pytest.mark.skipif(not rl.HAVE_RERUN_CLI, reason="rerun CLI not installed")
def test_rerun_reads_the_chunk_copied_output(pair: dict[str, Any], tmp_path: Path) -> None:
    out, summary = pair["copied"]
    rows: dict[str, int] = {}
    for chunk in rl.rerun_chunks(out, tmp_path):
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.to_record_batch().num_rows
    assert {t: rows.get(t, 0) for t in SILM} == {t: summary.scenes for t in SILM}
    assert rows.get(rl.DET, 0) == 120 and rows.get(rl.GT, 0) == 120


def _ci(start: int, end: int, offset: int, compression: str = "zstd") -> ChunkIndex:
    return ChunkIndex(
        message_start_time=start,
        message_end_time=end,
        chunk_start_offset=offset,
        chunk_length=100,
        message_index_offsets={1: offset + 100},
        message_index_length=40,
        compression=compression,
        compressed_size=60,
        uncompressed_size=90,
    )


def test_layouts_that_cannot_be_copied() -> None:
    ok = [_ci(0, 10, 8), _ci(10, 20, 300)]
    assert chunk_copy_problem(ok, 5) is None
    assert chunk_copy_problem([], 5) == "no chunk index"
    assert "overlap" in str(chunk_copy_problem([_ci(0, 10, 8), _ci(5, 20, 300)], 5))
    assert "compression" in str(chunk_copy_problem([_ci(0, 10, 8, "bz2")], 5))
    far = _ci(0, 10, 8)
    far.message_index_offsets = {1: 1000}
    assert "message indexes" in str(chunk_copy_problem([far], 5))
    bare = _ci(0, 10, 8)
    bare.message_index_offsets, bare.message_index_length = {}, 0
    assert "without message indexes" in str(chunk_copy_problem([bare], 5))
    assert "room" in str(chunk_copy_problem(ok, 0xFFFF))


def _overlapping_chunks_log(path: Path) -> Path:
    """Chunks of 2 s, written so that each one's first half lands in the previous chunk."""
    msgs = list(rl.messages(SPEC))
    blocks: dict[int, list[Any]] = {}
    for m in msgs:
        blocks.setdefault((m[2] - rl.T0_NS) // 2_000_000_000, []).append(m)
    from replay.msgs import msgdef_text, ros2_typestore

    store = ros2_typestore()
    with path.open("wb") as f:
        w = Writer(f, chunk_size=1 << 30)
        w.start(profile="ros2", library="test")
        chans: dict[str, int] = {}
        for k in sorted(blocks):
            for topic, typ, t_ns, msg in sorted(blocks[k], key=lambda m: -m[2]):  # newest first
                if topic not in chans:
                    sid = w.register_schema(typ, "ros2msg", msgdef_text(typ, 2).encode())
                    chans[topic] = w.register_channel(topic, "cdr", sid)
                w.add_message(chans[topic], t_ns, bytes(store.serialize_cdr(msg, typ)), t_ns)
                if t_ns == blocks[k][0][2] + 1_000_000_000:  # mid-block: close the chunk
                    w.flush()
        w.finish()
    return path


def test_overlapping_or_truncated_inputs_go_record_by_record(tmp_path: Path) -> None:
    log = _overlapping_chunks_log(tmp_path / "overlap.mcap")
    src = open_log(log)
    problem = src.chunk_copy_problem()  # type: ignore[attr-defined]
    src.close()
    assert problem is not None and "overlap" in problem
    got: dict[bool, RunSummary] = {}
    for copy in (True, False):
        got[copy] = run(
            RunConfig(
                inputs=(log,),
                output=tmp_path / f"o{copy}.mcap",
                model="cv",
                hash_input=False,
                chunk_copy=copy,
            )
        )
    assert _all(tmp_path / "oTrue.mcap") == _all(tmp_path / "oFalse.mcap")
    assert got[True].scenes > 10
    full = rl.write_mcap(tmp_path / "full.mcap", SPEC, chunk_size=16 * 1024)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[: full.stat().st_size * 2 // 3])
    s = run(
        RunConfig(inputs=(cut,), output=tmp_path / "cut.out.mcap", model="cv", hash_input=False)
    )
    assert s.warnings and "truncated" in s.warnings[0]
    assert s.messages_in > 0 and s.scenes > 0


@pytest.mark.parametrize("ros1, compression", [(True, "zstd"), (False, "lz4"), (False, "")])
def test_other_profiles_and_compressions_copy_too(
    tmp_path: Path, ros1: bool, compression: str
) -> None:
    from mcap.writer import CompressionType

    log = tmp_path / "in.mcap"
    rl.write_mcap(log, rl.LogSpec(duration_s=8.0, agents=3), ros1=ros1, chunk_size=8 * 1024)
    if compression != "zstd":  # rewrite the same records with another chunk compression
        comp = CompressionType.LZ4 if compression == "lz4" else CompressionType.NONE
        other = tmp_path / "in2.mcap"
        with log.open("rb") as f, other.open("wb") as g:
            w = Writer(g, chunk_size=8 * 1024, compression=comp)
            w.start(profile="ros2", library="test")
            ids: dict[int, int] = {}
            for schema, ch, m in make_reader(f).iter_messages(log_time_order=True):
                if ch.id not in ids:
                    assert schema is not None
                    sid = w.register_schema(schema.name, schema.encoding, schema.data)
                    ids[ch.id] = w.register_channel(ch.topic, ch.message_encoding, sid)
                w.add_message(ids[ch.id], m.log_time, m.data, m.publish_time)
            w.finish()
        log = other
    assert all(c.compression == compression for c in _chunk_indexes(log))
    cmap = CLASS_MAP if ros1 else {}
    outs = {}
    for copy in (True, False):
        out = tmp_path / f"o{copy}.mcap"
        s = run(
            RunConfig(
                inputs=(log,),
                output=out,
                model="cv",
                hash_input=False,
                chunk_copy=copy,
                class_map=cmap,
            )
        )
        outs[copy] = (s, _all(out))
    assert outs[True][1] == outs[False][1] and outs[True][0].scenes > 5
    ins = _chunk_indexes(log)
    data_in, data_out = log.read_bytes(), (tmp_path / "oTrue.mcap").read_bytes()
    for ci in ins:  # every input chunk is in the output unchanged
        assert data_in[ci.chunk_start_offset : ci.chunk_start_offset + ci.chunk_length] in data_out


def test_a_write_error_in_the_writer_thread_fails_the_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from replay.sinks import mcap_out
    from replay.sinks.mcap_out import OutputWriteError

    log = rl.write_mcap(
        tmp_path / "w.mcap", rl.LogSpec(duration_s=6.0, agents=2), chunk_size=8 * 1024
    )
    calls = {"n": 0}
    real = mcap_out.TempOutput.write

    def failing(self: Any, data: bytes) -> None:
        calls["n"] += 1
        if calls["n"] > 3:
            raise OSError(28, "No space left on device")
        real(self, data)

    monkeypatch.setattr(mcap_out.TempOutput, "write", failing)
    out = tmp_path / "w.out.mcap"
    with pytest.raises(OutputWriteError, match="No space left"):
        run(RunConfig(inputs=(log,), output=out, model="cv", hash_input=False))
    assert not out.exists() and not list(tmp_path.glob(".*.tmp"))
