"""Issue #16 item 12: a damaged schema text of the input was copied into the output, which
rosbags then could not read (exit 0, an output no ROS tool opens)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import replaylogs as rl
from mcap.reader import make_reader
from mcap.writer import Writer

from replay.cli import main
from replay.msgs import msgdef_text, ros2_typestore

SPEC = rl.LogSpec(duration_s=4.0, agents=3)
ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))
from fuzz import valid_output  # noqa: E402


def _damaged(path: Path, topics: set[str], extra: bool = False, utf8: bool = False) -> Path:
    """The synthetic log as MCAP with the schema text of ``topics`` cut and garbled (or,
    ``utf8``: given a byte that is not UTF-8, in a comment)."""
    store = ros2_typestore()
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        ids: dict[str, int] = {}
        for topic, typ, t_ns, msg in rl.messages(SPEC):
            if topic not in ids:
                text = msgdef_text(typ, 2)
                data = text.encode()
                if topic in topics:
                    data = (
                        b"# \x93 garbage\n" + data
                        if utf8
                        else (text[: len(text) // 2] + "\x00 garbage ]]\n").encode()
                    )
                sid = w.register_schema(typ, "ros2msg", data)
                ids[topic] = w.register_channel(topic, "cdr", sid)
            w.add_message(ids[topic], t_ns, bytes(store.serialize_cdr(msg, typ)), t_ns)
        if extra:  # a type the project has no definition of, its schema damaged
            sid = w.register_schema("my_pkg/msg/Thing", "ros2msg", b"int32 x\n\x00 ]] [[")
            cid = w.register_channel("/thing", "cdr", sid)
            w.add_message(cid, 10**9, b"\x00\x01\x00\x00\x07\x00\x00\x00", 10**9)
        w.finish()
    return path


@pytest.mark.parametrize(
    ("copy", "utf8"), [("chunks", False), ("records", False), ("chunks", True), ("records", True)]
)
def test_a_damaged_schema_is_replaced_by_the_projects_definition(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], copy: str, utf8: bool
) -> None:
    """Found by bench/fuzz.py (seed 19): 3 cases rosbags could not parse, 1 not UTF-8."""
    log = _damaged(tmp_path / "in.mcap", {"/localization/kinematic_state", "/chatter"}, utf8=utf8)
    out = tmp_path / "out.mcap"
    extra = ["--record-copy"] if copy == "records" else []
    code = main(["run", str(log), "-o", str(out), "--model", "cv", *extra])
    err = capsys.readouterr().err.replace("\n", " ")
    assert code == 0, err
    assert "/chatter: the log's schema of std_msgs/msg/String is damaged" in err
    assert "/localization/kinematic_state: the log's schema" in err
    assert valid_output(out) == ""
    with out.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    texts = {
        summary.channels[c].topic: summary.schemas[summary.channels[c].schema_id].data
        for c in summary.channels
    }
    assert b"garbage" not in texts["/chatter"] and b"string data" in texts["/chatter"]


def test_a_damaged_schema_of_a_type_the_project_lacks_is_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = _damaged(tmp_path / "in.mcap", set(), extra=True)
    out = tmp_path / "out.mcap"
    code = main(["run", str(log), "-o", str(out), "--model", "cv"])
    err = capsys.readouterr().err.replace("\n", " ")
    assert code == 2, err
    assert str(log) in err.replace(" ", "") or "in.mcap" in err
    assert "schema of /thing" in err and "damaged" in err
    assert not out.exists()


def test_a_summary_channel_naming_a_missing_schema_is_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The chunk copy wrote the channel as it was: the output's reader failed (KeyError)."""
    store = ros2_typestore()
    log = tmp_path / "in.mcap"
    with log.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        ids: dict[str, int] = {}
        for topic, typ, t_ns, msg in rl.messages(SPEC):
            if topic not in ids:
                sid = w.register_schema(typ, "ros2msg", msgdef_text(typ, 2).encode())
                ids[topic] = w.register_channel(topic, "cdr", 99 if topic == "/chatter" else sid)
            w.add_message(ids[topic], t_ns, bytes(store.serialize_cdr(msg, typ)), t_ns)
        w.finish()
    out = tmp_path / "out.mcap"
    code = main(["run", str(log), "-o", str(out), "--model", "cv"])
    err = capsys.readouterr().err.replace("\n", " ")
    assert code == 2, err
    assert "damaged summary: channel /chatter names schema 99" in err
    assert not out.exists()


def test_view_of_an_output_whose_schemas_name_other_fields_is_no_traceback(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """bench/fuzz.py seed 19 case 7866: a flipped byte renamed ``nanosec`` in a schema that
    still parsed; ``replay view`` decoded with it and raised AttributeError (a traceback)."""
    log = rl.write_mcap(tmp_path / "in.mcap", SPEC)
    out = tmp_path / "o.mcap"
    assert main(["run", str(log), "-o", str(out), "--model", "cv"]) == 0
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(out.read_bytes().replace(b"nanosec", b"nanosgc"))
    capsys.readouterr()
    code = main(["view", str(bad), "--save", str(tmp_path / "v.rrd")])
    err = " ".join(capsys.readouterr().err.split())
    assert code in (0, 2), err
    assert "metrics message(s) of /silm/metrics did not decode" in err or code == 2
