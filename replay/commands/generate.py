"""``replay generate OUT``: write a synthetic intersection scenario log.

The log is written under a temporary name next to ``OUT`` and renamed when
complete, so ``OUT`` is never left half written; an existing ``OUT`` is kept
unless ``--force`` is given.
"""

from __future__ import annotations

import argparse
import os
import shutil
import time
from pathlib import Path

from replay import ReplayError
from replay.generate.scenario import ScenarioConfig, generate
from replay.generate.writers import (
    WriteReport,
    export_npz,
    write_mcap,
    write_ros1_bag,
    write_rosbag2,
)

FORMATS = ("mcap", "rosbag2", "ros1")


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``generate`` arguments."""
    parser.add_argument("out", type=Path, metavar="OUT", help="output file (or rosbag2 directory)")
    parser.add_argument(
        "--format",
        choices=FORMATS,
        default=None,
        help="log format (default: from OUT: .bag -> ros1, .mcap -> mcap, other -> rosbag2)",
    )
    parser.add_argument(
        "--flavour",
        choices=("autoware", "vision"),
        default="autoware",
        help="ROS 2 detections type: autoware DetectedObjects or vision_msgs "
        "Detection3DArray (default autoware)",
    )
    parser.add_argument("--duration-s", type=float, default=20.0, help="log length (s)")
    parser.add_argument("--rate-hz", type=float, default=10.0, help="perception rate (Hz)")
    parser.add_argument("--agents", type=int, default=20, help="agents present at once")
    parser.add_argument("--seed", type=int, default=0, help="random seed")
    parser.add_argument(
        "--pointcloud",
        action="store_true",
        help="add a synthetic lidar PointCloud2 channel (20,000 points)",
    )
    parser.add_argument("--points", type=int, default=20_000, help="points per cloud")
    parser.add_argument(
        "--compression",
        default=None,
        help="mcap: zstd|lz4|none (default zstd); rosbag2: none|message|file; "
        "ros1: none|lz4|bz2 (default none)",
    )
    parser.add_argument(
        "--npz", type=Path, default=None, help="also export the ground truth as an npz"
    )
    parser.add_argument("--force", action="store_true", help="overwrite OUT if it exists")


def _format(ns: argparse.Namespace) -> str:
    if ns.format:
        return str(ns.format)
    suffix = ns.out.suffix.lower()
    return {".bag": "ros1", ".mcap": "mcap"}.get(suffix, "rosbag2")


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def _write(fmt: str, ns: argparse.Namespace, cfg: ScenarioConfig, tmp: Path) -> WriteReport:
    scenario = generate(cfg)
    comp = ns.compression
    if fmt == "mcap":
        report = write_mcap(scenario, tmp, flavour=ns.flavour, compression=comp or "zstd")
    elif fmt == "rosbag2":
        report = write_rosbag2(scenario, tmp, flavour=ns.flavour, compression=comp or "none")
    else:
        report = write_ros1_bag(scenario, tmp, compression=comp or "none")
    if ns.npz is not None:
        export_npz(scenario, ns.npz)
    return report


def main(ns: argparse.Namespace) -> int:
    """Generate the scenario and write it; returns the exit code."""
    fmt = _format(ns)
    out: Path = ns.out
    if out.exists() and not ns.force:
        raise ReplayError(f"{out} exists; use --force to overwrite")
    valid = {
        "mcap": ("zstd", "lz4", "none"),
        "rosbag2": ("none", "message", "file"),
        "ros1": ("none", "lz4", "bz2"),
    }[fmt]
    if ns.compression is not None and ns.compression not in valid:
        raise ReplayError(f"--compression for {fmt} must be one of {', '.join(valid)}")
    cfg = ScenarioConfig(
        seed=ns.seed,
        duration_s=ns.duration_s,
        rate_hz=ns.rate_hz,
        agents=ns.agents,
        pointcloud=ns.pointcloud,
        pointcloud_points=ns.points,
    )
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ReplayError(f"{out}: cannot create its directory: {err}") from None
    # write OUT's name inside a hidden temporary folder (a rosbag2 names its db3 after
    # its folder), then move it into place
    tmp_dir = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    _remove(tmp_dir)
    tmp_dir.mkdir()
    start = time.perf_counter()
    try:
        report = _write(fmt, ns, cfg, tmp_dir / out.name)
        if out.exists():
            _remove(out)
        (tmp_dir / out.name).rename(out)
        report.path = out
    finally:
        _remove(tmp_dir)
    seconds = time.perf_counter() - start
    print(
        f"wrote {out} ({fmt}, {report.bytes / 1e6:.2f} MB, {report.messages} messages, "
        f"{cfg.duration_s:g} s at {cfg.rate_hz:g} Hz, {cfg.agents} agents) in {seconds:.2f} s"
    )
    for topic, count in report.counts.items():
        print(f"  {topic}: {count}")
    return 0
