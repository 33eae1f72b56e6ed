"""The rooms import one way: tracking <- silm (types only) <- replay; nobody imports replay."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ROOMS = ("tracking", "silm", "replay")
# tracking modules that silm may import: the plain types and keypoint geometry.
TRACKING_TYPES = {"tracking", "tracking.types", "tracking.keypoints"}


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.extend(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.append(node.module)
            names.extend(f"{node.module}.{alias.name}" for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level > 0:
            pytest.fail(f"{path}: relative import; use absolute imports so the layering is visible")
    return names


def _project_imports(room: str) -> list[tuple[Path, str]]:
    out = []
    for path in sorted((ROOT / room).rglob("*.py")):
        for name in _imports(path):
            top = name.split(".")[0]
            if top in ROOMS and top != room:
                out.append((path.relative_to(ROOT), name))
    return out


def _module_exists(name: str) -> bool:
    parts = name.split(".")
    return (ROOT.joinpath(*parts).with_suffix(".py")).exists() or (
        ROOT.joinpath(*parts) / "__init__.py"
    ).exists()


def test_tracking_imports_no_project_code() -> None:
    assert _project_imports("tracking") == []


def test_silm_imports_only_tracking_types() -> None:
    bad = []
    for path, name in _project_imports("silm"):
        # "from tracking.types import AgentClass" yields both "tracking.types" and
        # "tracking.types.AgentClass"; judge the module part only.
        module = name if _module_exists(name) else name.rsplit(".", 1)[0]
        if module not in TRACKING_TYPES:
            bad.append((path, name))
    assert bad == []


def test_nothing_imports_replay() -> None:
    bad = [(p, n) for room in ("tracking", "silm") for p, n in _project_imports(room)
           if n.split(".")[0] == "replay"]
    for path in sorted((ROOT / "bench").rglob("*.py")):
        del path  # bench scripts are tools, they may drive replay
    assert bad == []


def test_layering_check_can_fail(tmp_path: Path) -> None:
    bad = tmp_path / "x.py"
    bad.write_text("from replay.pipeline import run\nimport tracking.tracker\n")
    assert "replay.pipeline" in _imports(bad)
    assert "tracking.tracker" in _imports(bad)
