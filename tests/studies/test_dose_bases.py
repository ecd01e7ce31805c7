"""The crossing's dose-response study (``studies/dose_bases.py``, ``study --design dose``) on a tiny
budget: every base of every kind, the ground truth, every adaptation and every Q error."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from intersection_adapt.agents.checkpoints import load_dqn
from intersection_adapt.analysis import dose_response as dose_stats
from intersection_adapt.cli import run_cli
from intersection_adapt.studies import StudyRun, dose_bases, plan, run_task
from intersection_adapt.studies import ground_truth as gt
from intersection_adapt.study import main as study_main

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
TINY = """extends = "{base}"
[scene]
max_duration_s = 10.0
[train]
eval_every_steps = 1000
[adapt]
steps = 1000
eval_every_steps = 500
[evaluation]
curve_episodes = 10
final_episodes = 10
[dose_study]
ladder_seeds = [0]
ladder_steps = [1000, 1500]
regimes = ["policy", "random+expert"]
regime_seeds = [0]
regime_steps = 1000
bcq_seeds = [0]
bcq_states = [40, 80]
bcq_epochs = 3
bcq_rollouts = 2
gt_states_per_source = 6
gt_sources = ["expert", "random", "dqn-budget/seed0/steps1500"]
gt_rollouts = 4
gt_max_rollouts = 8
"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> tuple[str, Path]:
    folder = tmp_path_factory.mktemp("dose")
    scenario = folder / "tiny.toml"
    scenario.write_text(TINY.format(base=SCENARIOS / "family-dose.toml"))
    out = folder / "study"
    phases = plan(StudyRun([0, 1], out, str(scenario), design="dose"))
    for phase in phases:
        for task in phase:
            result = run_task(task)
            assert result["status"] == "done", (task.name, result["status"])
    return str(scenario), out


def test_the_plan_trains_every_kind_then_adapts_every_base_per_seed(tmp_path) -> None:
    first, second, third = plan(StudyRun([0, 1, 2], tmp_path, "family-dose", design="dose"))
    assert [t.kind for t in first[:2]] == ["dose-ladder"] * 2  # the longest runs first
    assert len(first) == 2 + 4 * 2 + 2
    adapt = [t for t in second if t.kind == "transfer"]
    labels = dose_bases.base_labels(load_scenario_named("family-dose"))
    assert len(labels) == 2 * 6 + 4 * 2 + 2 * 6 == 32
    assert len(adapt) == 32 * 3 and {t.gap for t in adapt} == {120.0}
    assert {t.base for t in adapt if "bc-q" in t.label} == {"bc"}
    assert {Path(t.checkpoint).parent.name for t in adapt} >= {"steps25000", "n8000", "seed1"}
    assert [t.kind for t in second if t.kind != "transfer"] == ["dose-gt"]
    assert [t.kind for t in third] == ["dose-qerror"]


def load_scenario_named(name: str):
    from intersection_adapt.config import load_scenario

    return load_scenario(name)


def test_every_base_has_its_record_and_the_ladder_its_budgets(tiny) -> None:
    scenario, out = tiny
    for label in dose_bases.base_labels(load_scenario_named(scenario)):
        record = json.loads((out / "bases" / label / "summary.json").read_text())
        assert record["kind"] == dose_bases.kind_of(label)
        assert (out / "bases" / label / "model.zip").is_file()
        assert 0.0 <= record["final_evaluation"]["accuracy"] <= 1.0
    rungs = [
        json.loads((out / "bases" / dose_bases.budget_label(0, k) / "summary.json").read_text())
        for k in (1000, 1500)
    ]
    n_envs = load_scenario_named(scenario).sim.n_envs
    for rung, mark in zip(rungs, (1000, 1500), strict=True):
        assert mark <= rung["env_steps"] < mark + n_envs
    a, b = (
        load_dqn(out / "bases" / dose_bases.budget_label(0, k) / "model.zip") for k in (1000, 1500)
    )
    weights = zip(a.q_net.state_dict().values(), b.q_net.state_dict().values(), strict=True)
    assert any((x != y).any() for x, y in weights)  # it learned between the two snapshots
    bcq = json.loads((out / "bases" / dose_bases.bcq_label(0, 80) / "summary.json").read_text())
    assert bcq["labelled_states"] == 80 and bcq["label_rollouts"] == 2


