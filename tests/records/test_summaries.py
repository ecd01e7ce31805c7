"""Typed run records: every shipped adaptation record loads (migrated from schema 1), names its
base relative to the repository root, and a new record round-trips."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from intersection_adapt.records.summaries import (
    SCHEMA,
    RunKey,
    RunSummary,
    file_sha256,
    migrate,
    pack,
    read_record,
    relative_path,
)
from intersection_adapt.vocab import BaseKind

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = {
    "reproduction": ROOT / "results/intersection/seed0/adapt-dqn/summary.json",
    "transfer": ROOT / "results/family-v1/paper/gap120/policy+expert/seed0/dqn/summary.json",
    "dose": ROOT / "results/crossing-dose/80-160/adapt/bc-q/seed0/n1000/seed0/summary.json",
}


def _schema_1(raw: dict) -> dict:
    """The record as schema 1 wrote it: no ``schema`` and no ``base_sha256``, and the base
    named by the absolute path of the clone it ran in."""
    old = {k: v for k, v in raw.items() if k not in ("schema", "base_sha256")}
    old["base_checkpoint"] = f"/tmp/clone/{raw['base_checkpoint']}"
    return old


@pytest.mark.parametrize("design", sorted(SHIPPED))
def test_a_shipped_record_of_each_design_loads_and_so_does_its_schema_1_form(design: str) -> None:
    raw = read_record(SHIPPED[design])
    # regenerated from one commit at schema 2 (schema 3 changed what base_sha256 hashes)
    assert raw["schema"] == 2 < SCHEMA
    s = RunSummary.load(SHIPPED[design])
    assert s.schema == 2 and s.base in set(BaseKind)
    assert s.base_checkpoint is not None and not Path(s.base_checkpoint).is_absolute()
    # a study's own bases are named in its run folder (runs/, copied to results/ without them)
    assert s.base_checkpoint.startswith(("checkpoints/", "results/", "runs/"))
    old = RunSummary.from_json(json.dumps(_schema_1(raw)))
    assert (old.schema, old.base_checkpoint, old.base_sha256) == (SCHEMA, s.base_checkpoint, None)
    assert old.transfer == s.transfer
    if design == "transfer":  # study bases are not shipped (only their records)
        assert (ROOT / s.base_checkpoint).is_file(), s.base_checkpoint
    assert s.transfer.auc == raw["transfer"]["auc"]
    assert s.flags == raw["settings"]["observation"]["flags"]


def test_every_shipped_adaptation_record_loads() -> None:
    paths = [
        p
        for p in sorted((ROOT / "results").rglob("summary.json"))
        if "transfer" in (text := p.read_text()) and '"base_checkpoint"' in text
    ]
    assert len(paths) >= 200
    for path in paths:
        raw = json.loads(path.read_text())["base_checkpoint"]
        assert raw is None or not Path(raw).is_absolute(), path  # as shipped, not only as read
        s = RunSummary.load(path)
        assert s.base_checkpoint is None or not Path(s.base_checkpoint).is_absolute(), path


def test_a_schema_1_record_naming_its_base_by_a_clone_path_is_migrated_on_read() -> None:
    raw = read_record(SHIPPED["transfer"])
    old = _schema_1(raw)
    assert old["base_checkpoint"] == "/tmp/clone/checkpoints/family/dqn-gap80-paper.zip"
    s = RunSummary.from_json(json.dumps(old))
    assert s.base_checkpoint == raw["base_checkpoint"] == "checkpoints/family/dqn-gap80-paper.zip"


def test_the_family_key_comes_from_the_record_not_the_folder(tmp_path: Path) -> None:
    raw = read_record(SHIPPED["transfer"])
    key = RunKey.of(raw)
    assert key == RunKey("paper", 120.0, "policy+expert", 0, BaseKind.DQN)


@pytest.mark.parametrize(
    ("given", "expected"),
    [
        (
            "/tmp/clone/checkpoints/family/dqn-gap80-paper.zip",
            "checkpoints/family/dqn-gap80-paper.zip",
        ),
        (str(ROOT / "checkpoints/dqn-gap80.zip"), "checkpoints/dqn-gap80.zip"),
        ("results/x/model.zip", "results/x/model.zip"),
        ("/elsewhere/model.zip", "/elsewhere/model.zip"),
        (None, None),
    ],
)
def test_relative_path(given, expected) -> None:
    assert relative_path(given) == expected


def test_migration_keeps_an_old_dirty_label_and_refuses_a_newer_schema() -> None:
    out = migrate({"commit": "a" * 40 + "-dirty", "base_checkpoint": None})
    assert (out["commit"], out["dirty"], out["schema"]) == ("a" * 40, True, SCHEMA)
    with pytest.raises(ValueError, match="newer"):
        migrate({"schema": SCHEMA + 1})


def test_a_record_round_trips(tmp_path: Path) -> None:
    s = RunSummary.load(SHIPPED["transfer"])
    again = RunSummary.from_json(s.to_json())
    assert again == s
    assert json.loads(s.to_json())["schema"] == s.schema


def test_file_sha256(tmp_path: Path) -> None:
    f = tmp_path / "x.bin"
    f.write_bytes(b"abc")
    assert file_sha256(f) == "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
    assert file_sha256(None) is None


def test_every_shipped_base_record_loads_and_round_trips() -> None:
    from intersection_adapt.records.summaries import BaseRecord

    paths = sorted((ROOT / "checkpoints").rglob("*.json"))
    assert len(paths) >= 6
    for path in paths:
        record = BaseRecord.from_json(path.read_text())
        assert record.base in BaseKind.trained() and record.final_evaluation["episodes"] > 0
        assert record.shipped_to is None or not Path(record.shipped_to).is_absolute()
        assert BaseRecord.from_json(record.to_json()) == record


def test_no_shipped_record_names_a_machines_path() -> None:
    """Records under ``results/`` and ``checkpoints/`` name files relative to the repository
    root and the interpreter as ``python``: no absolute path of the machine that made them."""
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    machine = re.compile(r"""["'\s](/(?:work|tmp|home|root|usr|opt|Users|private|var)/)""")
    found = []
    for folder in ("results", "checkpoints"):
        for path in (root / folder).rglob("*"):
            text = path.suffix in {".json", ".csv", ".md", ".txt"} and path.is_file()
            if text and (hit := machine.search(path.read_text(errors="replace"))):
                found.append(f"{path.relative_to(root)}: {hit.group(1)}")
    assert not found, found[:10]


