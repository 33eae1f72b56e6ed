"""Log sources: MCAP (indexed, truncated, split), rosbag2, ROS 1 — one interface."""

from __future__ import annotations

from pathlib import Path

import pytest
import replaylogs as rl
from mcap.writer import Writer

from replay.sources import (
    CorruptLogError,
    LogOpenError,
    LogSource,
    MergedMcapSource,
    UnknownFormatError,
    detect_format,
    open_log,
)

SPEC = rl.LogSpec(duration_s=3.0, agents=2)
STEPS = 30
# per step: odom, tf, detections, keypoints, gt, chatter (+ /tf_static once)
MCAP_COUNT = 1 + 6 * STEPS


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("sources")
    return {
        "mcap": rl.write_mcap(d / "log.mcap", SPEC),
        "rosbag2": rl.write_rosbag2(d / "bag2", SPEC),
        "ros1": rl.write_ros1_bag(d / "log.bag", SPEC),
        "mcap_ros1": rl.write_mcap(d / "ros1.mcap", SPEC, ros1=True),
    }


def _check_ordered(src: LogSource) -> list[int]:
    times = [m.log_time_ns for m in src.raw_messages()]
    assert times == sorted(times)
    return times


@pytest.mark.parametrize("kind", ["mcap", "rosbag2", "ros1", "mcap_ros1"])
def test_every_backend_lists_channels_counts_and_reads_in_order(
    logs: dict[str, Path], kind: str
) -> None:
    src = open_log(logs[kind])
    try:
        assert isinstance(src, LogSource)
        counts = src.message_counts()
        times = _check_ordered(src)
        assert len(times) == sum(counts.values())
        expected = MCAP_COUNT if kind in ("mcap", "rosbag2") else MCAP_COUNT - STEPS  # ROS 1: no GT
        assert len(times) == expected
        start, end = src.time_range_ns()
        assert (start, end) == (times[0], times[-1])
        topics = {c.topic: c for c in src.channels()}
        assert "/chatter" in topics
        assert src.profile == ("ros1" if kind in ("ros1", "mcap_ros1") else "ros2")
        assert all(c.msgtype.count("/msg/") == 1 for c in topics.values())
    finally:
        src.close()


def test_mcap_definitions_metadata_and_attachments(logs: dict[str, Path]) -> None:
    src = open_log(logs["mcap"])
    defs = src.definitions()
    assert "silm_msgs/msg/KeypointsArray" in defs
    assert "MSG: silm_msgs/AgentKeypoints" in defs["silm_msgs/msg/KeypointsArray"]
    assert [m.name for m in src.metadata()] == ["recorder"]
    assert src.attachments()[0].data == b"lidar: {x: 1.0}\n"
    src.close()


def test_window_and_topic_filter(logs: dict[str, Path]) -> None:
    src = open_log(logs["mcap"])
    start, _ = src.time_range_ns()
    sel = list(src.raw_messages(start + 1_000_000_000, start + 2_000_000_000, topics={"/tf"}))
    assert len(sel) == 10
    assert all(m.channel.topic == "/tf" for m in sel)
    assert all(start + 1e9 <= m.log_time_ns < start + 2e9 for m in sel)
    src.close()


