"""Interventions on an SB3 DQN (agents/interventions.py): each moves only what it says."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch as th

from intersection_adapt.agents import interventions as iv
from intersection_adapt.agents.dqn import new_dqn
from intersection_adapt.config import load_scenario
from intersection_adapt.run.vecenv import make_vec_env

SMOKE = load_scenario("smoke")
OBS = np.random.default_rng(0).uniform(-1, 1, (300, 16)).astype(np.float32)


def _model(seed: int = 0):
    return new_dqn(make_vec_env(SMOKE), SMOKE, seed, stream="dqn_train")


def _q(model, target: bool = False) -> np.ndarray:
    net = model.q_net_target if target else model.q_net
    with th.no_grad():
        return net(th.as_tensor(OBS)).double().numpy()


def _params(model) -> list[np.ndarray]:
    return [p.detach().numpy().copy() for p in model.q_net.parameters()]


def test_a_value_shift_moves_every_value_and_no_greedy_action() -> None:
    model = _model()
    before = _q(model)
    iv.intervene(model, "value", 2.5, OBS, seed=1, noise=0.1)
    after = _q(model)
    np.testing.assert_allclose(after - before, 2.5, atol=1e-5)
    assert (after.argmax(axis=1) == before.argmax(axis=1)).all()
    np.testing.assert_array_equal(_q(model, target=True), after)  # the target follows


@pytest.mark.parametrize("rms", [0.5, 4.0])
def test_an_advantage_perturbation_keeps_the_value_part_and_has_the_asked_rms(rms) -> None:
    model = _model()
    before, first = _q(model), _params(model)[:2]
    iv.intervene(model, "advantage", rms, OBS, seed=3, noise=0.1)
    after = _q(model)
    np.testing.assert_allclose(after.mean(axis=1), before.mean(axis=1), atol=1e-5)
    added = after - before
    assert np.sqrt((added**2).mean()) == pytest.approx(rms, rel=1e-4)
    for a, b in zip(first, _params(model)[:2], strict=True):
        np.testing.assert_array_equal(a, b)  # the features are untouched
    np.testing.assert_array_equal(_q(model, target=True), after)


def test_a_head_reset_keeps_the_features_and_replaces_the_last_layer() -> None:
    model = _model()
    old = _params(model)
    iv.intervene(model, "head", 0.0, OBS, seed=4, noise=0.1)
    new = _params(model)
    np.testing.assert_array_equal(old[0], new[0])
    np.testing.assert_array_equal(old[1], new[1])
    assert not np.allclose(old[2], new[2])
    again = _model()
    iv.intervene(again, "head", 0.0, OBS, seed=4, noise=0.1)
    np.testing.assert_array_equal(_params(again)[2], new[2])  # seeded


def test_shrink_and_perturb_mixes_each_parameter_with_a_fresh_init() -> None:
    model = _model()
    old = _params(model)
    reset = _model()
    iv.intervene(reset, "head", 0.0, OBS, seed=7 + 1, noise=0.0)  # layer 1's fresh init, seed 8
    fresh_last = _params(reset)[2:]
    iv.intervene(model, "shrink", 0.5, OBS, seed=7, noise=0.1)
    new = _params(model)
    for o, f, n in zip(old[2:], fresh_last, new[2:], strict=True):
        np.testing.assert_allclose(n, 0.5 * o + 0.1 * f, atol=1e-6)
    assert not np.allclose(new[0], 0.5 * old[0])  # the first layer is perturbed too


#: The crossing's intervention study as shipped (``study --design interventions``, docs/dose.md).
SHIPPED = Path("results/crossing-interventions")


def _greedy(model, obs: np.ndarray) -> np.ndarray:
    with th.no_grad():
        return model.q_net(th.as_tensor(obs)).argmax(dim=1).numpy()


def test_the_shipped_value_shifts_keep_every_greedy_action_of_their_base() -> None:
    """Every value-shift variant of the shipped study, rebuilt from its base checkpoint and its
    level: its Q errors are its record's (so it is the study's variant), and at every state of
    the study's ground truth its greedy action is its base's."""
    from intersection_adapt.agents.checkpoints import load_dqn
    from intersection_adapt.studies import ground_truth as gt

    truth = gt.GroundTruth.load(SHIPPED / "ground-truth" / "ground_truth.npz")
    records = sorted(SHIPPED.glob("variants/*/*/*/value-*/summary.json"))
    assert len(records) == 30 and len(truth.obs) == 900  # 2 directions x 5 bases x 3 levels
    for path in records:
        record = json.loads(path.read_text())
        settings = record["settings"]
        model = load_dqn(Path(settings["base_checkpoint"]))
        before = _greedy(model, truth.obs)
        iv.intervene(model, "value", settings["level"], truth.obs, 0, settings["noise"])
        assert gt.q_errors(model, truth) == pytest.approx(record["q_errors"], rel=1e-6)
        np.testing.assert_array_equal(_greedy(model, truth.obs), before, err_msg=str(path))


def test_the_shipped_advantage_perturbations_leave_the_value_error_where_it_was() -> None:
    records = sorted(SHIPPED.glob("variants/*/*/*/advantage-*/summary.json"))
    assert len(records) == 30
    for path in records:
        record = json.loads(path.read_text())
        for rule in ("80", "160"):
            before, after = record["base_q_errors"], record["q_errors"]
            assert after[f"value_r{rule}"] == pytest.approx(before[f"value_r{rule}"], rel=1e-5)
            assert after[f"advantage_r{rule}"] != pytest.approx(before[f"advantage_r{rule}"])
