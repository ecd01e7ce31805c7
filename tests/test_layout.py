"""The package's shape: layers import only downwards, the world knows nothing of SB3, commands
are thin and answer --help, and ruff alone owns the layout (no format-skip markers)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "intersection_adapt"
LAYERS = {"world": 0, "agents": 1, "harness": 2, "analysis": 3}
COMMANDS = (
    "adapt",
    "train",
    "evaluate",
    "record",
    "bench",
    "study",
    "report",
    "compare",
    "calibrate",
)
MAX_COMMAND_LINES = 80


def _imports(path: Path) -> list[str]:
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            out.append(node.module)
        elif isinstance(node, ast.Import):
            out += [a.name for a in node.names]
    return out


def test_layers_import_only_downwards_and_the_world_has_no_sb3() -> None:
    checked = 0
    for layer, rank in LAYERS.items():
        for path in (PACKAGE / layer).glob("*.py"):
            for module in _imports(path):
                parts = module.split(".")
                if parts[0] == "intersection_adapt" and len(parts) > 1 and parts[1] in LAYERS:
                    assert LAYERS[parts[1]] <= rank, f"{path.name} ({layer}) imports {module}"
                if layer == "world":
                    assert parts[0] != "stable_baselines3", f"world/{path.name} imports SB3"
            checked += 1
    assert checked >= 20


def test_no_layer_imports_a_command() -> None:
    for path in PACKAGE.rglob("*.py"):
        if path.parent == PACKAGE:
            continue
        for module in _imports(path):
            assert module not in {f"intersection_adapt.{c}" for c in COMMANDS}, (path, module)


@pytest.mark.parametrize("command", COMMANDS)
def test_commands_are_thin_and_answer_help(command) -> None:
    lines = (PACKAGE / f"{command}.py").read_text().count("\n")
    assert lines <= MAX_COMMAND_LINES, f"{command}.py has {lines} lines"
    res = subprocess.run(
        [sys.executable, "-m", f"intersection_adapt.{command}", "--help"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert res.returncode == 0 and "usage:" in res.stdout, res.stderr


def test_ruff_owns_the_layout() -> None:
    for folder in ("intersection_adapt", "grid", "tests"):
        for path in (ROOT / folder).rglob("*.py"):
            assert "fmt: " + "skip" not in path.read_text(), path


def test_readme_is_short_and_its_claims_table_is_generated() -> None:
    readme = (ROOT / "README.md").read_text()
    assert len(readme.encode()) < 10_000
    start, end = readme.index("<!-- claims:start -->"), readme.index("<!-- claims:end -->")
    table = readme[start:end]
    assert table.count("\n| ") >= 15 and "**holds**" in table
    report = (ROOT / "results" / "REPORT.md").read_text()
    for row in table.splitlines()[3:]:  # the README's rows are the report's rows
        assert row in report
    for doc in ("grid.md", "crossing.md", "design.md", "reliability.md"):
        assert f"docs/{doc}" in readme and (ROOT / "docs" / doc).is_file()
