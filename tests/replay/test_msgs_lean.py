"""The ROS 2 project store without rosbags' Humble store: same types, completed on a miss."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

import replay
from replay.decode.roles import ODOMETRY_TYPE, TF_TYPE
from replay.decode.typestore import MessageDecoder
from replay.encode.messages import MARKERS, METRICS, PREDICTED, TRACKED
from replay.msgs import (
    ProjectTypestore,
    msgdef_text,
    new_typestore,
    project_definitions,
    register_log_definitions,
)
from replay.sources.base import ChannelInfo, RawMessage

HUMBLE_MODULE = "rosbags.typesys.stores.ros2_humble"
SEP = "=" * 80 + "\n"


def _reference() -> Typestore:
    """The store as it was built before: ``Stores.ROS2_HUMBLE`` + the project's own types."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    for name, text in project_definitions(2).items():
        if name not in store.fielddefs:  # the project's own packages
            types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


REF = _reference()


def _own(store: ProjectTypestore) -> list[str]:
    """The names the store was built with (listing without completing it)."""
    return sorted(str(name) for name in dict.keys(store.fielddefs))


def _refs(store: Typestore, name: str) -> list[str]:
    out: list[str] = []
    for _, desc in store.fielddefs[name][1]:
        kind, detail = desc[0], cast(Any, desc[1])
        if kind == 2:  # NAME
            out.append(str(detail))
        elif kind in (3, 4) and detail[0][0] == 2:  # ARRAY/SEQUENCE of messages
            out.append(str(detail[0][1]))
    return out


def test_every_type_of_the_lean_store_equals_the_humble_based_one() -> None:
    store = ProjectTypestore()
    names = _own(store)
    assert len(names) == 49
    for name in names:
        assert store.fielddefs[name] == REF.fielddefs[name], name
        assert store.generate_msgdef(name, 2) == REF.generate_msgdef(name, 2), name
        assert store.hash_rihs01(name) == REF.hash_rihs01(name), name
        mine: Any = store.types[name]
        ref: Any = REF.types[name]
        assert [f.name for f in dataclasses.fields(mine)] == [
            f.name for f in dataclasses.fields(ref)
        ], name
        for const, _, value in REF.fielddefs[name][0]:
            assert getattr(mine, const) == value == getattr(ref, const), (name, const)
    assert not store.is_complete  # none of this needed the Humble store


def test_schema_texts_equal_the_humble_based_ones() -> None:
    for name in _own(ProjectTypestore()):
        assert msgdef_text(name, 2) == REF.generate_msgdef(name, 2)[0], name


def test_lean_store_is_closed_and_holds_what_the_project_reads_and_writes() -> None:
    store = ProjectTypestore()
    own = set(_own(store))
    for name in own:
        assert set(_refs(store, name)) <= own, name
    roles_and_outputs = {ODOMETRY_TYPE, TF_TYPE, MARKERS, METRICS, PREDICTED, TRACKED}
    assert roles_and_outputs | {"sensor_msgs/msg/PointCloud2"} | set(project_definitions(2)) <= own
    assert not store.is_complete


def test_base_definitions_are_humble_ones_and_project_ones_are_not_in_humble() -> None:
    humble = get_typestore(Stores.ROS2_HUMBLE)
    base = {n for n in project_definitions(2) if n in humble.fielddefs}
    assert len(base) == 27
    for name in base:
        assert (
            get_types_from_msg(project_definitions(2)[name], name)[name] == humble.fielddefs[name]
        ), name


HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
HITS: list[Callable[[ProjectTypestore], object]] = [
    lambda s: s.types["nav_msgs/msg/Odometry"],
    lambda s: "tf2_msgs/msg/TFMessage" in s.types,
    lambda s: s.fielddefs.get("std_msgs/msg/Header"),
    lambda s: s.generate_msgdef("visualization_msgs/msg/MarkerArray", 2),
    lambda s: s.register(get_types_from_msg(HEADER, "std_msgs/msg/Header")),
    lambda s: "no_pkg/msg/Nope" in dict.keys(s.types),
]


@pytest.mark.parametrize("hit", range(len(HITS)))
def test_lookups_of_own_types_do_not_complete(hit: int) -> None:
    store = ProjectTypestore()
    HITS[hit](store)
    assert not store.is_complete


MISSES: list[Callable[[Typestore], object]] = [
    lambda s: s.types["std_msgs/msg/String"],
    lambda s: "sensor_msgs/msg/Image" in s.types,
    lambda s: s.fielddefs.get("sensor_msgs/msg/Imu"),
    lambda s: s.fielddefs["sensor_msgs/msg/Imu"],
    lambda s: sorted(s.types),
    lambda s: len(s.fielddefs),
    lambda s: sorted(s.fielddefs.items()),
    lambda s: s.generate_msgdef("sensor_msgs/msg/NavSatFix", 2),
    lambda s: bytes(
        s.serialize_cdr(s.types["std_msgs/msg/String"](data="x"), "std_msgs/msg/String")
    ),
    lambda s: s.register(get_types_from_msg("float32 mass\n", "acme_msgs/msg/Blob")),
]


