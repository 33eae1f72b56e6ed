"""bench/compare_outputs.py: the repo against itself is identical (exit 0); a changed
``/silm/`` message or a run option that changes the predictions is a difference (exit 1)
that names the channel. CV model on ``fixtures/intersection.mcap`` only (no KITTI logs)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

ROOT = Path(__file__).resolve().parents[1]
LOG = "intersection.mcap"


def _bench() -> ModuleType:
    path = ROOT / "bench" / "compare_outputs.py"
    spec = importlib.util.spec_from_file_location("compare_outputs", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["compare_outputs"] = mod
    spec.loader.exec_module(mod)
    return mod


bench = _bench()
pytestmark = pytest.mark.skipif(
    not (ROOT / "fixtures" / LOG).exists(), reason="fixtures/ not generated"
)


@pytest.fixture(scope="module")
def same(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, Path]:
    """The comparison of the repo against itself: its exit code and work directory."""
    work = tmp_path_factory.mktemp("compare")
    rc = bench.main(
        [
            "--baseline-src",
            str(ROOT),
            "--candidate-src",
            str(ROOT),
            "--models",
            "cv",
            "--logs",
            LOG,
            "--jobs",
            "2",
            "--out",
            str(work),
        ]
    )
    return rc, work


def _output(work: Path, side: str) -> Path:
    return work / side / "cv" / f"{LOG}.silm.mcap"


def _patched_copy(src: Path, dst: Path, topic: str, index: int) -> None:
    """``src`` rewritten record for record, one byte of ``topic``'s ``index``-th message flipped."""
    with src.open("rb") as f, dst.open("wb") as g:
        reader = make_reader(f)
        writer = Writer(g)
        writer.start(profile="ros2", library="test")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        seen = 0
        for schema, channel, m in reader.iter_messages(log_time_order=False):
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(
                    schema.name, schema.encoding, schema.data
                )
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic,
                    channel.message_encoding,
                    schemas.get(channel.schema_id, 0),
                    dict(channel.metadata),
                )
            data = m.data
            if channel.topic == topic:
                if seen == index:
                    data = data[:-1] + bytes([data[-1] ^ 0xFF])
                seen += 1
            writer.add_message(channels[channel.id], m.log_time, data, m.publish_time, m.sequence)
        for r in reader.iter_metadata():
            writer.add_metadata(r.name, dict(r.metadata))
        writer.finish()


def test_repo_against_itself_is_identical(
    same: tuple[int, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    rc, work = same
    assert rc == 0, capsys.readouterr().out
    comp = bench.compare_outputs(_output(work, "baseline"), _output(work, "candidate"))
    assert comp.identical
    assert comp.counts["/silm/predictions"][0] > 0
    assert comp.counts["/silm/predictions"][0] == comp.counts["/silm/predictions"][1]


def test_a_changed_prediction_is_found(same: tuple[int, Path], tmp_path: Path) -> None:
    _, work = same
    patched = tmp_path / "patched.mcap"
    _patched_copy(_output(work, "candidate"), patched, "/silm/predictions", 3)
    comp = bench.compare_outputs(_output(work, "baseline"), patched)
    assert not comp.identical
    assert comp.differences == [bench.Difference("/silm/predictions", 3, "data")]


def test_a_run_option_that_changes_predictions_fails(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The candidate side runs with ``--min-score 0.9``: fewer detections, other tracks."""
    real = bench.run_replay

    def run_replay(tree: Path, case: Any, model: str, output: Path, *rest: Any) -> Any:
        if "candidate" in output.parts:
            case = case._replace(options=(*case.options, "--min-score", "0.9"))
        return real(tree, case, model, output, *rest)

    monkeypatch.setattr(bench, "run_replay", run_replay)
    rc = bench.main(["--self-check", "--models", "cv", "--logs", LOG, "--jobs", "2"])
    out = capsys.readouterr().out
    assert rc == 1, out
    row = next(line for line in out.splitlines() if line.startswith(f"| {LOG} |"))
    assert "| NO | /silm/tracks" in row
