"""The transfer study's analysis: claims by AUC per mode and target, tables and the figure."""

import json
from pathlib import Path

import numpy as np
import pytest

from intersection_adapt.analysis import family
from intersection_adapt.analysis.claim_inputs import INCONCLUSIVE, ReportConfig
from intersection_adapt.analysis.claims import FAILS, HOLDS
from intersection_adapt.records.curves import CurvePoint, to_csv


def _run(
    root: Path,
    flags: str,
    gap: float,
    regime: str,
    seed: int,
    base: str,
    auc: float,
    curve: list[float] | None = None,
    settle: int | None = None,
):
    """One run's record; its curve ``curve`` (one point per 500 steps) or ``auc`` throughout."""
    folder = root / flags / f"gap{gap:g}" / regime / f"seed{seed}" / base
    folder.mkdir(parents=True)
    curve = curve or [auc] * 3
    points = [CurvePoint(500 * i, 50 * i, 0.0, a, 0.0, 0.0, 0.0, 0.0) for i, a in enumerate(curve)]
    (folder / "curve.csv").write_text(to_csv(points))
    transfer = {
        "auc": auc,
        "jumpstart": auc - 0.2,
        "transfer_ratio": None,
        "final_accuracy": auc,
        "forgetting": None if base == "scratch" else 0.01,
        "steps_to_reach": 500 if auc > 0.9 else None,
        "steps_to_settle": settle,
        "training_outcomes": {"safe": 5, "unsafe": 1, "collision": 3, "frozen": 0},
    }
    record = {
        "commit": "a" * 40,
        "settings": {
            "observation": {"flags": flags},
            "evaluation": {"settle_lower_bound": 0.85, "curve_episodes": 200},
        },
        "gap_px": gap,
        "regime": regime,
        "seed": seed,
        "base": base,
        "transfer": transfer,
    }
    (folder / "summary.json").write_text(json.dumps(record))


@pytest.fixture
def study(tmp_path) -> Path:
    rng = np.random.default_rng(0)
    for seed in range(6):
        for flags in ("paper", "none"):
            _run(tmp_path, flags, 120.0, "policy+expert", seed, "dqn", 0.9 + 0.01 * seed)
            _run(tmp_path, flags, 120.0, "policy+expert", seed, "scratch", 0.3 + 0.01 * seed)
            _run(tmp_path, flags, 120.0, "policy+expert", seed, "bc", 0.2 + 0.2 * rng.random())
        _run(tmp_path, "paper", 120.0, "policy", seed, "dqn", 0.5)
    return tmp_path


def test_claims_follow_the_auc_per_mode_and_target(study) -> None:
    f = family.load_family(study)
    rows = {(c, w): v for c, w, _, v in family.claims_rows(f, ReportConfig())}
    assert rows[(family.CLAIMS[0][0], "paper, 80 -> 120 px")] == HOLDS  # dqn > scratch always
    assert rows[(family.CLAIMS[2][0], "none, 80 -> 120 px")] == HOLDS  # dqn > bc always
    bc = rows[(family.CLAIMS[1][0], "paper, 80 -> 120 px")]  # bc around scratch's 0.3
    assert bc in (INCONCLUSIVE, FAILS)
    assert len(rows) == len(family.CLAIMS) * 2
    # dqn reached 90% (0.9+) at 500 steps in every seed, bc never: dqn first, bc does not hold
    assert rows[(family.CLAIMS[3][0], "paper, 80 -> 120 px")] == FAILS


def test_a_base_that_is_worse_everywhere_does_not_hold(tmp_path) -> None:
    for seed in range(5):
        _run(tmp_path, "paper", 160.0, "policy+expert", seed, "dqn", 0.1)
        _run(tmp_path, "paper", 160.0, "policy+expert", seed, "scratch", 0.6)
    f = family.load_family(tmp_path)
    _, verdict = family.compare(
        f, "paper", 160.0, "dqn", "scratch", ReportConfig(), "policy+expert"
    )
    assert verdict == FAILS


def test_tables_and_figure(study, tmp_path) -> None:
    f = family.load_family(study)
    table = family.metrics_table(f, ReportConfig())
    assert table.count("\n") == 2 + 6  # header, rule, 2 modes x 3 bases
    assert "| paper, 120 px | dqn | 6 |" in table
    ablation = family.ablation_table(f, ReportConfig())
    assert "| paper, 120 px | dqn | policy | 6 |" in ablation
    family.curves_figure(f, tmp_path / "fig.png")
    assert (tmp_path / "fig.png").stat().st_size > 0


def test_the_dqn_base_holds_sooner_by_the_stopping_time_with_the_old_settle_beside(
    tmp_path,
) -> None:
    """Rule 1 for family v1: DQN's bound holds for 3 evaluations from 1,000 steps, then its
    last evaluation dips (no old settle); BC settles at the budget's last point. By the old
    reading BC settles sooner; by steps to hold DQN is sooner, and the row shows both."""
    dips = [0.5, 0.6, 0.97, 0.97, 0.97, 0.97, 0.5]  # the bound of 0.97 over 200: 0.936
    late = [0.5, 0.5, 0.5, 0.5, 0.97, 0.97, 0.97]
    for seed in range(5):
        _run(tmp_path, "paper", 120.0, "policy+expert", seed, "dqn", 0.8, dips)
        _run(tmp_path, "paper", 120.0, "policy+expert", seed, "bc", 0.6, late, settle=2000)
        _run(tmp_path, "paper", 120.0, "policy+expert", seed, "scratch", 0.2)
    f = family.load_family(tmp_path)
    assert [
        r.transfer["steps_to_hold"] for r in f.cell("paper", 120.0, "policy+expert", "dqn")
    ] == [2000] * 5
    assert f.cell("paper", 120.0, "policy+expert", "bc")[0].transfer["steps_to_hold"] == 3000
    assert (
        family.load_family(tmp_path, hold_evaluations=5).runs[0].transfer["steps_to_hold"] is None
    )
    rows = {(c, w): (m, v) for c, w, m, v in family.claims_rows(f, ReportConfig(resamples=200))}
    text, verdict = rows[(family.CLAIMS[4][0], "paper, 80 -> 120 px")]
    assert verdict == HOLDS
    assert text.startswith("steps to hold: dqn 5/5 (median 2k), bc 5/5 (median 3k)")
    assert "; old, from the budget's end: steps to settle: dqn 0/5, bc 5/5 (median 2k)" in text
    assert text.endswith("-> does not hold")
