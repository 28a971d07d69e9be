"""The direction of dependencies (DESIGN.md section 6): cli -> pipeline -> (report, io) ->
(identify, replay, sim) -> core -> model; a result's ``plot()`` may import report lazily."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "quadlog"


def _imports(path: Path) -> list[tuple[str, bool]]:
    """Every ``quadlog.*`` module a file imports, and whether at module level (a
    ``TYPE_CHECKING`` block counts as module level)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out: list[tuple[str, bool]] = []

    def visit(node: ast.AST, top: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.Import):
                out.extend((a.name, top) for a in child.names if a.name.startswith("quadlog"))
            elif isinstance(child, ast.ImportFrom) and (child.module or "").startswith("quadlog"):
                out.append((str(child.module), top))
            inner = top and not isinstance(
                child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda
            )
            visit(child, inner)

    visit(tree, True)
    return out


def _files(sub: str) -> list[Path]:
    return sorted((PKG / sub).rglob("*.py"))


@pytest.mark.parametrize("upper", ["quadlog.pipeline", "quadlog.batch", "quadlog.cli"])
def test_report_imports_nothing_from_pipeline_or_cli(upper):
    for f in _files("report"):
        for mod, _ in _imports(f):
            assert not (mod == upper or mod.startswith(upper + ".")), (f, mod)


def test_report_and_replay_do_not_import_each_other_at_module_level():
    for f in _files("report"):
        assert not any(m.startswith("quadlog.replay") for m, _ in _imports(f)), f
    for f in _files("replay"):
        assert not any(m.startswith("quadlog.report") and top for m, top in _imports(f)), f


def test_nothing_below_pipeline_imports_it():
    for sub in ("core", "model", "io", "identify", "replay", "sim", "report"):
        for f in _files(sub):
            for mod, _ in _imports(f):
                assert not mod.startswith(("quadlog.pipeline", "quadlog.cli")), (f, mod)


def test_the_wind_stage_numbers_are_pure():
    assert _imports(PKG / "sim" / "wind_stats.py") == []
