"""``silm eval`` and ``silm bench latency`` end to end on tiny inputs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from silmhelpers import write_apollo_files

from silm.checkpoint import save_checkpoint
from silm.cli import main
from silm.config import SILMConfig
from silm.model import SILM


def _apollo_dir(tmp_path: Path) -> Path:
    return write_apollo_files(tmp_path / "apollo", ["result_9060_1_frame.txt"], frames=14)


def test_eval_json_has_all_rows(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    torch.manual_seed(0)
    ck, nosi = tmp_path / "a.pt", tmp_path / "b.pt"
    save_checkpoint(ck, SILM(SILMConfig()))
    save_checkpoint(nosi, SILM(SILMConfig(use_si=False)))
    data = _apollo_dir(tmp_path)
    args = [
        "eval",
        "--dataset",
        "apolloscape",
        "--data",
        str(data),
        "--json",
        "--checkpoint",
        str(ck),
        "--nosi-checkpoint",
        str(nosi),
    ]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    rows = out["results"]
    assert list(rows) == [
        "constant velocity",
        "multimodal CV (6 modes)",
        "Kalman CV",
        "SILM without SI",
        "SILM",
    ]
    assert rows["constant velocity"]["minFDE"] < 1e-3  # straight lines
    assert rows["SILM"]["count"] == 3 * 4 and set(rows["SILM"]["per_class"]) == {
        "vehicle",
        "pedestrian",
        "cyclist",
    }
    assert rows["SILM"]["WSFDE"] == rows["SILM"]["WSFDE"]  # not NaN: all classes present


def test_eval_bad_data_is_exit_2(tmp_path: Path) -> None:
    assert main(["eval", "--dataset", "apolloscape", "--data", str(tmp_path)]) == 2


def test_bench_latency_json(capsys: pytest.CaptureFixture[str]) -> None:
    args = [
        "bench",
        "latency",
        "--agents",
        "4",
        "--threads",
        "1",
        "--settings",
        "2Hz",
        "--calls",
        "2",
        "--warmup",
        "1",
        "--json",
    ]
    assert main(args) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["method"] for r in rows} == {
        "SILM",
        "SILM without SI",
        "SILM (traced)",
        "SILM without SI (traced)",
        "constant velocity",
    }
    traced = next(r for r in rows if r["method"] == "SILM (traced)")
    assert traced["params"] == next(r for r in rows if r["method"] == "SILM")["params"]
    assert all(r["median_ms"] > 0 for r in rows)
