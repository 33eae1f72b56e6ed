"""Archive discovery: formats, split bags once, augmented outputs skipped, stable hashes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import replaylogs as rl

from replay.cli import main as cli
from replay.score.discovery import DiscoveryError, discover_logs, split_runs

MCAP_MAGIC = b"\x89MCAP0\r\n"
KITTI_LOGS = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "kitti_logs"
SPLIT_S = 6.0  # where a genuine split of the 12 s test log cuts


def _part(path: Path, lo_s: float | None = None, hi_s: float | None = None, drop: str = "") -> Path:
    """The test log's messages with ``lo_s <= t < hi_s`` (s from its start) as a ROS 1 bag."""

    def keep(topic: str, t_ns: int) -> bool:
        t_s = (t_ns - rl.T0_NS) / 1e9
        return topic != drop and (lo_s is None or t_s >= lo_s) and (hi_s is None or t_s < hi_s)

    path.parent.mkdir(parents=True, exist_ok=True)
    return rl.write_ros1_bag(path, keep=keep)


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
    _part(root / "day1" / "drive_0.bag", hi_s=SPLIT_S)  # a genuine split recording
    _part(root / "day1" / "drive_1.bag", lo_s=SPLIT_S)
    _touch(root / "day1" / "drive_10.bag", b"#ROSBAG V2.0\n")  # not the next part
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
        ("day1/drive.bag", "ros1", 2),
        ("day1/drive_10.bag", "ros1", 1),
        ("day1/single.bag", "ros1", 1),
        ("day2/r2", "rosbag2", 1),
    ]
    split = next(r for r in refs if r.name == "day1/drive.bag")
    assert [p.name for p in split.paths] == ["drive_0.bag", "drive_1.bag"]


def test_overlapping_inputs_do_not_double_count(archive: Path) -> None:
    refs = discover_logs([archive, archive / "a.mcap", archive / "day2" / "r2"])
    assert len(refs) == 6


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


def test_unrelated_logs_with_split_like_names_stay_apart(tmp_path: Path) -> None:
    """Two whole drives overlapping in time are two logs, whatever their names."""
    for name in ("a_0000.bag", "a_0001.bag", "b_0.bag", "b_1.bag"):
        _part(tmp_path / name)
    refs = discover_logs([tmp_path])
    assert [(r.name, len(r.paths)) for r in refs] == [
        ("a_0000.bag", 1),
        ("a_0001.bag", 1),
        ("b_0.bag", 1),
        ("b_1.bag", 1),
    ]


def test_parts_need_the_same_channels_and_no_gap(tmp_path: Path) -> None:
    _part(tmp_path / "topics_0.bag", hi_s=SPLIT_S)
    _part(tmp_path / "topics_1.bag", lo_s=SPLIT_S, drop="/chatter")  # another recording's set
    _part(tmp_path / "gap_0.bag", hi_s=3.0)
    _part(tmp_path / "gap_1.bag", lo_s=10.0)  # 7 s after the last message of part 0
    assert [len(r.paths) for r in discover_logs([tmp_path])] == [1, 1, 1, 1]


def test_split_parts_are_one_log_named_and_listed(tmp_path: Path) -> None:
    """Genuine parts (``rosbag record --split``) are one job; the summary and report say so."""
    root = tmp_path / "archive"
    parts = [
        _part(root / f"rec_{i}.bag", lo, hi)
        for i, (lo, hi) in enumerate([(None, 4.0), (4.0, 8.0), (8.0, None)])
    ]
    _part(root / "rec.bag")  # a file of the stem's own name: the merged log names its parts
    refs = discover_logs([root])
    assert [(r.name, len(r.paths)) for r in refs] == [("rec.bag", 1), ("rec_0-2.bag", 3)]
    out = tmp_path / "out"
    code = cli(
        [
            "score",
            str(root),
            "-o",
            str(out),
            "--model",
            "cv",
            "--workers",
            "1",
            "--class-map",
            "1=car,2=pedestrian,3=cyclist",
        ]
    )
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["merged_logs"] == [{"log": "rec_0-2.bag", "parts": [str(p) for p in parts]}]
    report = (out / "report.html").read_text()
    assert "rec_0-2.bag" in report and all(p.name in report for p in parts)


@pytest.mark.data
@pytest.mark.skipif(not KITTI_LOGS.is_dir(), reason=f"real logs not found at {KITTI_LOGS}")
def test_kitti_logs_are_64_jobs() -> None:
    """16 drives x (ROS 1 labels, ROS 1 PointRCNN, two rosbag2): none merged."""
    refs = discover_logs([KITTI_LOGS])
    assert len(refs) == 64 and all(len(r.paths) == 1 for r in refs)
    assert {r.fmt for r in refs} == {"ros1", "rosbag2"}
    # the same drives under recorder-style names would still not be merged: they overlap
    drives = [(i, KITTI_LOGS / f"kitti_{i:04d}.bag") for i in range(3)]
    assert split_runs(drives) == [[p] for _, p in drives]
