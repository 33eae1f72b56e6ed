"""``silm eval`` and ``silm bench latency`` end to end on tiny inputs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from silm.checkpoint import save_checkpoint
from silm.cli import main
from silm.config import SILMConfig
from silm.model import SILM


def _apollo_dir(tmp_path: Path) -> Path:
    rows = []
    for f in range(14):
        rows.append(f"{f} 1 1 {f * 1.0:.3f} 0.0 0.0 4.0 2.0 1.5 0.0")
        rows.append(f"{f} 2 3 5.0 {f * 0.5:.3f} 0.0 0.5 0.5 1.7 0.0")
        rows.append(f"{f} 3 4 -5.0 {-f * 1.5:.3f} 0.0 1.8 0.6 1.6 0.0")
    d = tmp_path / "apollo"
    d.mkdir()
    (d / "result_9060_1_frame.txt").write_text("\n".join(rows) + "\n")
    return d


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
    assert {r["method"] for r in rows} == {"SILM", "SILM without SI", "constant velocity"}
    assert all(r["median_ms"] > 0 for r in rows)
