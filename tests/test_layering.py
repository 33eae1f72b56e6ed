"""The rooms import one way: tracking <- silm (types only) <- replay; nobody imports replay."""

from __future__ import annotations

import ast
from collections.abc import Sequence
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
    bad = [
        (p, n)
        for room in ("tracking", "silm")
        for p, n in _project_imports(room)
        if n.split(".")[0] == "replay"
    ]
    for path in sorted((ROOT / "bench").rglob("*.py")):
        del path  # bench scripts are tools, they may drive replay
    assert bad == []


def test_layering_check_can_fail(tmp_path: Path) -> None:
    bad = tmp_path / "x.py"
    bad.write_text("from replay.pipeline import run\nimport tracking.tracker\n")
    assert "replay.pipeline" in _imports(bad)
    assert "tracking.tracker" in _imports(bad)


# ------------------------------------------------------------------ no circles of imports
# Circles known and being removed: one allowed here may shrink, never grow; any other fails,
# and so does an entry whose circle is gone. (The last entry, issue #20's
# replay.pipeline.emit / loop / run, went with 7502139: "issue #20: being removed; delete this
# entry when it is".)
_OPEN_CIRCLES: tuple[frozenset[str], ...] = ()


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _module_graph(root: Path = ROOT, rooms: Sequence[str] = ROOMS) -> dict[str, set[str]]:
    """Project module -> the project modules it imports (package ``__init__`` modules too).

    Every import counts: module level, in a function, under ``TYPE_CHECKING``.
    ``from a.b import c`` imports ``a.b`` and, where it is a module, ``a.b.c``. An import
    of a package the module is in (its own ``__init__`` or one above) is left out.
    """
    files = {
        _module_name(p, root): p for room in rooms for p in sorted((root / room).rglob("*.py"))
    }
    graph: dict[str, set[str]] = {}
    for name, path in files.items():
        targets = set()
        for imported in _imports(path):
            module = imported
            while module and module not in files:  # "pkg.mod.Name" -> "pkg.mod"
                module = module.rpartition(".")[0]
            if module and module != name and not name.startswith(module + "."):
                targets.add(module)
        graph[name] = targets
    return graph


def _circles(graph: dict[str, set[str]]) -> list[tuple[str, ...]]:
    """The import circles: strongly connected sets of two or more modules (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[tuple[str, ...]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            members = []
            while not members or members[-1] != v:
                members.append(stack.pop())
            if len(members) > 1:
                out.append(tuple(sorted(members)))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def _unexpected_circles(
    graph: dict[str, set[str]], allowed: Sequence[frozenset[str]] = _OPEN_CIRCLES
) -> list[tuple[str, ...]]:
    return [c for c in _circles(graph) if not any(set(c) <= a for a in allowed)]


def test_no_import_circles() -> None:
    assert _unexpected_circles(_module_graph()) == []


def test_open_circles_are_still_open() -> None:
    circles = [set(c) for c in _circles(_module_graph())]
    assert [sorted(a) for a in _OPEN_CIRCLES if not any(c <= a for c in circles)] == []


def test_import_circle_check_can_fail(tmp_path: Path) -> None:
    assert _circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [("a", "b", "c")]
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("from pkg.base import Base\n")
    (pkg / "base.py").write_text("class Base:\n    pass\n")
    (pkg / "own.py").write_text("from pkg import Base\n")  # its own package: fine
    (pkg / "x.py").write_text("def f():\n    from pkg.y import g\n    return g\n")
    (pkg / "y.py").write_text(
        "from typing import TYPE_CHECKING\n\nif TYPE_CHECKING:\n"
        "    import pkg.x\n\n\ndef g():\n    pass\n"
    )
    graph = _module_graph(tmp_path, ("pkg",))
    assert graph["pkg.own"] == set()
    assert _unexpected_circles(graph) == [("pkg.x", "pkg.y")]
    assert _unexpected_circles(graph, (frozenset({"pkg.x", "pkg.y", "pkg.base"}),)) == []
    # an open circle that grows is a new one
    graph["pkg.base"] = {"pkg.x"}
    graph["pkg.y"].add("pkg.base")
    assert _unexpected_circles(graph, (frozenset({"pkg.x", "pkg.y"}),)) == [
        ("pkg.base", "pkg.x", "pkg.y")
    ]


# ------------------------------------------------------------------ no arrow up inside replay
# replay's rooms from low to high: a module imports its own room, lower rooms and the base
# modules, never a higher room. ``replay.view`` (an augmented log read back into columns, and
# the Rerun logging of them) sits below ``replay.score``, whose horizon errors are measured on
# those columns (``replay.score.horizon`` reads the log with ``replay.view.reader``).
REPLAY_ROOMS = (
    "replay.msgs",
    "replay.sources",
    "replay.decode",
    "replay.encode",
    "replay.sinks",
    "replay.pipeline",
    "replay.view",
    "replay.score",
    "replay.generate",
    "replay.commands",
    "replay.cli",
)
REPLAY_BASE = {"replay", "replay.json_safe"}  # anyone may import these; they import no room


def _room(module: str) -> str:
    return ".".join(module.split(".")[:2])


def _arrows_up(graph: dict[str, set[str]]) -> list[tuple[str, str]]:
    """(importer, imported) pairs inside replay that go from a lower room to a higher one;
    a module in no room of :data:`REPLAY_ROOMS` is paired with ``"?"``."""
    rank = {room: i for i, room in enumerate(REPLAY_ROOMS)}
    bad = []
    for src in sorted(m for m in graph if m.split(".")[0] == "replay"):
        if src not in REPLAY_BASE and _room(src) not in rank:
            bad.append((src, "?"))
            continue
        for dst in sorted(graph[src]):
            if dst.split(".")[0] != "replay" or dst in REPLAY_BASE or _room(dst) == _room(src):
                continue
            if src in REPLAY_BASE or rank.get(_room(dst), -1) > rank[_room(src)]:
                bad.append((src, dst))
    return bad


def test_no_arrow_up_inside_replay() -> None:
    assert _arrows_up(_module_graph()) == []


def test_arrow_up_check_can_fail() -> None:
    graph = {
        "replay.encode.fast": {"replay.pipeline.scores", "replay.encode.records"},
        "replay.encode.records": set(),
        "replay.pipeline.scores": {"replay.encode.records", "replay.json_safe", "tracking.types"},
        "replay.json_safe": {"replay.msgs"},
        "replay.cellar": set(),
    }
    assert _arrows_up(graph) == [
        ("replay.cellar", "?"),
        ("replay.encode.fast", "replay.pipeline.scores"),
        ("replay.json_safe", "replay.msgs"),
    ]


# ------------------------------------------------------------------ files under 400 lines
MAX_LINES = 400
# issue #20: to be split. The files outside tests/ over 400 lines today (after ruff format,
# which the house style now runs), at their line counts: none may grow, no other file may pass
# 400; delete an entry when its file is split.
_OVER_400 = {
    "bench/compare_outputs.py": 475,
    "bench/fuzz.py": 704,
    "bench/real_logs.py": 627,
    "bench/replay_throughput.py": 700,
    "bench/tracking_kitti.py": 653,
}
_NOT_SOURCE = {"tests", "build", "dist", "runs", "out"}


def _python_files(root: Path) -> list[Path]:
    """The project's Python files outside tests/ (and outside hidden and build folders)."""
    out = []
    for top in sorted(root.iterdir()):
        if top.name.startswith(".") or top.name in _NOT_SOURCE or top.name.endswith(".egg-info"):
            continue
        if top.is_dir():
            out.extend(sorted(top.rglob("*.py")))
        elif top.suffix == ".py":
            out.append(top)
    return out


