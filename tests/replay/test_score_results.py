"""Results: weighted totals by hand, table and journal round trips, resume plan, report."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

import pytest

from replay.score.batch import plan
from replay.score.discovery import discover_logs
from replay.score.jobs import ClassStat, HorizonStat, LogResult, ScoreConfig
from replay.score.report import render_report, write_report
from replay.score.results import Journal, read_table, summary, totals, write_summary, write_table


def _result(
    name: str,
    scored: int,
    ade: float,
    fde: float,
    mr: float,
    classes: dict[str, tuple[int, float, float, float]],
    status: str = "ok",
    model: str = "silm",
    augmented: str = "",
) -> LogResult:
    return LogResult(
        name=name,
        paths=(f"/a/{name}",),
        input_hash=f"h-{name}",
        model=model,
        config_hash="c1",
        status=status,
        error="" if status == "ok" else "CorruptLogError: truncated",
        duration_s=1.5,
        log_duration_s=20.0,
        predicted=scored + 3,
        augmented_path=augmented,
        overall=ClassStat("all", scored, ade, fde, mr) if status == "ok" else None,
        per_class=tuple(ClassStat(k, *v) for k, v in classes.items()) if status == "ok" else (),
        horizons=(HorizonStat(0.5, scored, ade / 2), HorizonStat(1.0, scored, ade))
        if status == "ok"
        else (),
    )


@pytest.fixture
def results() -> list[LogResult]:
    return [
        _result(
            "a.mcap",
            10,
            1.0,
            2.0,
            0.2,
            {"vehicle": (8, 0.5, 1.0, 0.0), "pedestrian": (2, 3.0, 6.0, 1.0)},
        ),
        _result("broken.mcap", 0, 0.0, 0.0, 0.0, {}, status="failed"),
        _result("b.mcap", 30, 2.0, 4.0, 0.5, {"vehicle": (30, 2.0, 4.0, 0.5)}),
    ]


def test_totals_weight_by_scored_agents_not_logs(results: list[LogResult]) -> None:
    t = totals(results)
    # by hand: (10*1.0 + 30*2.0) / 40; a mean over logs would give 1.5
    assert t["all"]["scored"] == 40
    assert t["all"]["min_ade_m"] == pytest.approx(70 / 40)
    assert t["all"]["min_fde_m"] == pytest.approx((10 * 2.0 + 30 * 4.0) / 40)
    assert t["all"]["miss_rate"] == pytest.approx((10 * 0.2 + 30 * 0.5) / 40)
    assert t["vehicle"]["scored"] == 38
    assert t["vehicle"]["min_fde_m"] == pytest.approx((8 * 1.0 + 30 * 4.0) / 38)
    assert t["pedestrian"] == pytest.approx(
        {"scored": 2, "min_ade_m": 3.0, "min_fde_m": 6.0, "miss_rate": 1.0}
    )
    assert list(t) == ["all", "vehicle", "pedestrian"]
    s = summary(results)
    assert (s["logs"], s["ok"], s["failed"]) == (3, 2, 1)
    assert s["horizons"] == [
        {"horizon_s": 0.5, "scored": 40, "mean_de_m": pytest.approx(0.875)},
        {"horizon_s": 1.0, "scored": 40, "mean_de_m": pytest.approx(1.75)},
    ]


def test_table_has_log_class_and_horizon_rows(tmp_path: Path, results: list[LogResult]) -> None:
    path = write_table(results, tmp_path)
    assert path.name == "results.parquet"
    t = read_table(tmp_path)
    assert len([r for r in t if r["kind"] == "log"]) == 3
    assert {r["agent_class"] for r in t if r["kind"] == "class"} == {"vehicle", "pedestrian"}
    (a,) = [
        r
        for r in t
        if r["log"] == "a.mcap" and r["kind"] == "class" and r["agent_class"] == "pedestrian"
    ]
    assert a["scored"] == 2 and a["min_fde_m"] == pytest.approx(6.0)
    (failed,) = [r for r in t if r["log"] == "broken.mcap"]
    assert failed["status"] == "failed" and "truncated" in failed["error"]
    assert {"model", "config_hash", "input_hash", "duration_s"} <= set(t[0])
    horizon = [r for r in t if r["kind"] == "horizon" and r["log"] == "b.mcap"]
    assert [r["horizon_s"] for r in horizon] == [0.5, 1.0]


def test_csv_fallback_reads_back_the_same_rows(tmp_path: Path, results: list[LogResult]) -> None:
    from replay.score.results import _write_csv, rows

    (tmp_path / "pq").mkdir()
    (tmp_path / "csv").mkdir()
    write_table(results, tmp_path / "pq")
    _write_csv(rows(results), tmp_path / "csv" / "results.csv")
    a, b = read_table(tmp_path / "pq"), read_table(tmp_path / "csv")
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x.keys() == y.keys()
        for k in x:
            if isinstance(x[k], float) and math.isnan(x[k]):
                assert math.isnan(y[k])
            else:
                assert x[k] == pytest.approx(y[k]) if isinstance(x[k], float) else x[k] == y[k]


def test_journal_round_trip_ignores_a_torn_line(tmp_path: Path, results: list[LogResult]) -> None:
    j = Journal(tmp_path)
    for r in results:
        j.append(r)
    with j.path.open("a") as f:
        f.write('{"name": "half')
    back = j.load()
    assert [r.name for r in back] == [r.name for r in results]
    assert back[0].per_class == results[0].per_class
    assert back[0].horizons == results[0].horizons


def test_plan_skips_same_input_model_and_config(tmp_path: Path) -> None:
    for name in ("x.mcap", "y.mcap", "z.mcap"):
        (tmp_path / name).write_bytes(b"\x89MCAP0\r\n" + name.encode())
    refs = discover_logs([tmp_path])
    cfg = ScoreConfig(model="cv")
    jobs, _ = plan(refs, cfg, [])
    assert len(jobs) == 3
    done = [
        LogResult(
            name=j.ref.name,
            paths=(),
            input_hash=j.input_hash,
            model="cv",
            config_hash=j.config_hash,
            status="ok",
        )
        for j in jobs[:2]
    ]
    done[1] = dataclasses.replace(done[1], status="failed")
    again, kept = plan(refs, cfg, done)
    assert [j.ref.name for j in again] == ["y.mcap", "z.mcap"]  # failed logs are retried
    assert list(kept) == ["x.mcap"]
    other_model, _ = plan(refs, ScoreConfig(model="silm"), done)
    assert len(other_model) == 3
    (tmp_path / "x.mcap").write_bytes(b"\x89MCAP0\r\nchanged")
    changed, _ = plan(discover_logs([tmp_path]), cfg, done)
    assert "x.mcap" in [j.ref.name for j in changed]


def _write_run(out: Path, results: list[LogResult], model: str) -> None:
    out.mkdir(parents=True, exist_ok=True)
    write_table(results, out)
    write_summary(
        summary(
            results,
            model=model,
            config_hash="c1",
            executor="local",
            workers=2,
            skipped=0,
            wall_s=3.0,
        ),
        out,
    )


def test_report_contents_and_compare(tmp_path: Path, results: list[LogResult]) -> None:
    aug = tmp_path / "logs" / "b.silm.mcap"
    results[2] = _result(
        "b.mcap", 30, 2.0, 4.0, 0.5, {"vehicle": (30, 2.0, 4.0, 0.5)}, augmented=str(aug)
    )
    _write_run(tmp_path / "silm", results, "silm")
    cv = [
        _result("a.mcap", 10, 2.0, 5.0, 0.6, {"vehicle": (10, 2.0, 5.0, 0.6)}, model="cv"),
        _result("b.mcap", 30, 3.0, 6.0, 0.7, {"vehicle": (30, 3.0, 6.0, 0.7)}, model="cv"),
    ]
    _write_run(tmp_path / "cv", cv, "cv")
    path = write_report(tmp_path / "silm", compare=tmp_path / "cv")
    text = path.read_text()
    assert text.count("<svg") == 2
    assert "Error vs. prediction horizon" in text and "Distribution of per-log minFDE" in text
    assert "1.750" in text  # weighted total minADE
    assert "other (cv)" in text
    # delta of the weighted totals: silm minFDE 3.5 vs cv (10*5 + 30*6)/40 = 5.75
    assert "-2.250" in text
    assert "href='../logs/b.silm.mcap'" in text
    assert "CorruptLogError: truncated" in text
    worst = text[text.index("Worst") : text.index("Failed logs")]
    assert worst.index("b.mcap") < worst.index("a.mcap")  # sorted by minFDE, worst first
    # self-contained: no scripts, no external resources
    assert "<script" not in text and "<link" not in text
    assert not re.search(r"(src|href)=['\"]https?:", text)
    alone = render_report(tmp_path / "silm")
    assert "other (cv)" not in alone and alone.count("<svg") == 2
    json.loads((tmp_path / "silm" / "summary.json").read_text())


def test_config_hash_keys_on_the_package_version_and_default_options(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A new release scores anew; an option given at its default is the same key."""
    from replay.pipeline.config import DEFAULT_MIN_SCORE
    from replay.score import jobs

    cfg = jobs.ScoreConfig(model="cv")
    same = jobs.ScoreConfig(model="cv", run_options=(("min_score", DEFAULT_MIN_SCORE),))
    assert cfg.config_hash() == same.config_hash()
    before = cfg.config_hash()
    monkeypatch.setattr(jobs, "_package_version", lambda: "9.9.9")
    assert cfg.config_hash() != before
