"""The task family's calibration: the bounds hold, and the machinery behind them is exact."""

import numpy as np
import pytest

from intersection_adapt.config import ScenarioError, load_scenario
from intersection_adapt.run.evaluate import play_batched
from intersection_adapt.seeds import eval_seeds
from intersection_adapt.studies.calibration import (
    accuracy,
    calibrate,
    expert_policy,
    max_steps,
    observation_expert,
    play,
    random_policy,
    threshold_policy,
)
from intersection_adapt.studies.calibration_table import to_markdown
from intersection_adapt.world.batched import BatchedCrossing

FAMILY = load_scenario("family-v1")  # no patience
PATIENT = load_scenario("family").with_raw_inputs()  # patience 2, fewer wide gaps; inputs as built
SEEDS = eval_seeds(FAMILY.evaluation.seed_offset, 7, 60)
RULES = (80.0, 120.0, 160.0)


@pytest.mark.parametrize(
    "policy",
    [
        random_policy(5, len(SEEDS), max_steps(FAMILY)),
        threshold_policy(np.arange(len(SEEDS)) % 10, np.linspace(-0.9, 0.9, len(SEEDS))),
        expert_policy(120.0),
    ],
    ids=["random", "thresholds", "expert"],
)
def test_cutting_the_simulator_down_changes_no_episode(policy) -> None:
    whole = play(FAMILY, policy, SEEDS, RULES, compact_below=0.0)
    cut = play(FAMILY, policy, SEEDS, RULES, compact_below=0.9)
    for field in ("crossed", "gap", "timed_out", "rejected", "wait_s"):
        np.testing.assert_array_equal(getattr(whole, field), getattr(cut, field))


def test_a_policy_is_judged_by_the_gap_it_crossed_through() -> None:
    played = play(FAMILY, expert_policy(160.0), SEEDS, (160.0, 170.0))
    crossed, gap = played.crossed, played.gap
    assert crossed.mean() > 0.95 and (gap[crossed] >= 160).all()
    assert accuracy(played, 160.0) == 1.0
    assert accuracy(played, 170.0) < 1.0  # some crossed through gaps of 160..170 px


@pytest.mark.parametrize("k", [1, 2, 3])
def test_judging_afterwards_is_playing_with_patience(k) -> None:
    """Each policy is played once without patience and judged under every rule with patience
    k afterwards: per episode, the same outcome, rejected gaps and wait as playing it under
    that rule with patience k (``GapRule``'s counts, which the equality tests tie to
    highway-env)."""
    policies = {
        "expert160": (expert_policy(160.0), lambda sim: sim.expert_actions(160.0)),
        "expert80": (expert_policy(80.0), lambda sim: sim.expert_actions(80.0)),
    }
    for name, (factory, act) in policies.items():
        played = play(FAMILY, factory, SEEDS, RULES)
        for rule in RULES:
            scenario = FAMILY.with_gap(rule).with_patience(k)
            episodes = play_batched(scenario, SEEDS, lambda obs, sim, active, rows, a=act: a(sim))
            safe, frozen = played.judge(rule, k)
            outcomes = np.array(episodes.outcomes)
            np.testing.assert_array_equal(safe, outcomes == "safe", err_msg=f"{name} {rule}")
            np.testing.assert_array_equal(frozen, outcomes == "frozen", err_msg=f"{name} {rule}")
            j = RULES.index(rule)
            np.testing.assert_array_equal(
                np.minimum(played.rejected[:, j], k), episodes.rejected_gaps
            )
    cautious = play(FAMILY, expert_policy(160.0), SEEDS, RULES)
    assert cautious.judge(80.0, k)[1].mean() > 0.3  # the cautious expert freezes under 80


