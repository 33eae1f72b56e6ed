"""The project's ecosystem ``.msg`` files equal the upstream definitions, field for field.

A field out of order breaks every reader that uses the upstream definition
(e.g. ``TrackedObjectKinematics.orientation_availability``), so each project
file of an upstream type is compared with ``../shared/msgs`` (the upstream
files; skipped when absent): fields (type, name) and constants (type, name,
value), in order, comments and whitespace aside.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from replay.msgs import DEFS_DIR, ros2_typestore

ROOT = Path(__file__).resolve().parents[2]
UPSTREAM = ROOT / ".." / "shared" / "msgs"

PACKAGES = {
    "autoware_perception_msgs": (
        DEFS_DIR / "autoware_perception_msgs" / "msg",
        "autoware_perception_msgs/msg",
    ),
    "vision_msgs ROS 2": (DEFS_DIR / "vision_msgs" / "msg", "vision_msgs_ros2/msg"),
    "vision_msgs ROS 1": (DEFS_DIR / "ros1" / "vision_msgs" / "msg", "vision_msgs_noetic/msg"),
}

Entry = tuple[str, str, str | None]
"""(type, name, constant value or None for a field)."""


def parse_msg(text: str) -> list[Entry]:
    """The fields and constants of a ``.msg`` text, in order (comments, spacing dropped)."""
    out: list[Entry] = []
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        typ, _, rest = line.partition(" ")
        rest = rest.strip()
        if "=" in rest.split("#", 1)[0]:  # a constant: TYPE NAME = VALUE [# comment]
            name, _, value = rest.partition("=")
            if typ != "string":
                value = value.split("#", 1)[0]
            out.append((typ, name.strip(), value.strip()))
        else:  # a field: TYPE NAME [default] [# comment]
            out.append((typ, rest.split("#", 1)[0].split()[0], None))
    return out


def test_parse_msg_ignores_comments_and_spacing() -> None:
    a = parse_msg("# head\nuint8 A = 0 # why\n\n  geometry_msgs/Pose  pose   # where\n")
    b = parse_msg("uint8 A=0\ngeometry_msgs/Pose pose\n")
    assert a == b == [("uint8", "A", "0"), ("geometry_msgs/Pose", "pose", None)]
    assert parse_msg("uint8 a\nuint8 b\n") != parse_msg("uint8 b\nuint8 a\n")


_CASES = [(pkg, path.name) for pkg, (d, _) in PACKAGES.items() for path in sorted(d.glob("*.msg"))]


@pytest.mark.skipif(not UPSTREAM.is_dir(), reason=f"upstream definitions not found at {UPSTREAM}")
@pytest.mark.parametrize(("package", "name"), _CASES)
def test_project_msg_equals_upstream(package: str, name: str) -> None:
    ours_dir, upstream_sub = PACKAGES[package]
    theirs = UPSTREAM / upstream_sub / name
    assert theirs.is_file(), f"{package}/{name}: no upstream definition at {theirs}"
    assert parse_msg((ours_dir / name).read_text()) == parse_msg(theirs.read_text())


def test_tracked_object_kinematics_field_order() -> None:
    """Upstream's order, checked without the shared folder too: availability last but one."""
    fields = ros2_typestore().fielddefs["autoware_perception_msgs/msg/TrackedObjectKinematics"][1]
    assert [f[0] for f in fields] == [
        "pose_with_covariance",
        "twist_with_covariance",
        "acceleration_with_covariance",
        "orientation_availability",
        "is_stationary",
    ]


def test_carried_copies_have_their_licence() -> None:
    for ours_dir, _ in PACKAGES.values():
        assert (ours_dir.parent / "LICENSE").is_file()