def test_the_ground_truth_records_its_states_rules_rollouts_and_errors(tiny) -> None:
    _, out = tiny
    table = gt.GroundTruth.load(out / "ground-truth" / "ground_truth.npz")
    record = json.loads((out / "ground-truth" / "summary.json").read_text())
    assert record["states"] == len(table.obs) == 3 * 6
    assert record["states_per_source"] == {
        "dqn-budget/seed0/steps1500": 6,
        "expert": 6,
        "random": 6,
    }
    assert record["rules_px"] == [80.0, 120.0] and table.q.shape == (2, 18, 2)
    assert set(np.unique(table.rollouts)) <= {4, 8}
    for j, gap in enumerate(("80", "120")):
        rule = record["per_rule"][gap]
        assert rule["max_se"] == pytest.approx(float(table.se[j].max()))
        assert rule["rollouts_total"] == int(table.rollouts[j].sum())
        assert record["determinism_given_generator"][gap]["max_abs_replay_difference"] == 0.0


def test_q_errors_and_costs_are_read_back_per_base(tiny, capsys) -> None:
    scenario, out = tiny
    with open(out / "q-errors" / "q_errors.csv") as f:
        rows = list(csv.DictReader(f))
    labels = dose_bases.base_labels(load_scenario_named(scenario))
    assert [r["base"] for r in rows] == labels
    table = gt.GroundTruth.load(out / "ground-truth" / "ground_truth.npz")
    again = gt.q_errors(load_dqn(out / "bases" / labels[-1] / "model.zip"), table)
    assert float(rows[-1]["mse_r80"]) == pytest.approx(again["mse_r80"])
    d = dose_stats.load_crossing_dose(out)
    assert list(d["base"]) == labels and set(d["seeds"]) == {2}
    aucs = [
        json.loads((out / "adapt" / labels[0] / f"seed{s}" / "summary.json").read_text())[
            "transfer"
        ]["auc"]
        for s in (0, 1)
    ]
    assert d["cost"][0] == pytest.approx(1 - np.mean(aucs))
    summary = json.loads((out / "adapt" / labels[0] / "seed0" / "summary.json").read_text())
    assert summary["base_checkpoint"].endswith(f"{labels[0]}/model.zip")
    from intersection_adapt import dose as dose_cli

    assert run_cli(dose_cli.main, ["--crossing", str(out), "--resamples", "50"]) == 0
    text = (out / "dose.md").read_text()
    assert "dqn-budget 2, dqn-regime 2, bc-q 2" in text and "Experiment verdict" in text
    assert (out / "dose_crossing.png").is_file()
    study = json.loads((out / "dose.json").read_text())
    cells = [c for by in study["results"].values() for c in by.values()]
    for c in cells:  # each cell's verdict follows from its CI by the rule of docs/dose.md
        _, low, high = c["spearman"]
        rule = "holds" if low > 0 else "does not hold" if high < 0 else "inconclusive"
        assert c["verdict"] == rule, c
    every = [c["verdict"] for c in cells]
    expected = (
        "holds"
        if all(v == "holds" for v in every)
        else "does not hold"
        if "does not hold" in every
        else "inconclusive"
    )
    assert study["verdict"] == expected
    capsys.readouterr()
    assert run_cli(dose_cli.main, ["--crossing", str(out / "bases")]) == 2
    assert "no ground-truth/summary.json" in capsys.readouterr().err


def test_an_unknown_ground_truth_source_is_refused_before_any_work(tmp_path, capsys) -> None:
    scenario = tmp_path / "bad.toml"
    scenario.write_text(
        f'extends = "{SCENARIOS / "family-dose.toml"}"\n[dose_study]\ngt_sources = ["oracle"]\n'
    )
    out = tmp_path / "out"
    argv = ["--design", "dose", "--scenario", str(scenario), "--out", str(out), "--allow-mixed"]
    assert run_cli(study_main, argv) == 2
    assert "'oracle' is neither one of expert, target-expert, random" in capsys.readouterr().err
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize(
    ("direction", "scenario"), [("80-160", "family-dose-v2"), ("160-80", "family-dose-v2-160")]
)
def test_the_shipped_ground_truth_has_the_states_the_docs_say(direction, scenario) -> None:
    """results/crossing-dose's tables, one per direction: as many states as its scenario asks
    and docs/dose.md says, every pair's standard error below the bar, under the source rule
    and the target's, sources and roll-outs recorded."""
    root = Path(__file__).resolve().parents[2]
    folder = root / "results" / "crossing-dose" / direction / "ground-truth"
    table = gt.GroundTruth.load(folder / "ground_truth.npz")
    record = json.loads((folder / "summary.json").read_text())
    named = load_scenario_named(scenario)
    cfg = named.dose_study
    n = cfg.gt_states_per_source * len(cfg.gt_sources)
    assert len(table.obs) == record["states"] == n >= 500
    assert f"The table has {n} states" in (root / "docs" / "dose.md").read_text()
    assert sorted(record["states_per_source"]) == sorted(cfg.gt_sources)
    assert record["rules_px"] == [named.rule.gap_px, cfg.target_px]
    for j in range(2):
        assert (table.se[j] < cfg.gt_se_share * table.spread[j]).all()
        assert (table.rollouts[j] >= cfg.gt_rollouts).all()
