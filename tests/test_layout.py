"""The package's shape: every module sits on a layer and imports only from its own layer or
below (imports inside functions included), the domain never imports the command plumbing,
``analysis`` runs no simulator, the vocabularies are spelled only in ``vocab.py``, commands are
thin and answer --help, and ruff alone owns the layout (no format-skip markers)."""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

import pytest

from intersection_adapt.vocab import Backend, BaseKind, BCTarget, Behaviour, FlagMode, Loss, Verdict

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "intersection_adapt"
#: The layers, bottom up. A root module is its own room on its layer; a folder is one room.
LAYERS = {
    "errors": 0,
    "vocab": 0,
    "seeds": 0,
    "atomic": 0,
    "locks": 0,
    "provenance": 0,
    "argtypes": 0,
    "config": 1,
    "records": 1,
    "world": 2,
    "agents": 3,
    "run": 4,
    "studies": 5,
    "analysis": 6,
    "cli": 7,
}
COMMAND_LAYER = 8
MAX_COMMAND_LINES = 80


def _modules() -> list[Path]:
    return sorted(
        p for p in PACKAGE.rglob("*.py") if p.name != "__init__.py" or p.parent != PACKAGE
    )


def _room(path: Path) -> str:
    rel = path.relative_to(PACKAGE)
    return rel.parts[0].removesuffix(".py")


def _is_command(path: Path) -> bool:
    return path.parent == PACKAGE and 'if __name__ == "__main__":' in path.read_text()


COMMANDS = sorted(p.stem for p in _modules() if _is_command(p))


def _rank(path: Path) -> int:
    if _is_command(path):
        return COMMAND_LAYER
    return LAYERS[_room(path)]