def test_split_mcap_files_read_as_one_log(tmp_path: Path) -> None:
    full = rl.write_mcap(tmp_path / "full.mcap", SPEC, metadata=False)
    msgs = list(rl.messages(SPEC))
    parts = [tmp_path / "split" / "log_0.mcap", tmp_path / "split" / "log_1.mcap"]
    parts[0].parent.mkdir()
    from replay.msgs import msgdef_text, ros2_typestore

    store = ros2_typestore()
    for part, chunk in zip(parts, (msgs[: len(msgs) // 2], msgs[len(msgs) // 2 :]), strict=True):
        with part.open("wb") as f:
            w = Writer(f)
            w.start(profile="ros2")
            ids: dict[str, int] = {}
            for topic, typ, t_ns, msg in chunk:
                if topic not in ids:
                    sid = w.register_schema(typ, "ros2msg", msgdef_text(typ, 2).encode())
                    ids[topic] = w.register_channel(topic, "cdr", sid)
                w.add_message(ids[topic], t_ns, bytes(store.serialize_cdr(msg, typ)), t_ns)
            w.finish()
    merged = open_log(parts[0].parent)
    assert isinstance(merged, MergedMcapSource)
    whole = open_log(full)
    a = [(m.channel.topic, m.log_time_ns, m.data) for m in merged.raw_messages()]
    b = [(m.channel.topic, m.log_time_ns, m.data) for m in whole.raw_messages()]
    assert a == b
    assert sum(merged.message_counts().values()) == len(b)
    assert open_log(parts).time_range_ns() == whole.time_range_ns()  # a list of parts too


def test_truncated_mcap_reads_up_to_the_cut_with_a_warning(tmp_path: Path) -> None:
    full = rl.write_mcap(
        tmp_path / "full.mcap", rl.LogSpec(duration_s=6.0, agents=2), chunk_size=4096
    )
    cut = tmp_path / "cut.mcap"
    data = full.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    src = open_log(cut)
    assert src.warnings and "truncated" in src.warnings[0]
    times = _check_ordered(src)
    n_full = sum(open_log(full).message_counts().values())
    assert 0 < len(times) < n_full
    assert sum(src.message_counts().values()) == len(times)


def test_unknown_and_missing_inputs(tmp_path: Path) -> None:
    junk = tmp_path / "not_a_log.mcap"
    junk.write_text("hello, I am not a log\n")
    with pytest.raises(UnknownFormatError, match=r"not_a_log\.mcap"):
        open_log(junk)
    with pytest.raises(LogOpenError, match="no such file"):
        open_log(tmp_path / "missing.mcap")
    bad_bag = tmp_path / "bad.bag"
    bad_bag.write_bytes(b"\x00" * 64)
    with pytest.raises(CorruptLogError, match=r"bad\.bag"):
        open_log(bad_bag)
    empty_dir = tmp_path / "empty_dir"
    empty_dir.mkdir()
    with pytest.raises(UnknownFormatError):
        detect_format(empty_dir)


def test_corrupt_mcap_body(tmp_path: Path) -> None:
    bad = tmp_path / "garbage.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\xff" * 200)
    with pytest.raises(CorruptLogError, match=r"garbage\.mcap"):
        open_log(bad)


def test_empty_bag_opens_with_no_messages(tmp_path: Path) -> None:
    from rosbags.rosbag2 import Writer as Bag2Writer

    path = tmp_path / "empty_ros2"
    with Bag2Writer(path, version=8):
        pass
    src = open_log(path)
    assert src.channels() == []
    assert list(src.raw_messages()) == []
    assert src.time_range_ns() == (0, 0)


def test_split_ros1_bags_read_as_one_log(tmp_path: Path) -> None:
    from rosbags.rosbag1 import Writer as Bag1Writer

    from replay.msgs import ros1_typestore

    store = ros1_typestore()
    msgs = list(rl.messages(SPEC, ros1=True))
    parts = [tmp_path / "log_0.bag", tmp_path / "log_1.bag"]
    for part, chunk in zip(parts, (msgs[: len(msgs) // 2], msgs[len(msgs) // 2 :]), strict=True):
        with Bag1Writer(part) as w:
            conns: dict[str, object] = {}
            for topic, typ, t_ns, msg in chunk:
                if topic not in conns:
                    conns[topic] = w.add_connection(topic, typ, typestore=store)
                w.write(conns[topic], t_ns, bytes(store.serialize_ros1(msg, typ)))  # type: ignore[arg-type]
    src = open_log(parts)
    got = [(m.channel.topic, m.log_time_ns) for m in src.raw_messages()]
    assert got == [(t, ns) for t, _, ns, _ in msgs]
    assert sum(src.message_counts().values()) == len(msgs)
    assert len({c.topic for c in src.channels()}) == len(src.channels())  # one channel a topic


def test_sources_and_writers_are_context_managers(tmp_path: Path) -> None:
    """``with open_log(p) as s`` closes it; ``with writer`` drops an unfinished output."""
    from replay.sinks.mcap_out import AugmentedMcapWriter
    from replay.sources import open_log

    fixture = Path(__file__).resolve().parents[2] / "fixtures" / "intersection.mcap"
    with open_log(fixture) as source:
        assert source.channels()
    out = tmp_path / "o.mcap"
    with pytest.raises(RuntimeError), AugmentedMcapWriter(out, "ros2", False) as w:
        raise RuntimeError("boom")
    assert not out.exists() and not list(tmp_path.iterdir())
    with AugmentedMcapWriter(out, "ros2", False) as w:
        pass  # never finished: dropped
    assert not list(tmp_path.iterdir())
    with AugmentedMcapWriter(out, "ros2", False) as w:
        w.finish()
    assert out.is_file() and [p.name for p in tmp_path.iterdir()] == ["o.mcap"]
