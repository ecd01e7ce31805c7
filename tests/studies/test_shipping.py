"""Shipping a bases study: the lowest learnt seed per cell, its record, the table of every
base, and refusals that leave the shipped bases alone."""

import csv
import dataclasses
import json
from pathlib import Path

import pytest

from intersection_adapt.cli import run_cli
from intersection_adapt.config import load_scenario
from intersection_adapt.run import train
from intersection_adapt.ship import main as ship_main
from intersection_adapt.studies.shipping import choose, study_bases
from intersection_adapt.study import main as study_main

SMOKE = Path(__file__).resolve().parents[2] / "scenarios" / "smoke.toml"
TABLE = '[base_study]\nmodes = ["paper"]\nkinds = ["dqn"]\nsources_px = [80.0, 120.0]\n'


def _scenario(folder: Path, name: str, target: float) -> Path:
    path = folder / f"{name}.toml"
    text = f'extends = "{SMOKE}"\nbases_folder = "shipped"\n{TABLE}'
    path.write_text(text + f"[evaluation]\ntarget_accuracy = {target}\n")
    return path


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    """A real bases study of the smoke scene: 2 DQN seeds on each of two source rules."""
    root = tmp_path_factory.mktemp("bases")
    scenario = _scenario(root, "all", 0.01)
    out = root / "study"
    argv = ["--design", "bases", "--scenario", str(scenario), "--seeds", "2", "--allow-mixed"]
    assert study_main([*argv, "--out", str(out)]) == 0
    return out


def test_every_cell_ships_its_lowest_learnt_seed_with_its_record(study, monkeypatch, tmp_path):
    monkeypatch.setattr(train, "CHECKPOINT_DIR", tmp_path / "checkpoints")
    scenario = _scenario(study.parent, "all", 0.01)
    assert ship_main([str(study), "--scenario", str(scenario)]) == 0
    for gap in (80, 120):
        zip_ = tmp_path / "checkpoints" / "shipped" / f"dqn-gap{gap}-paper.zip"
        source = study / f"paper/gap{gap}/dqn/seed0"
        assert zip_.read_bytes() == (source / "model.zip").read_bytes()
        shipped = json.loads(zip_.with_suffix(".json").read_text())
        record = json.loads((source / "summary.json").read_text())
        assert shipped.pop("shipped_to").endswith(f"shipped/dqn-gap{gap}-paper.zip")
        assert shipped == {k: v for k, v in record.items() if k != "shipped_to"}
    rows = list(csv.DictReader((study / "bases.csv").open()))
    assert [(r["source_gap_px"], r["seed"], r["shipped"]) for r in rows] == [
        ("80", "0", "True"),
        ("80", "1", "False"),
        ("120", "0", "True"),
        ("120", "1", "False"),
    ]
    assert {r["learnt"] for r in rows} == {"True"}
    kept = tmp_path / "checkpoints" / "shipped" / "bases"  # every base, learnt or not
    assert (kept / "bases.csv").read_text() == (study / "bases.csv").read_text()
    for gap in (80, 120):
        for seed in (0, 1):
            for name in ("model.zip", "summary.json"):
                label = f"paper/gap{gap}/dqn/seed{seed}/{name}"
                assert (kept / label).read_bytes() == (study / label).read_bytes(), label
    assert sorted(p.name for p in kept.glob("paper/gap80/dqn/seed0/*")) == [
        "model.zip",
        "summary.json",
    ]
    before = zip_.read_bytes()
    assert run_cli(ship_main, [str(study), "--scenario", str(scenario)]) == 2  # no --force
    assert zip_.read_bytes() == before
    zip_.unlink()  # a kept base alone also refuses
    assert run_cli(ship_main, [str(study), "--scenario", str(scenario)]) == 2
    assert not zip_.exists()
    assert ship_main([str(study), "--scenario", str(scenario), "--force"]) == 0
    assert zip_.read_bytes() == before


def test_the_choice_is_the_lowest_learnt_seed_not_the_best(study) -> None:
    scenario = load_scenario(_scenario(study.parent, "all", 0.01))
    bases = study_bases(study, scenario)
    scores = (0.5, 0.95, 0.91, 0.99)  # 80: seeds 0, 1; 120: seeds 0, 1
    accuracies = {(b.gap_px, b.seed): a for b, a in zip(bases, scores, strict=True)}

    def scored(b):
        evaluation = {**b.record.final_evaluation, "accuracy": accuracies[(b.gap_px, b.seed)]}
        record = dataclasses.replace(b.record, final_evaluation=evaluation)
        return dataclasses.replace(b, record=record)

    chosen = choose([scored(b) for b in bases], 0.9)
    assert chosen[("dqn", "paper", 80.0)].seed == 1  # seed 0 has not learnt its rule
    assert chosen[("dqn", "paper", 120.0)].seed == 0  # not seed 1, the best
    assert choose([scored(b) for b in bases], 0.999) == {
        ("dqn", "paper", 80.0): None,
        ("dqn", "paper", 120.0): None,
    }


def test_nothing_to_ship_from_is_one_line(tmp_path, capsys) -> None:
    scenario = _scenario(tmp_path, "all", 0.01)
    assert run_cli(ship_main, [str(tmp_path / "missing"), "--scenario", str(scenario)]) == 2
    (tmp_path / "empty").mkdir()
    assert run_cli(ship_main, [str(tmp_path / "empty"), "--scenario", str(scenario)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "no such study folder" in err[0] and "no finished base" in err[1]