def _imports(path: Path) -> list[str]:
    """Every module ``path`` imports, at the top or inside a function (``from X import y``
    counts as X and X.y, so that ``from intersection_adapt import cli`` is seen)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            out.append(node.module)
            out += [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            out += [a.name for a in node.names]
    return out


def _target_rank(module: str) -> int | None:
    parts = module.split(".")
    if parts[0] != "intersection_adapt" or len(parts) < 2:
        return None
    if parts[1] in LAYERS:
        return LAYERS[parts[1]]
    if parts[1] in COMMANDS:
        return COMMAND_LAYER
    return None


def test_every_module_has_a_layer_and_the_commands_are_found() -> None:
    for path in _modules():
        assert _is_command(path) or _room(path) in LAYERS, f"{path.name} has no layer"
    assert {"adapt", "train", "evaluate", "study", "report", "calibrate", "dose", "ship"} <= set(
        COMMANDS
    )
    assert len(COMMANDS) == 16


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_import_runs_back_up_a_layer(path: Path) -> None:
    rank = _rank(path)
    for module in _imports(path):
        target = _target_rank(module)
        if target is not None:
            assert target <= rank, f"{path.relative_to(ROOT)} (layer {rank}) imports {module}"


def test_no_domain_module_imports_the_command_plumbing() -> None:
    checked = 0
    for path in _modules():
        if _rank(path) < LAYERS["cli"]:
            checked += 1
            for module in _imports(path):
                assert not module.startswith("intersection_adapt.cli"), (path, module)
    assert checked >= 45


#: What the analysis never imports: the simulator, the learners, runs and studies. It reads
#: what they wrote, through ``records``.
NOT_IN_ANALYSIS = (
    *(f"intersection_adapt.{room}" for room in ("world", "agents", "run", "studies")),
    *("highway_env", "gymnasium", "stable_baselines3", "torch"),
)
#: What the records never import: anything that simulates, trains or plans.
NOT_IN_RECORDS = (*NOT_IN_ANALYSIS, "intersection_adapt.config", "intersection_adapt.analysis")


def test_the_world_has_no_sb3_and_analysis_and_records_run_nothing() -> None:
    checked = {"analysis": 0, "records": 0}
    for path in _modules():
        room = _room(path)
        forbidden = {"analysis": NOT_IN_ANALYSIS, "records": NOT_IN_RECORDS}.get(room, ())
        checked[room] = checked.get(room, 0) + 1
        for module in _imports(path):
            if room == "world":
                assert not module.startswith("stable_baselines3"), (path, module)
            assert not module.startswith(forbidden), (path, module)
    assert checked["analysis"] >= 10 and checked["records"] >= 3


SPELLINGS = {m.value for enum in (FlagMode, Backend, BaseKind, Verdict) for m in enum}
SPELLINGS.add(Verdict.INCONCLUSIVE.phrase)


#: The learners' vocabularies: spelled through their enums in the learners and their settings
#: (``agents/``, ``config/learners.py``). Elsewhere "expert" and "random" also name policies
#: and the ground truth's state sources, a study's regime tuple may hold the one-behaviour
#: regime "policy", and "mse" names a measure: these enums do not cover those.
LEARNER_SPELLINGS = {m.value for enum in (Behaviour, Loss, BCTarget) for m in enum}


def _stray(path: Path, spellings: set[str] = SPELLINGS) -> list[str]:
    """String literals of ``path`` that spell a vocabulary's member, docstrings left out and
    keys of a foreign format too (a subscript's or ``.get``'s key: SB3's zip names its
    parameters "policy")."""
    tree = ast.parse(path.read_text())
    skip = set()
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        first = body[0] if isinstance(body, list) and body else None
        if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
            skip.add(id(first.value))
        if isinstance(node, ast.Subscript):
            skip.add(id(node.slice))
        if isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "get" and node.args:
            skip.add(id(node.args[0]))
    return [
        f"{node.lineno}: {node.value!r}"
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant)
        and isinstance(node.value, str)
        and node.value in spellings
        and id(node) not in skip
    ]


def test_the_vocabularies_are_spelled_only_in_vocab() -> None:
    stray = [
        f"{path.relative_to(ROOT)}:{s}"
        for path in _modules()
        if path.name != "vocab.py"
        for s in _stray(path)
    ]
    assert not stray, "use the enums of intersection_adapt/vocab.py: " + "; ".join(stray)


def test_the_learners_spell_behaviours_losses_and_targets_through_their_enums() -> None:
    stray = [
        f"{path.relative_to(ROOT)}:{s}"
        for path in _modules()
        if _room(path) == "agents" or path == PACKAGE / "config" / "learners.py"
        for s in _stray(path, LEARNER_SPELLINGS)
    ]
    assert not stray, "use vocab.Behaviour, Loss or BCTarget: " + "; ".join(stray)


def test_the_stray_spelling_check_can_fail(tmp_path: Path) -> None:
    bad = tmp_path / "bad.py"
    bad.write_text('"""Doc: dqn."""\nif base == "scratch":\n    verdict = "does not hold"\n')
    assert _stray(bad) == ["2: 'scratch'", "3: 'does not hold'"]
    bad.write_text('if b == "policy" and cfg.loss == "huber":\n    x = params["policy"]\n')
    assert _stray(bad, LEARNER_SPELLINGS) == ["1: 'policy'", "1: 'huber'"]


@pytest.mark.parametrize("command", COMMANDS)
def test_commands_are_thin_and_answer_help(command, capsys) -> None:
    """Each command's ``main(["--help"])`` in this process (the subprocess tests of adapt,
    train, bench and study run their ``python -m`` entry points for real)."""
    import importlib

    lines = (PACKAGE / f"{command}.py").read_text().count("\n")
    assert lines <= MAX_COMMAND_LINES, f"{command}.py has {lines} lines"
    module = importlib.import_module(f"intersection_adapt.{command}")
    with pytest.raises(SystemExit) as exit_:
        module.main(["--help"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.startswith(f"usage: python -m intersection_adapt.{command}")


def _design_rows() -> dict[str, str]:
    """docs/design.md's layer table: each row's modules cell, by its room (``world`` for a
    row starting `` `world/` ``, ``foundation`` for layer 0, ``commands`` for the commands)."""
    text = (ROOT / "docs" / "design.md").read_text()
    table = text[text.index("| layer | modules |") : text.index("\n\n", text.index("| layer |"))]
    rows = {}
    for line in table.splitlines()[2:]:
        cells = line.split(" | ")
        modules = cells[1]
        if modules.startswith("commands:"):
            rows["commands"] = modules
        elif modules.startswith("`errors.py`"):
            rows["foundation"] = modules
        else:
            rows[modules.split("`")[1].rstrip("/").removesuffix(".py")] = modules
    return rows


def test_the_design_docs_package_map_lists_every_module_and_nothing_else() -> None:
    rows = _design_rows()
    listed_commands = set(re.findall(r"`(\w+)`", rows["commands"]))
    assert listed_commands == set(COMMANDS)
    for path in _modules():
        rel = path.relative_to(PACKAGE)
        if _is_command(path) or path.name == "__init__.py":
            continue
        row = (
            rows["foundation"]
            if len(rel.parts) == 1 and _room(path) != "cli"
            else rows.get(rel.parts[0].removesuffix(".py"), "")
        )
        for part in rel.parts[1:-1]:
            assert f"`{part}/`" in row, f"{rel}: docs/design.md does not list {part}/"
        assert f"`{rel.name}`" in row, f"{rel} is missing from docs/design.md's package map"
    for room, row in rows.items():
        folder = PACKAGE if room in ("foundation", "commands", "cli") else PACKAGE / room
        for name in re.findall(r"`(\w+\.py)`", row):
            assert list(folder.rglob(name)), f"docs/design.md lists {room}: {name}, which is gone"


#: What ``grid/`` may import from the package: the small base the two share.
GRID_BASE = {
    "intersection_adapt." + m for m in ("argtypes", "atomic", "errors", "locks", "provenance")
}


def test_the_grid_shares_only_the_small_base() -> None:
    shared = set()
    for path in (ROOT / "grid").rglob("*.py"):
        for module in _imports(path):
            if module.split(".")[0] == "intersection_adapt":
                base = ".".join(module.split(".")[:2])
                assert base in GRID_BASE, f"{path.relative_to(ROOT)} imports {module}"
                shared.add(base)
    assert shared == GRID_BASE


def test_ruff_owns_the_layout() -> None:
    for folder in ("intersection_adapt", "grid", "tests"):
        for path in (ROOT / folder).rglob("*.py"):
            text = path.read_text()
            assert "fmt: " + "skip" not in text and "fmt: " + "off" not in text, path


def test_readme_is_short_and_its_claims_table_comes_from_the_report() -> None:
    readme = (ROOT / "README.md").read_text()
    assert len(readme.encode()) < 10_000
    start, end = readme.index("<!-- claims:start -->"), readme.index("<!-- claims:end -->")
    table = readme[start:end]
    assert table.count("\n| ") >= 15
    report = (ROOT / "results" / "REPORT.md").read_text()
    rows = [r for r in report.splitlines() if r.startswith("| ")]
    for row in table.splitlines()[3:]:  # the README's rows are the report's rows
        claim, evidence, measured, verdict = row.strip("| ").split(" | ")
        # an old reading is named by its verdict only in the README (``Measurement.brief``)
        head = measured.split(" (old")[0]
        assert any(r.startswith(f"| {claim} | {evidence} | {head}") for r in rows), row
        assert any(r.startswith(f"| {claim} | ") and r.endswith(f" | {verdict} |") for r in rows)
    for doc in ("grid.md", "crossing.md", "design.md", "reliability.md"):
        assert f"docs/{doc}" in readme and (ROOT / "docs" / doc).is_file()


def test_every_results_folder_the_report_reads_is_kept_by_git() -> None:
    """``.gitignore`` ignores ``results/*`` but the folders it lists: a new study folder left off
    the list is silently not committed (the shipped report would then not build in CI)."""
    import subprocess
    from dataclasses import fields

    from intersection_adapt.analysis.report.inputs import ReportRequest

    request = ReportRequest()
    values = [getattr(request, f.name) for f in fields(request)]
    folders = [
        v for v in values if isinstance(v, Path) and v.parts[0] == "results" and not v.suffix
    ]
    assert Path("results/crossing-interventions") in folders and len(folders) >= 9
    for folder in folders:
        probe = folder / "summary.json"
        ignored = subprocess.run(["git", "check-ignore", "-q", str(probe)], cwd=ROOT, check=False)
        assert ignored.returncode == 1, f"{folder} is ignored by .gitignore"


MAX_MODULE_LINES = 450
MAX_FUNCTION_LINES = 60


def _long_functions(path: Path) -> list[str]:
    """Functions of ``path`` over ``MAX_FUNCTION_LINES``, numba kernels (``@numba.njit``) aside."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            kernel = any("njit" in ast.unparse(d) for d in node.decorator_list)
            lines = node.end_lineno - node.lineno + 1
            if lines > MAX_FUNCTION_LINES and not kernel:
                out.append(f"{path.relative_to(ROOT)}:{node.name} ({lines} lines)")
    return out


def test_no_module_or_function_is_too_long() -> None:
    """Split a module by what it does, not by line count: these bounds only say when to."""
    paths = [*_modules(), *(ROOT / "grid").rglob("*.py")]
    long_modules = [
        f"{p.relative_to(ROOT)} ({n} lines)"
        for p in paths
        if (n := p.read_text().count("\n")) > MAX_MODULE_LINES
    ]
    assert not long_modules
    assert not [f for p in paths for f in _long_functions(p)]


def test_the_length_check_can_fail(tmp_path: Path) -> None:
    body = "".join(f"    x{i} = {i}\n" for i in range(MAX_FUNCTION_LINES))
    (tmp_path / "m.py").write_text(f"def long():\n{body}\n\n@numba.njit\ndef kernel():\n{body}")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sys.modules[__name__], "ROOT", tmp_path)
        assert _long_functions(tmp_path / "m.py") == [f"m.py:long ({MAX_FUNCTION_LINES + 1} lines)"]