def test_the_patient_family_meets_its_bounds_on_a_few_hundred_episodes() -> None:
    """``calibrate --scenario family`` meets the bounds of issue 21 (the v1 scene with patience
    2 and fewer wide gaps): a cautious expert fails a laxer rule as a bold one fails a stricter
    rule."""
    table = calibrate(PATIENT, [80.0, 120.0, 160.0], episodes=300, search_episodes=20)
    failed = [c for c in table["checks"] if not c["met"]]
    assert not failed, failed
    rows = table["rows"]
    # the rules really differ, both ways: a bold expert fails stricter rules, a cautious one
    # laxer rules
    assert rows["expert80"]["80"] > rows["expert80"]["120"] > rows["expert80"]["160"]
    assert rows["expert160"]["160"] > rows["expert160"]["120"] > rows["expert160"]["80"]
    assert rows["expert160"]["80"] <= 0.6
    # the observation carries every rule: computed from it alone, each rule is met
    assert min(rows[f"observed{r}"][r] for r in ("80", "120", "160")) >= 0.95
    assert sum(c["check"].startswith("observation expert") for c in table["checks"]) == 3
    single = table["single_input"]
    assert max(single[m][r]["accuracy"] for m in ("paper", "none") for r in ("80", "160")) <= 0.6
    # the oracle's own flag solves its rule: the leak the paper and none modes remove
    assert single["oracle"]["120"]["accuracy"] >= 0.95
    assert single["oracle"]["120"]["input_name"] == "flag 120 px"
    outcomes = table["outcomes"]
    assert outcomes["expert160"]["80"]["frozen_share"] > 0.3
    assert outcomes["expert80"]["80"]["median_delay_s"] == 0.0
    # a cautious expert never goes before the rule's own expert on the same traffic
    assert outcomes["expert160"]["120"]["median_delay_s"] >= 0.0
    markdown = to_markdown(table)
    assert "| check |" in markdown and "with patience 2 " in markdown
    assert len({(c["check"], c["bound"]) for c in table["checks"]}) == len(table["checks"])


def test_the_observation_expert_is_the_expert_when_the_observation_holds_the_state() -> None:
    """Along the 160-px expert's episodes, every 5 steps: with every ado car set to the scene's
    speed without acceleration, the observation expert's action equals the true expert's in
    every scene whose cars the observation all shows (at most ``observed_ado``, all within
    range), for a bold and a cautious rule; it reads the observation only (no simulator is
    passed). On the traffic as it is, it agrees almost everywhere."""
    scene, n = PATIENT.scene, len(SEEDS)
    sim = BatchedCrossing(PATIENT, n)
    for i, seed in enumerate(SEEDS):
        sim.reset_scene(i, seed)
    checked = agree = total = 0
    for step in range(150):
        if step % 5 == 0:
            for rule in (80.0, 160.0):
                total += n
                agree += int(
                    (
                        observation_expert(PATIENT, rule)(None)(sim.observe(), None, step)
                        == sim.expert_actions(rule)
                    ).sum()
                )
            plain = sim.take(np.arange(n))
            plain.v = np.where(plain.alive, scene.ado_speed_mps, plain.v)
            plain.acc = np.zeros_like(plain.acc)
            shown = (plain.alive.sum(axis=1) <= scene.observed_ado) & np.where(
                plain.alive, np.abs(plain.y) < scene.observation_range_m, True
            ).all(axis=1)
            for rule in (80.0, 160.0):
                ours = observation_expert(PATIENT, rule)(None)(plain.observe(), None, step)
                np.testing.assert_array_equal(ours[shown], plain.expert_actions(rule)[shown])
            checked += int(shown.sum())
        sim.step(sim.expert_actions(160.0))
    assert checked > 10 * n  # most states are fully shown
    assert agree / total > 0.97


def test_without_patience_a_cautious_expert_passes_every_laxer_rule() -> None:
    """The blindness issue 21 fixes, kept measurable: the v1 family without patience."""
    seeds = eval_seeds(FAMILY.evaluation.seed_offset, 3, 200)
    cautious = play(FAMILY, expert_policy(160.0), seeds, RULES)
    reference = play(FAMILY, expert_policy(80.0), seeds, RULES).wait_s
    lax = cautious.outcomes(80.0, 0, reference)
    assert lax["accuracy"] > 0.95 and lax["frozen_share"] == 0.0
    assert lax["median_delay_s"] > 3.0 and lax["rejected_gaps_mean"] > 1.0
    assert cautious.outcomes(80.0, 1, reference)["accuracy"] <= 0.6


def test_a_rule_no_gap_reaches_is_refused() -> None:
    with pytest.raises(ScenarioError, match="largest reachable gap is 250 px"):
        calibrate(FAMILY, [80.0, 300.0], episodes=10, search_episodes=10)


class _Seen(Exception):
    """Stops the calibration once it has chosen its scenario."""


def test_the_calibration_reads_the_inputs_as_built_under_a_standardised_scenario(
    monkeypatch,
) -> None:
    """The observation expert decodes raw inputs, so ``calibrate`` sets a ``standardise`` file
    aside (``family``'s learner standardises its inputs)."""
    from intersection_adapt.studies import calibration

    seen = []

    def stop(scenario, rule, what="gap"):
        seen.append(scenario)
        raise _Seen

    monkeypatch.setattr(calibration, "check_gap", stop)
    family = load_scenario("family")
    assert family.observation.standardise
    with pytest.raises(_Seen):
        calibrate(family, [80.0], episodes=10, search_episodes=10)
    assert seen[0] == family.with_raw_inputs()
