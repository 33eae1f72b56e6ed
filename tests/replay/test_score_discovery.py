"""Archive discovery: formats, split bags once, augmented outputs skipped, stable hashes."""

from __future__ import annotations

from pathlib import Path

import pytest

from replay.score.discovery import DiscoveryError, discover_logs

MCAP_MAGIC = b"\x89MCAP0\r\n"


def _touch(path: Path, data: bytes = MCAP_MAGIC + b"x" * 10) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path


@pytest.fixture
def archive(tmp_path: Path) -> Path:
    root = tmp_path / "archive"
    _touch(root / "a.mcap")
    _touch(root / "a.silm.mcap")  # replay run output: not a log to score
    _touch(root / "day1" / "b.mcap")
    _touch(root / "day1" / "drive_0.bag", b"#ROSBAG V2.0\n")
    _touch(root / "day1" / "drive_1.bag", b"#ROSBAG V2.0\n")
    _touch(root / "day1" / "drive_10.bag", b"#ROSBAG V2.0\n")
    _touch(root / "day1" / "single.bag", b"#ROSBAG V2.0\n")
    bag2 = root / "day2" / "r2"
    _touch(bag2 / "metadata.yaml", b"rosbag2_bagfile_information: {}\n")
    _touch(bag2 / "r2_0.db3", b"SQLite format 3\x00")
    _touch(bag2 / "r2_1.db3", b"SQLite format 3\x00")
    _touch(root / ".hidden" / "c.mcap")
    _touch(root / "notes.txt", b"hello")
    return root


def test_finds_each_log_once(archive: Path) -> None:
    refs = discover_logs([archive])
    assert [(r.name, r.fmt, len(r.paths)) for r in refs] == [
        ("a.mcap", "mcap", 1),
        ("day1/b.mcap", "mcap", 1),
        ("day1/drive.bag", "ros1", 3),
        ("day1/single.bag", "ros1", 1),
        ("day2/r2", "rosbag2", 1),
    ]
    split = next(r for r in refs if r.name == "day1/drive.bag")
    assert [p.name for p in split.paths] == ["drive_0.bag", "drive_1.bag", "drive_10.bag"]


def test_overlapping_inputs_do_not_double_count(archive: Path) -> None:
    refs = discover_logs([archive, archive / "a.mcap", archive / "day2" / "r2"])
    assert len(refs) == 5


def test_input_hash_changes_with_content_only(archive: Path) -> None:
    ref = discover_logs([archive / "a.mcap"])[0]
    h = ref.input_hash()
    assert h == discover_logs([archive / "a.mcap"])[0].input_hash()
    _touch(archive / "a.mcap", MCAP_MAGIC + b"y" * 10)
    assert discover_logs([archive / "a.mcap"])[0].input_hash() != h


def test_missing_and_empty_inputs_raise(tmp_path: Path) -> None:
    with pytest.raises(DiscoveryError, match="no such file"):
        discover_logs([tmp_path / "nope"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(DiscoveryError, match="no logs found"):
        discover_logs([tmp_path / "empty"])