@pytest.mark.parametrize("miss", range(len(MISSES)))
def test_first_miss_completes_to_the_humble_based_store(miss: int) -> None:
    store = ProjectTypestore()
    assert not store.is_complete
    got = MISSES[miss](store)
    assert store.is_complete
    if miss != len(MISSES) - 1:  # (registering changes the store)
        assert repr(got) == repr(MISSES[miss](_reference()))
        assert set(store.fielddefs) == set(REF.fielddefs)
    for name in REF.fielddefs:
        assert store.fielddefs[name] == REF.fielddefs[name], name
    assert not store.complete()  # once


def test_unknown_type_still_misses_after_completion() -> None:
    store = ProjectTypestore()
    assert "no_pkg/msg/Nope" not in store.types
    with pytest.raises(KeyError):
        store.types["no_pkg/msg/Nope"]
    assert store.fielddefs.get("no_pkg/msg/Nope", 3) == 3


HEADER_V2 = HEADER + "uint32 seq\n"
IMAGE_V2 = "std_msgs/Header header\nuint32 height\nstring note\n" + SEP + "MSG: std_msgs/Header\n"
LOG_DEFS: list[list[dict[str, str]]] = [
    [{"std_msgs/msg/Header": HEADER_V2}],  # an own base type changed
    [{"sensor_msgs/msg/Image": IMAGE_V2 + HEADER}],
    [{"sensor_msgs/msg/Image": IMAGE_V2 + HEADER_V2}],  # a Humble type and an own one changed
    [{"acme_msgs/msg/Blob": "float32 mass\n"}],
    [{"std_msgs/msg/Header": HEADER_V2}, {"sensor_msgs/msg/CameraInfo": "uint32 height\n"}],
    [{"silm_msgs/msg/KeypointsArray": msgdef_text("silm_msgs/msg/KeypointsArray", 2)}],
]


@pytest.mark.parametrize("case", range(len(LOG_DEFS)))
def test_log_definitions_register_as_on_the_humble_based_store(case: int) -> None:
    lean, ref = new_typestore(2), _reference()
    for defs in LOG_DEFS[case]:
        assert register_log_definitions(lean, defs) == register_log_definitions(ref, defs)
    assert isinstance(lean, ProjectTypestore)
    lean.complete()  # whatever it lacks now comes from Humble: the log's types must stay
    assert dict(lean.fielddefs) == dict(ref.fielddefs)
    assert lean.generate_msgdef("std_msgs/msg/Header", 2) == ref.generate_msgdef(
        "std_msgs/msg/Header", 2
    )


def _ch(topic: str, msgtype: str, text: str = "") -> ChannelInfo:
    return ChannelInfo(1, topic, msgtype, "cdr", msgtype, "ros2msg" if text else "", text, {}, 1)


def test_decoder_knows_and_decodes_types_outside_the_lean_store() -> None:
    raw = bytes(
        REF.serialize_cdr(REF.types["std_msgs/msg/String"](data="hi"), "std_msgs/msg/String")
    )
    for ch in (
        _ch("/chatter", "std_msgs/msg/String"),
        _ch("/chatter", "std_msgs/msg/String", "string data\n"),
    ):
        dec = MessageDecoder.for_channels([ch])
        assert dec.knows(ch)
        assert dec.decode(RawMessage(ch, 0, 0, raw)).data == "hi"  # type: ignore[attr-defined]
    assert (
        msgdef_text("sensor_msgs/msg/Image", 2)
        == REF.generate_msgdef("sensor_msgs/msg/Image", 2)[0]
    )


STORES = 'sorted(m for m in sys.modules if m.startswith("rosbags.typesys.stores"))'
GENERATE_CHILD = f"""
import json, pathlib, sys
from replay.generate.scenario import ScenarioConfig, generate
from replay.generate.writers import write_mcap
sc = generate(ScenarioConfig(duration_s=4.0, agents=6, seed=3, pointcloud=True,
                             pointcloud_points=200))
write_mcap(sc, pathlib.Path(sys.argv[1]) / "log.mcap")
print(json.dumps({{"stores": {STORES}}}))
"""
RUN_CHILD = f"""
import json, pathlib, sys
from replay.pipeline.config import RunConfig
from replay.pipeline.run import run
tmp = pathlib.Path(sys.argv[1])
summary = run(RunConfig(inputs=(tmp / "log.mcap",), output=tmp / "out.mcap", model="cv"))
print(json.dumps({{"stores": {STORES}, "scenes": summary.scenes}}))
"""


def _child(code: str, tmp_path: Path) -> dict[str, Any]:
    root = Path(replay.__file__).resolve().parents[1]
    out = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(root)},
        check=False,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    got: dict[str, Any] = json.loads(out.stdout.strip().splitlines()[-1])
    return got


def test_generate_and_replay_never_import_the_humble_store(tmp_path: Path) -> None:
    generated = _child(GENERATE_CHILD, tmp_path)  # (the ROS 1 writers load Noetic at import)
    assert not [m for m in generated["stores"] if m.startswith("rosbags.typesys.stores.ros2")]
    replayed = _child(RUN_CHILD, tmp_path)
    assert replayed["scenes"] > 0
    assert replayed["stores"] == ["rosbags.typesys.stores", "rosbags.typesys.stores.empty"]
