"""The docs guide and the journal remembers: each guide stays short, each journal entry names
its commit and its command, and no doc names a path of one machine or a folder of `results/`
or `checkpoints/` that does not exist."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
GUIDES = sorted((ROOT / "docs").glob("*.md"))
JOURNAL = sorted((ROOT / "docs" / "journal").glob("*.md"))
DOCS = [ROOT / "README.md", ROOT / "results" / "README.md", *GUIDES, *JOURNAL]
#: "at most about 350 lines" (issue 39)
MAX_GUIDE_LINES = 360
MACHINE_PATH = re.compile(r"(?<![\w.])/(?:tmp|work|home|Users|root|mnt)/")
FOLDER = re.compile(r"(?<![\w/.-])((?:results|checkpoints)/[A-Za-z0-9_.\-/]*[A-Za-z0-9_])")
COMMIT = re.compile(r"\b[0-9a-f]{7,40}\b")
COMMAND = re.compile(r"python -m |`(?:study|train|adapt|calibrate|dose|bench|ship) --|make \w")


def _named_folders(text: str) -> list[str]:
    """The `results/...` and `checkpoints/...` paths a text names, placeholders left out: a
    segment ending in a capital (`seedS`, `gapG`) or a word in capitals (`FLAGS`, `BASE`) stands
    for many,
    and a name followed by `{` or `*` is a pattern."""
    out = []
    for m in FOLDER.finditer(text):
        if text[m.end() : m.end() + 2] in (".{", ".*") or text[m.end() : m.end() + 1] in "{*<":
            continue
        path = m.group(1)
        if re.search(r"[A-Z]{2,}", path) or any(re.search(r"[A-Z]$", s) for s in path.split("/")):
            continue
        out.append(path)
    return out


@pytest.mark.parametrize("guide", GUIDES, ids=lambda p: p.name)
def test_each_guide_is_short(guide: Path) -> None:
    lines = guide.read_text().count("\n")
    assert lines <= MAX_GUIDE_LINES, f"{guide.name}: {lines} lines; move dated notes to journal/"


@pytest.mark.parametrize("entry", JOURNAL, ids=lambda p: p.name)
def test_each_journal_entry_is_dated_and_names_its_commit_and_command(entry: Path) -> None:
    text = entry.read_text()
    assert re.fullmatch(r"\d{4}-\d{2}-\d{2}-[a-z0-9-]+\.md", entry.name), entry.name
    assert COMMIT.search(text), f"{entry.name} names no commit"
    assert COMMAND.search(text), f"{entry.name} names no command"


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_doc_names_a_machine_path_or_a_folder_that_does_not_exist(doc: Path) -> None:
    text = doc.read_text()
    assert not MACHINE_PATH.search(text), f"{doc.name}: {MACHINE_PATH.search(text).group(0)}"
    gone = [p for p in _named_folders(text) if not (ROOT / p).exists()]
    assert not gone, f"{doc.relative_to(ROOT)} names what does not exist: {sorted(set(gone))}"


def test_the_folder_check_can_fail() -> None:
    text = "see results/no-such-study/ and results/family/FLAGS/gapG and checkpoints/x.{zip,json}"
    assert _named_folders(text) == ["results/no-such-study"]
    assert MACHINE_PATH.search("copy /tmp/learn/runs") and not MACHINE_PATH.search("a/tmp/b")


#: What a placeholder in a doc's command stands for, by the option before it.
PLACEHOLDER_VALUES = {"--design": "power", "--scenario": "smoke", "--seed": "0", "--against": "."}
PLACEHOLDER = re.compile(r"[A-Z][A-Z_]*(?::\d+)?")


class _Parsed(Exception):
    """Raised by the patched parser once a command line parsed."""


def _doc_commands() -> list[tuple[str, str, list[str]]]:
    """Every ``python -m MODULE ARGS`` of the README and the guides (fenced blocks, with their
    continuation lines joined, and inline code) for this repository's modules: (doc, module,
    argv), placeholders filled in, usage patterns (``a|b``, ``[--x]``, ``<command>``) left out."""
    out, seen = [], set()
    for doc in (ROOT / "README.md", *GUIDES):
        text = doc.read_text()
        blocks = re.findall(r"```(?:bash|sh)?\n(.*?)```", text, flags=re.S)
        lines = [ln for b in blocks for ln in b.replace("\\\n", " ").splitlines()]
        lines += re.findall(r"`([^`\n]*python -m [^`\n]*)`", text)
        for line in lines:
            m = re.search(r"python -m ([\w.]+)(.*)", line.split("#")[0])
            if not m or not m.group(1).startswith(("intersection_adapt.", "grid")):
                continue
            args = re.split(r"\s+(?:&&|;|\|\|)\s+", m.group(2))[0].split()
            if any(c in " ".join(args) for c in "|[<{") or "..." in args:
                continue
            argv = [
                PLACEHOLDER_VALUES.get(prev, "runs/placeholder") if PLACEHOLDER.fullmatch(a) else a
                for prev, a in zip(["", *args], args, strict=False)
            ]
            key = (m.group(1), tuple(argv))
            if key not in seen:
                seen.add(key)
                out.append((doc.name, m.group(1), argv))
    return out


DOC_COMMANDS = _doc_commands()


def test_the_docs_hold_their_commands() -> None:
    modules = {module for _, module, _ in DOC_COMMANDS}
    assert len(DOC_COMMANDS) >= 50 and {"intersection_adapt.study", "grid"} <= modules


@pytest.mark.parametrize(
    ("doc", "module", "argv"),
    DOC_COMMANDS,
    ids=[f"{d}:{m} {' '.join(a)}" for d, m, a in DOC_COMMANDS],
)
def test_every_command_in_the_docs_parses_with_its_real_parser(doc, module, argv, monkeypatch):
    import argparse
    import importlib

    real = argparse.ArgumentParser.parse_args

    def parse_only(self, args=None, namespace=None):
        raise _Parsed(real(self, args, namespace))

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", parse_only)
    name = "grid.__main__" if module == "grid" else module
    with pytest.raises(_Parsed):
        importlib.import_module(name).main(argv)


@pytest.mark.parametrize(
    "argv",
    [
        ["--policy", "expert", "--gap", "120", "--episodes", "1000", "--json"],
        ["--policy", "random", "--gap", "80", "--episodes", "3", "--seed", "2"],
    ],
)
def test_the_short_commands_run_on_the_smoke_scenario(argv, capsys) -> None:
    """The README's and crossing.md's ``evaluate`` lines, run for real on the smoke scenario
    with a few episodes: the command works as the docs write it."""
    from intersection_adapt.evaluate import main

    assert main([*argv, "--scenario", "smoke", "--episodes", "4"]) == 0
    out = capsys.readouterr().out
    assert "None" not in out and "nan" not in out and "accuracy" in out