def _too_long(root: Path, allowed: dict[str, int]) -> list[str]:
    bad = []
    for path in _python_files(root):
        rel = path.relative_to(root).as_posix()
        n = len(path.read_text().splitlines())
        if n > allowed.get(rel, MAX_LINES):
            limit = f"allowed {allowed[rel]} until it is split" if rel in allowed else MAX_LINES
            bad.append(f"{rel}: {n} lines ({limit})")
    return bad


def test_files_under_400_lines() -> None:
    assert _too_long(ROOT, _OVER_400) == []


def test_line_check_can_fail(tmp_path: Path) -> None:
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "long.py").write_text("x = 1\n" * 401)
    (tmp_path / "pkg" / "old.py").write_text("x = 1\n" * 451)
    (tmp_path / "pkg" / "short.py").write_text("x = 1\n" * 400)
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "test_long.py").write_text("x = 1\n" * 900)
    assert _too_long(tmp_path, {"pkg/old.py": 451}) == ["pkg/long.py: 401 lines (400)"]
    assert _too_long(tmp_path, {"pkg/old.py": 450, "pkg/long.py": 401}) == [
        "pkg/old.py: 451 lines (allowed 450 until it is split)"
    ]


# -- in-function imports ---------------------------------------------------------------------
def _import_groups(fn: ast.AST) -> list[list[ast.stmt]]:
    """Runs of consecutive import statements in the bodies of ``fn`` (and of its blocks)."""
    groups: list[list[ast.stmt]] = []
    for node in ast.walk(fn):
        for field in ("body", "orelse", "finalbody", "handlers"):
            block = getattr(node, field, None)
            if not isinstance(block, list):  # a lambda's or an if-expression's body
                continue
            cur: list[ast.stmt] = []
            for stmt in block:
                if isinstance(stmt, (ast.Import, ast.ImportFrom)):
                    cur.append(stmt)
                    continue
                if cur:
                    groups.append(cur)
                cur = []
            if cur:
                groups.append(cur)
    return groups


def _undeclared_deferrals(root: Path = ROOT, rooms: Sequence[str] = ROOMS) -> list[str]:
    """Imports of project code inside a function whose run of imports (or the three lines
    above it) does not say ``deferred`` and why (the rule: only a heavy dependency is)."""
    out = []
    for room in rooms:
        for path in sorted((root / room).rglob("*.py")):
            lines = path.read_text().splitlines()
            tree = ast.parse("\n".join(lines), filename=str(path))
            for fn in ast.walk(tree):
                if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    continue
                for group in _import_groups(fn):
                    names = [
                        n
                        for st in group
                        for n in (
                            [a.name for a in st.names]
                            if isinstance(st, ast.Import)
                            else [st.module or ""]
                        )
                    ]
                    if not any(n.split(".")[0] in rooms for n in names):
                        continue
                    lo, hi = group[0].lineno, group[-1].end_lineno or group[-1].lineno
                    if not any("deferred" in line for line in lines[max(0, lo - 4) : hi]):
                        first = next(n for n in names if n.split(".")[0] in rooms)
                        out.append(f"{path.relative_to(root)}:{lo}: {first}")
    return sorted(set(out))


def test_in_function_imports_of_project_code_say_why() -> None:
    assert _undeclared_deferrals() == []


def test_deferral_check_can_fail(tmp_path: Path) -> None:
    (tmp_path / "replay").mkdir()
    (tmp_path / "replay" / "m.py").write_text(
        "def f():\n    from replay import x\n\n\ndef g():\n"
        "    from replay import y  # deferred: torch\n"
    )
    assert _undeclared_deferrals(tmp_path, ("replay",)) == ["replay/m.py:2: replay"]
