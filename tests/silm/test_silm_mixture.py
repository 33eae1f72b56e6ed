"""Training on several datasets: windows drawn by weight; the CLI's mixture (no data)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from silmhelpers import write_apollo_files

from silm import SILMError
from silm.checkpoint import load_checkpoint
from silm.cli import main
from silm.datasets import kitti
from silm.datasets.mixture import Mixture, Source


def test_mixture_draws_by_weight() -> None:
    a = [object() for _ in range(100)]
    b = [object() for _ in range(10)]
    mix = Mixture([Source("a", a, 1.0), Source("b", b, 3.0)])  # type: ignore[arg-type]
    assert len(mix) == 110 and mix.counts() == [28, 82] and sum(mix.counts()) == 110
    drawn = mix.draw(np.random.default_rng(0))
    ids_a, ids_b = {id(x) for x in a}, {id(x) for x in b}
    assert sum(id(x) in ids_a for x in drawn) == 28
    from_b = [id(x) for x in drawn if id(x) in ids_b]
    assert len(from_b) == 82 and set(from_b) == ids_b  # b repeats: 8 whole passes + 2
    assert len(set(id(x) for x in drawn if id(x) in ids_a)) == 28  # a: no repeats
    again = mix.draw(np.random.default_rng(0))
    assert [id(x) for x in again] == [id(x) for x in drawn]  # seeded
    assert Mixture([Source("a", a, 2.0)], epoch_size=7).counts() == [7]  # type: ignore[arg-type]


def test_mixture_rejects_bad_sources() -> None:
    with pytest.raises(SILMError, match="weight"):
        Mixture([Source("a", [object()], 0.0)])  # type: ignore[list-item]
    with pytest.raises(SILMError, match="no training windows"):
        Mixture([Source("a", [], 1.0)])


def write_kitti(root: Path, seqs: tuple[str, ...], frames: int = 60) -> Path:
    """A KITTI-format drive: a standing ego, a car driving 1 m/s straight ahead (camera z)."""
    for sub in ("calib", "oxts", "label_02"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    calib = [
        "R_rect 1 0 0 0 1 0 0 0 1",
        "Tr_velo_cam 0 -1 0 0 0 0 -1 0 1 0 0 0",  # velodyne x forward -> camera z forward
        "Tr_imu_velo 1 0 0 0 0 1 0 0 0 0 1 0",
    ]
    oxts = " ".join(["49.0 8.4 110.0 0 0 0"] + ["0"] * 24)
    for seq in seqs:
        (root / "calib" / f"{seq}.txt").write_text("\n".join(calib) + "\n")
        (root / "oxts" / f"{seq}.txt").write_text("\n".join([oxts] * frames) + "\n")
        rows = [
            f"{f} 0 Car 0 0 0 0 0 10 10 1.5 1.8 4.0 2.0 1.6 {5 + 0.1 * f:.2f} -1.5707963"
            for f in range(frames)
        ] + [f"{f} -1 DontCare -1 -1 -10 0 0 1 1 -1 -1 -1 -10 -1 -1 -1" for f in range(frames)]
        (root / "label_02" / f"{seq}.txt").write_text("\n".join(rows) + "\n")
    return root


def test_kitti_loader_on_a_synthetic_drive(tmp_path: Path) -> None:
    root = write_kitti(tmp_path / "kitti_tracking", ("0000",))
    scenes = kitti.load_split(root, "train")
    assert len(scenes) == 60 - 50 and all(s.num_agents == 1 and s.scored.all() for s in scenes)
    s = scenes[0]
    # camera z forward = velodyne/IMU x: 1 m/s along x, 0.5 s steps
    assert s.fut_xy[0, -1] - s.xy[0, -1] == pytest.approx([3.0, 0.0], abs=1e-4)
    assert s.yaw[0, -1] == pytest.approx(0.0, abs=1e-6)  # rotation_y -pi/2 faces camera z


def test_cli_trains_on_a_weighted_mixture(tmp_path: Path) -> None:
    root = tmp_path / "data"
    write_apollo_files(
        root / "apolloscape", ["result_9001_1_frame.txt", "result_9060_1_frame.txt"], frames=16
    )
    write_kitti(root / "kitti_tracking", ("0000", "0001"))
    out = tmp_path / "m.pt"
    args = [
        "train",
        "--dataset",
        "apolloscape,kitti",
        "--dataset-weights",
        "1,2",
        "--data",
        str(root),
        "--out",
        str(out),
        "--epochs",
        "1",
    ]
    assert main(args) == 0
    _, meta = load_checkpoint(out)
    assert meta["dataset"] == "apolloscape,kitti"
    names = [s["name"] for s in meta["sources"]]
    assert names == ["apolloscape", "kitti"] and [s["weight"] for s in meta["sources"]] == [1, 2]
    drawn = [s["drawn_per_epoch"] for s in meta["sources"]]
    assert sum(drawn) == sum(s["train_windows"] for s in meta["sources"])
    assert drawn[1] == pytest.approx(2 * drawn[0], abs=1)
    # one folder per dataset works too; a mismatch of counts or timing is a usage error
    per = ["--data", str(root / "apolloscape"), "--data", str(root / "kitti_tracking")]
    assert main([*args[:5], *per, "--out", str(out), "--epochs", "1"]) == 0
    bad = ["train", "--dataset", "apolloscape,ethucy", "--data", str(root), "--out", str(out)]
    assert main(bad) == 2
    assert main([*args[:3], "--dataset-weights", "1", *args[5:]]) == 2
