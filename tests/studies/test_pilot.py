"""The budget pilot: the share rule, and a tiny pilot that writes its budgets table."""

import json
from pathlib import Path

import pytest

from intersection_adapt.config import load_scenario
from intersection_adapt.studies.pilot import PILOT_TABLE, budget_at_share, load_pilot
from intersection_adapt.study import main

SMOKE = Path(__file__).resolve().parents[2] / "scenarios" / "smoke.toml"


@pytest.mark.parametrize(
    ("settle", "share", "want"),
    [
        ([100, 200, None, 300, 400], 0.8, 400),  # 4 of 5 needed: the fourth settled run
        ([100, 200, None, 300, None], 0.8, 1000),  # only 3 of 5 settled: the cap
        ([100, 200, None, 300, None], 0.6, 300),  # 3 of 5 needed
        ([500, 100], 0.5, 100),  # unsorted input, 1 of 2 needed
        ([None, None], 0.8, 1000),
        ([2000], 1.0, 1000),  # a settle step past the cap is capped
    ],
)
def test_the_budget_is_when_the_share_had_settled(settle, share, want) -> None:
    assert budget_at_share(settle, share, 1000) == want


def test_a_pilot_runs_scratch_at_its_own_length_and_writes_its_budgets(tmp_path) -> None:
    scenario = tmp_path / "pilot.toml"
    table = '[power_study]\ndirections = ["80-120"]\nmodes = ["paper"]\n'
    extra = "pilot_steps = 900\npilot_seeds = 2\nsettle_share = 0.5\n"
    scenario.write_text(f'extends = "{SMOKE}"\n{table}{extra}')
    out = tmp_path / "pilot"
    argv = ["--design", "pilot", "--scenario", str(scenario), "--out", str(out), "--allow-mixed"]
    assert main(argv) == 0
    settle = []
    for seed in (0, 1):
        record = json.loads(
            (out / f"paper/80-120/policy+expert/scratch/seed{seed}/summary.json").read_text()
        )
        assert record["env_steps"] == 900 and record["gap_px"] == 120.0
        assert record["transfer"]["source_gap_px"] == 80.0  # the source rule: its forgetting
        settle.append(record["curve"]["steps_to_settle"])
    (cell,) = load_pilot(out, load_scenario(scenario))
    assert cell.settle_steps == tuple(settle)
    assert cell.budget_steps == budget_at_share(settle, 0.5, 900)
    text = (out / PILOT_TABLE).read_text()
    assert f"Headline budget (the largest): {cell.budget_steps:,} env steps." in text
