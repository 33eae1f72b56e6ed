"""``replay run`` on the committed fixtures in all three formats, and on the broken ones.

Each output is checked with the ``mcap`` library + ROS decoders, with rosbags
(ROS 2 outputs) and with Rerun's MCAP reader (``rerun mcap convert``): the
``/silm/`` channels decode, every original message is present byte-identical,
and the input's hash is unchanged.
"""

from __future__ import annotations

import hashlib
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from replay.cli import main
from replay.pipeline.config import RunConfig
from replay.pipeline.run import run
from replay.pipeline.summary import RunSummary
from replay.sources import open_log
from tracking.types import parse_class_map

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures"
SILM = ("/silm/tracks", "/silm/predictions", "/silm/metrics", "/silm/markers")
CASES = {
    "intersection.mcap": "",
    "intersection_ros2": "",
    "intersection_ros1.bag": "1=car,2=pedestrian,3=cyclist",
    "intersection_vision_msgs.mcap": "",
}

pytestmark = pytest.mark.skipif(
    not (FIXTURES / "intersection.mcap").exists(), reason="fixtures/ not generated"
)


def _sha(path: Path) -> str:
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    h = hashlib.sha256()
    for f in files:
        h.update(f.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def outputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, RunSummary, str]]:
    d = tmp_path_factory.mktemp("fixture_runs")
    out = {}
    for name, cmap in CASES.items():
        before = _sha(FIXTURES / name)
        cfg = RunConfig(
            inputs=(FIXTURES / name,),
            output=d / f"{name}.silm.mcap",
            model="cv",
            class_map=parse_class_map(cmap),
        )
        out[name] = (cfg.output_path(), run(cfg), before)
    return out


@pytest.mark.parametrize("name", list(CASES))
def test_input_unchanged_and_originals_byte_identical(outputs: dict, name: str) -> None:
    output, summary, before = outputs[name]
    assert _sha(FIXTURES / name) == before == summary.input_sha256
    src = open_log(FIXTURES / name)
    original = sorted((m.channel.topic, m.log_time_ns, m.data) for m in src.raw_messages())
    src.close()
    with output.open("rb") as f:
        recs = [
            (c.topic, m.log_time, m.data)
            for _, c, m in make_reader(f).iter_messages(log_time_order=True)
        ]
    assert [r[1] for r in recs] == sorted(r[1] for r in recs)  # the reader's log-time merge
    assert sorted(r for r in recs if not r[0].startswith("/silm/")) == original
    assert summary.decode_failures == {}


@pytest.mark.parametrize("name", list(CASES))
def test_silm_channels_decode(outputs: dict, name: str) -> None:
    output, summary, _ = outputs[name]
    ros1 = name.endswith(".bag")
    if ros1:
        from mcap_ros1.decoder import DecoderFactory as Ros1Factory

        factory: Any = Ros1Factory()
    else:
        from mcap_ros2.decoder import DecoderFactory as Ros2Factory

        factory = Ros2Factory()
    counts = dict.fromkeys(SILM, 0)
    with output.open("rb") as f:
        for _, ch, _, msg in make_reader(f, decoder_factories=[factory]).iter_decoded_messages(
            topics=list(SILM)
        ):
            counts[ch.topic] += 1
            if ch.topic == "/silm/metrics":
                assert msg.predicted == len(msg.agents) or msg.overall.scored == len(msg.agents)
    assert summary.scenes > 0
    assert counts == dict.fromkeys(SILM, summary.scenes)


def test_intersection_metrics_are_plausible(outputs: dict) -> None:
    s = outputs["intersection.mcap"][1]
    overall = s.metrics["overall"]
    assert s.scoring.startswith("ground truth") and overall["scored"] > 100
    assert 0.05 < overall["min_ade_m"] < 3.0 and 0.0 <= overall["miss_rate"] < 0.8


@pytest.mark.parametrize("name", ["intersection.mcap", "intersection_ros2"])
def test_rosbags_reads_the_output(outputs: dict, name: str) -> None:
    from rosbags.highlevel import AnyReader

    from replay.msgs import ros2_typestore

    output, summary, _ = outputs[name]
    with AnyReader([output], default_typestore=ros2_typestore()) as reader:
        conns = [c for c in reader.connections if c.topic in SILM]
        n = sum(
            1
            for c, _, raw in reader.messages(connections=conns)
            if reader.deserialize(raw, c.msgtype)
        )
    assert n == 4 * summary.scenes


def _rerun() -> str | None:
    exe = Path(sys.executable).parent / "rerun"
    return str(exe) if exe.exists() else shutil.which("rerun")


@pytest.mark.skipif(_rerun() is None, reason="rerun CLI not installed")
def test_rerun_reads_the_output(outputs: dict, tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    output, summary, _ = outputs["intersection.mcap"]
    rrd = tmp_path / "x.rrd"
    subprocess.run(
        [
            str(_rerun()),
            "mcap",
            "convert",
            str(output),
            "-d",
            "ros2_reflection",
            "--disable-raw-fallback",
            "-o",
            str(rrd),
        ],
        check=True,
        capture_output=True,
        timeout=120,
    )
    rows: dict[str, int] = {}
    for chunk in RrdReader(rrd).stream().to_chunks():
        if chunk.entity_path in SILM:
            rows[chunk.entity_path] = (
                rows.get(chunk.entity_path, 0) + chunk.to_record_batch().num_rows
            )
    assert rows == dict.fromkeys(SILM, summary.scenes)


def test_truncated_fixture_reads_to_the_cut(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Read up to the cut: too short to predict anyone, which the run says (exit 2, no output)."""
    out = tmp_path / "t.mcap"
    assert (
        main(["run", str(FIXTURES / "truncated.mcap"), "--model", "cv", "-o", str(out), "--json"])
        == 2
    )
    err = capsys.readouterr().err
    assert "truncated" in err and "no agent was predicted" in err
    assert re.search(r"\d+ detections were tracked into 3 confirmed tracks", err)
    assert not out.exists()


@pytest.mark.parametrize(
    ("name", "needle"),
    [
        ("not_a_log.mcap", "unknown log format"),
        ("empty.mcap", "has no messages"),
        ("empty_ros2", "has no messages"),
        ("empty.bag", "has no messages"),
    ],
)
def test_broken_fixtures_exit_2_without_output(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str, needle: str
) -> None:
    out = tmp_path / "o.mcap"
    assert main(["run", str(FIXTURES / name), "--model", "cv", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert needle in err and name in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name", list(CASES))
def test_rosbags_typestore_from_the_output_schemas_decodes(outputs: dict, name: str) -> None:
    """Every format, ROS 1 included: rosbags parses the written schemas and decodes the bytes."""
    from replay.decode.typestore import MessageDecoder

    output, summary, _ = outputs[name]
    src = open_log(output)
    silm = [c for c in src.channels() if c.topic in SILM]
    assert {c.schema_encoding for c in silm} == {"ros1msg" if name.endswith(".bag") else "ros2msg"}
    dec = MessageDecoder.for_channels(silm)
    assert dec.warnings == []
    n = 0
    for raw in src.raw_messages(topics=set(SILM)):
        msg: Any = dec.decode(raw)
        if raw.channel.topic == "/silm/metrics":
            assert msg.overall.agent_class == 255 and msg.num_modes == 6
        n += 1
    src.close()
    assert n == 4 * summary.scenes