def test_a_packed_study_reads_as_the_unpacked_one(tmp_path: Path) -> None:
    """``pack`` stores a study's scenario once and its records reference it; ``read_record``
    gives back exactly the unpacked records; an altered stored scenario is refused."""
    import shutil

    study = tmp_path / "study"
    shutil.copytree(ROOT / "results/intersection/seed0", study / "seed0")
    for summary in (study / "seed0").rglob("summary.json"):  # the shipped records, unpacked
        shipped = ROOT / "results/intersection" / summary.relative_to(study)
        summary.write_text(json.dumps(read_record(shipped), indent=2))
    before = {p: read_record(p) for p in sorted(study.rglob("summary.json"))}
    scenarios_of = [p for p, r in before.items() if "rule" in r["settings"]]  # not the Q tasks
    assert len(scenarios_of) >= 5
    (study / "seed0" / "adapt-dqn" / "scenario.json").write_text(
        json.dumps(before[study / "seed0" / "adapt-dqn" / "summary.json"]["settings"])
    )
    records, scenarios, removed = pack(study)
    assert (records, removed) == (len(scenarios_of), 1) and scenarios >= 1
    assert not (study / "seed0" / "adapt-dqn" / "scenario.json").exists()
    for path, record in before.items():
        packed = set(json.loads(path.read_text())["settings"]) == {"sha256"}
        assert packed == (path in scenarios_of)
        assert read_record(path) == record
    sha = json.loads(scenarios_of[0].read_text())["settings"]["sha256"]
    stored = study / "scenarios" / f"{sha}.json"
    stored.write_text(stored.read_text().replace('"gap_px": ', '"gap_px": 1', 1))
    with pytest.raises(ValueError, match="is not the scenario its name says"):
        read_record(scenarios_of[0])
