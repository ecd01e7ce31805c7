"""The supervised ceiling on a small data set: held-out episodes are whole, the labels are the
expert's, the judging can fail (a constant classifier is caught), and the command writes its
records and table."""

from __future__ import annotations

import json

import numpy as np
import pytest

from intersection_adapt.config import load_scenario
from intersection_adapt.studies import ceiling as C

SMALL = C.CeilingDesign(episodes=30, epochs=1, seeds=(0,))
SCENARIO = load_scenario("family").with_gap(120.0).with_flags("paper")


@pytest.fixture(scope="module")
def states() -> C.LabelledStates:
    return C.roll_out(SCENARIO, SMALL)


def test_the_roll_outs_repeat_and_hold_out_whole_episodes(states) -> None:
    again = C.roll_out(SCENARIO, SMALL)
    for a, b in zip(C.asdict_arrays(states), C.asdict_arrays(again), strict=True):
        np.testing.assert_array_equal(a, b)
    train, held = C.split(states, 5)
    assert set(np.unique(held.episode) % 5) == {4} and not (train.episode % 5 == 4).any()
    assert len(train.y) + len(held.y) == len(states.y)
    assert set(np.unique(states.episode)) == set(range(SMALL.episodes))


def test_the_labels_are_the_rules_expert(states) -> None:
    """A waiting state is labelled go exactly when its gap fits the rule (the expert), and
    every state in the crossing is go."""
    from intersection_adapt.world.env import GO

    waiting = states.waiting
    assert (states.y[~waiting] == GO).all()
    go = states.y[waiting] == GO
    assert (states.gap_px[waiting][go] >= SCENARIO.rule.gap_px).all()
    assert 0 < go.mean() < 0.2  # go is rare while waiting


class Constant:
    def __init__(self, action: int):
        self.action = action

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.full(len(obs), self.action)


def test_a_constant_classifier_is_caught(states) -> None:
    _, held = C.split(states, 5)
    stop_recall, _ = C.decision_scores(Constant(0), held, SCENARIO, SMALL.near_px)
    go_recall, _ = C.decision_scores(Constant(1), held, SCENARIO, SMALL.near_px)
    assert (stop_recall, go_recall) == (0.0, 1.0)
    stop, go = C.play_all([Constant(0), Constant(1)], SCENARIO, C.final_episodes(SCENARIO)[:20])
    assert stop.frozen == 1.0 and stop.accuracy == 0.0
    assert go.accuracy < 0.5


def test_nets_played_together_score_as_each_alone() -> None:
    from intersection_adapt.run.evaluate import evaluate_batched

    episodes = C.final_episodes(SCENARIO)[:30]
    nets = [Constant(0), Constant(1)]
    together = C.play_all(nets, SCENARIO, episodes)
    alone = [
        evaluate_batched(lambda obs, sim, active, n=n: n.act(obs), SCENARIO, episodes) for n in nets
    ]
    assert together == alone


def test_the_ceiling_command_writes_its_records_and_table(tmp_path, capsys) -> None:
    from intersection_adapt.ceiling import main
    from intersection_adapt.cli import run_cli

    argv = ["--scenario", "smoke", "--gap", "80", "--episodes", "20", "--epochs", "1"]
    argv += ["--seeds", "1", "--out", str(tmp_path)]
    assert run_cli(main, argv) == 0, capsys.readouterr().err
    record = json.loads((tmp_path / "gap80-paper.json").read_text())
    assert record["command"].startswith("python -m intersection_adapt.ceiling")
    assert len(record["classifiers"]) == len(C.CLASSIFIERS)
    assert record["settings"]["rule"]["gap_px"] == 80.0
    table = (tmp_path / "ceiling.md").read_text()
    assert all(c.name in table for c in C.CLASSIFIERS) and "true-state expert" in table
    before = (tmp_path / "gap80-paper.json").read_text()
    assert run_cli(main, argv) == 0  # the same command resumes: the finished cell is kept
    assert "gap80-paper.json: done before, kept" in capsys.readouterr().out
    assert (tmp_path / "gap80-paper.json").read_text() == before
    assert run_cli(main, [*argv[:3], "1000", "--out", str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()


class _Seen(Exception):
    """Stops the ceiling once it has chosen the scenario it rolls out."""


def test_the_ceiling_reads_the_inputs_as_built_under_a_standardised_scenario(monkeypatch) -> None:
    """``family`` standardises its inputs; the ceiling's "inputs as today" are the raw ones
    (its z-scored classifier is its own standardisation), so it sets the file aside."""
    seen = []

    def stop(scenario, design):
        seen.append(scenario)
        raise _Seen

    monkeypatch.setattr(C, "roll_out", stop)
    assert SCENARIO.observation.standardise  # the family's learner's inputs
    with pytest.raises(_Seen):
        C.ceiling(SCENARIO, SMALL)
    assert seen[0] == SCENARIO.with_raw_inputs() and seen[0].observation.standardise == ""
    assert seen[0].observation == load_scenario("family-v2").observation
