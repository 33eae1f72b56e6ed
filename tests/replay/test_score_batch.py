"""replay score end to end on generated logs: failures, resume, totals, Ctrl-C, local == Ray."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

from replay.cli import main as cli
from replay.generate.scenario import ScenarioConfig, generate
from replay.generate.writers import write_mcap
from replay.score.batch import BatchConfig, Progress, run_batch
from replay.score.jobs import LogResult, ScoreConfig
from replay.score.results import Journal, read_table


@pytest.fixture(scope="module")
def archive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("archive")
    for i in range(3):
        write_mcap(
            generate(ScenarioConfig(duration_s=6.0, agents=5, seed=10 + i)), root / f"log{i}.mcap"
        )
    # sorts between log0 and log1: a failing log in the middle of the batch
    (root / "log0b_corrupt.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x00garbage" * 64)
    return root


@pytest.fixture(scope="module")
def scored(archive: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int]:
    out = tmp_path_factory.mktemp("out") / "cv"
    logs = out.parent / "logs"
    code = cli(
        [
            "score",
            str(archive),
            "-o",
            str(out),
            "--model",
            "cv",
            "--workers",
            "2",
            "--write-logs",
            str(logs),
        ]
    )
    return out, code


def _results(out: Path) -> dict[str, LogResult]:
    return {r.name: r for r in Journal(out).load()}


def test_failing_log_is_recorded_and_the_batch_goes_on(scored: tuple[Path, int]) -> None:
    out, code = scored
    assert code == 1  # some log failed
    results = _results(out)
    assert sorted(results) == ["log0.mcap", "log0b_corrupt.mcap", "log1.mcap", "log2.mcap"]
    bad = results["log0b_corrupt.mcap"]
    assert bad.status == "failed" and "CorruptLogError" in bad.error
    for name in ("log0.mcap", "log1.mcap", "log2.mcap"):
        r = results[name]
        assert r.status == "ok" and r.overall is not None and r.overall.scored > 0
        assert Path(r.augmented_path).is_file()
        assert r.horizons and r.horizons[-1].horizon_s > r.horizons[0].horizon_s
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["ok"], summary["failed"]) == (3, 1)
    assert (out / "results.parquet").is_file() and (out / "report.html").is_file()


def test_totals_weight_by_scored_agents(scored: tuple[Path, int]) -> None:
    out, _ = scored
    table = read_table(out)
    logs = [r for r in table if r["kind"] == "log" and r["status"] == "ok"]
    n = sum(r["scored"] for r in logs)
    by_hand = sum(r["scored"] * r["min_fde_m"] for r in logs) / n
    totals = json.loads((out / "summary.json").read_text())["totals"]
    assert totals["all"]["scored"] == n
    assert totals["all"]["min_fde_m"] == pytest.approx(by_hand)
    ped = [r for r in table if r["kind"] == "class" and r["agent_class"] == "pedestrian"]
    assert ped  # the generated logs have pedestrians
    by_hand_ped = sum(r["scored"] * r["min_ade_m"] for r in ped) / sum(r["scored"] for r in ped)
    assert totals["pedestrian"]["min_ade_m"] == pytest.approx(by_hand_ped)


def test_rerun_resumes_and_retries_only_the_failed_log(
    archive: Path, scored: tuple[Path, int]
) -> None:
    out, _ = scored
    before = len(Journal(out).load())
    assert cli(["score", str(archive), "-o", str(out), "--model", "cv", "--workers", "1"]) == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["skipped"] == 3 and summary["logs"] == 4
    assert len(Journal(out).load()) == before + 1  # only the corrupt log ran again


class _StopAfterFirst(Progress):
    def update(self, r: LogResult) -> None:
        super().update(r)
        raise KeyboardInterrupt


def test_ctrl_c_keeps_what_finished(archive: Path, tmp_path: Path) -> None:
    cfg = BatchConfig(
        inputs=(archive / "log1.mcap", archive / "log2.mcap"),
        out_dir=tmp_path,
        score=ScoreConfig(model="cv"),
        workers=1,
    )
    outcome = run_batch(cfg, progress=_StopAfterFirst)
    assert outcome.interrupted
    assert len(outcome.results) == 1 and len(Journal(tmp_path).load()) == 1
    assert len([r for r in read_table(tmp_path) if r["kind"] == "log"]) == 1
    assert json.loads((tmp_path / "summary.json").read_text())["interrupted"] is True


def _comparable(r: LogResult) -> tuple[object, ...]:
    def clean(v: float) -> float | None:
        return None if math.isnan(v) else round(v, 9)

    assert r.overall is not None
    return (
        r.name,
        r.status,
        r.input_hash,
        r.config_hash,
        r.overall.scored,
        clean(r.overall.min_fde_m),
        tuple((c.agent_class, c.scored, clean(c.min_ade_m)) for c in r.per_class),
        tuple((h.horizon_s, h.scored, clean(h.mean_de_m)) for h in r.horizons),
    )


def test_ray_executor_gives_the_local_results(
    archive: Path, scored: tuple[Path, int], tmp_path: Path
) -> None:
    pytest.importorskip("ray")
    cfg = BatchConfig(
        inputs=(archive,),
        out_dir=tmp_path,
        score=ScoreConfig(model="cv"),
        executor="ray",
        workers=2,
        report=False,
    )
    outcome = run_batch(cfg)
    import ray

    assert not ray.is_initialized()  # the local cluster it started is shut down
    ray_ok = {r.name: r for r in outcome.results if r.status == "ok"}
    local_ok = {n: r for n, r in _results(scored[0]).items() if r.status == "ok"}
    assert sorted(ray_ok) == sorted(local_ok) == ["log0.mcap", "log1.mcap", "log2.mcap"]
    for name in ray_ok:
        assert _comparable(ray_ok[name]) == _comparable(local_ok[name])
    assert [r.name for r in outcome.failed] == ["log0b_corrupt.mcap"]


def test_report_links_the_worst_logs(scored: tuple[Path, int]) -> None:
    out, _ = scored
    text = (out / "report.html").read_text()
    assert "log0b_corrupt.mcap" in text and "CorruptLogError" in text
    assert ".silm.mcap</a>" in text and text.count("<svg") == 2


def test_report_renders_in_headless_chromium(scored: tuple[Path, int], tmp_path: Path) -> None:
    if shutil.which("chromium") is None and shutil.which("chromium-browser") is None:
        pytest.skip("chromium not installed (apt-get install -y chromium)")
    script = Path(__file__).resolve().parents[2] / "scripts" / "check_report.sh"
    shot = tmp_path / "report.png"
    proc = subprocess.run(
        ["bash", str(script), str(scored[0] / "report.html"), str(shot)],
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert shot.stat().st_size > 10_000


FIXTURES = Path(__file__).resolve().parents[2] / "fixtures"


def test_fixture_archive_all_formats_and_bad_logs(tmp_path: Path) -> None:
    """The committed fixtures: MCAP, rosbag2, ROS 1 scored; empty / truncated / not-a-log fail."""
    if not (FIXTURES / "intersection_ros1.bag").exists():
        pytest.skip("fixtures not generated")
    arch = tmp_path / "archive"
    arch.mkdir()
    for name in (
        "intersection_ros2",
        "intersection_ros1.bag",
        "intersection_vision_msgs.mcap",
        "empty.mcap",
        "not_a_log.mcap",
    ):
        src = FIXTURES / name
        if src.is_dir():
            shutil.copytree(src, arch / name)
        else:
            shutil.copy(src, arch / name)
    out = tmp_path / "out"
    assert (
        cli(
            [
                "score",
                str(arch),
                "-o",
                str(out),
                "--model",
                "cv",
                "--workers",
                "2",
                "--class-map",
                "1=car,2=pedestrian,3=cyclist",
            ]
        )
        == 1
    )
    results = _results(out)
    assert sorted(results) == [
        "empty.mcap",
        "intersection_ros1.bag",
        "intersection_ros2",
        "intersection_vision_msgs.mcap",
        "not_a_log.mcap",
    ]
    for name in ("intersection_ros1.bag", "intersection_ros2", "intersection_vision_msgs.mcap"):
        r = results[name]
        assert r.status == "ok", r.error
        assert r.predicted > 0 and r.overall is not None
    assert results["intersection_ros1.bag"].overall.scored > 0  # type: ignore[union-attr]
    # moving agents reported beside all of them, per class too; overall leaves UNKNOWN out
    names = {c.agent_class: c for c in results["intersection_ros1.bag"].per_class}
    assert {"moving", "moving vehicle", "moving pedestrian"} <= names.keys()
    assert 0 < names["moving"].scored <= results["intersection_ros1.bag"].overall.scored  # type: ignore[union-attr]
    totals = json.loads((out / "summary.json").read_text())["totals"]
    assert "moving" in totals and "moving vehicle" in totals
    assert "moving" in (out / "report.html").read_text()
    assert results["empty.mcap"].status == "failed"
    assert results["not_a_log.mcap"].status == "failed"
    assert "not_a_log.mcap" in results["not_a_log.mcap"].error


@pytest.mark.parametrize(
    ("options", "want"), [((), "thread"), ((("predict_worker", "process"),), "process")]
)
def test_score_jobs_predict_in_a_thread_unless_told(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    options: tuple[tuple[str, object], ...],
    want: str,
) -> None:
    """The pool runs logs side by side: a job's forward passes stay in its own process."""
    import replay.pipeline.run as run_mod
    from replay import ReplayError
    from replay.score.adapter import run_pipeline
    from replay.score.discovery import LogRef
    from replay.score.jobs import LogJob, ScoreConfig

    seen = []

    def fake_run(cfg: Any) -> Any:
        seen.append(cfg.predict_worker)
        raise ReplayError("stop here")

    monkeypatch.setattr(run_mod, "run", fake_run)
    log = tmp_path / "a.mcap"
    log.write_bytes(b"")
    job = LogJob(
        LogRef("a.mcap", (log,), "mcap", 0), "h", ScoreConfig(model="cv", run_options=options), "c"
    )
    with pytest.raises(ReplayError, match="stop here"):
        run_pipeline(job, tmp_path / "out.mcap")
    assert seen == [want]
