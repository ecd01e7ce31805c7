"""Behaviour cloning: the short CI regression, the dataset, and the saved checkpoint."""

import dataclasses

import numpy as np
import pytest
import torch as th

from intersection_adapt.agents.bc import balanced_weights, bc_loss, collect, train_bc
from intersection_adapt.agents.dqn import new_dqn
from intersection_adapt.config import load_scenario
from intersection_adapt.run.evaluate import evaluate, greedy
from intersection_adapt.seeds import eval_seeds, stream_seeds
from intersection_adapt.world.env import make_env
from intersection_adapt.world.expert import GapExpert

GAP80 = load_scenario("gap80")


def test_bc_on_a_small_expert_dataset_reaches_90_percent(tmp_path) -> None:
    env = make_env(GAP80)
    model = new_dqn(env, GAP80, seed=0, stream="bc_rollout")
    cfg = load_scenario("smoke").bc  # 40 roll-outs, 2 rounds
    n = train_bc(
        model, env, GapExpert(80.0), stream_seeds("bc_rollout", 0, cfg.episodes), cfg, seed=0
    )
    assert n > 100
    result = evaluate(
        greedy(model), make_env(GAP80), eval_seeds(GAP80.evaluation.seed_offset, 3, 50)
    )
    assert result.accuracy >= 0.9
    for q, t in zip(model.q_net.parameters(), model.q_net_target.parameters(), strict=True):
        assert th.equal(q, t)  # target network synchronised
    path = tmp_path / "bc.zip"
    model.save(path)
    assert path.stat().st_size > 0


def test_collect_labels_with_the_expert_and_perturbs() -> None:
    env = make_env(GAP80)
    cfg = load_scenario("smoke").bc
    rng = np.random.default_rng(0)
    states, labels = collect(env, GapExpert(80.0), list(range(10)), cfg, rng)
    assert states.shape == (len(labels), 16)
    assert set(np.unique(labels)) == {0, 1}


def test_bc_losses() -> None:
    q = th.tensor([[0.0, 1.0], [1.0, 0.0]])
    labels = th.tensor([1, 0])
    assert bc_loss(q, labels, "onehot").item() == 0.0
    assert bc_loss(q, th.tensor([0, 1]), "onehot").item() == 1.0
    assert bc_loss(q, labels, "ce").item() < bc_loss(q, th.tensor([0, 1]), "ce").item()
    # value targets (the dose study's bc-q bases): plain MSE on both actions
    values = th.tensor([[2.0, -1.0], [0.0, 3.0]])
    assert bc_loss(q, values, "q").item() == pytest.approx(((q - values) ** 2).mean().item())


def test_balanced_weights_give_each_label_the_same_total() -> None:
    labels = np.array([0, 0, 0, 1])
    w = balanced_weights(labels)
    np.testing.assert_allclose(w, [4 / 6, 4 / 6, 4 / 6, 2.0])
    assert w[labels == 0].sum() == pytest.approx(w[labels == 1].sum())
    np.testing.assert_allclose(balanced_weights(np.zeros(3, np.int64)), np.ones(3))  # one label


def test_weighted_losses_are_the_weighted_means_and_equal_weights_change_nothing() -> None:
    q = th.tensor([[0.2, 0.9], [0.7, 0.1], [0.4, 0.4]])
    labels = th.tensor([1, 0, 1])
    for target in ("onehot", "ce"):
        plain = bc_loss(q, labels, target)
        assert bc_loss(q, labels, target, th.ones(3)).item() == pytest.approx(plain.item())
    w = th.tensor([1.0, 0.0, 2.0])
    onehot = th.nn.functional.one_hot(labels, 2).float()
    per_state = ((q - onehot) ** 2).mean(dim=1)
    assert bc_loss(q, labels, "onehot", w).item() == pytest.approx((per_state * w).mean().item())
    ce = th.nn.functional.cross_entropy(q, labels, reduction="none")
    assert bc_loss(q, labels, "ce", w).item() == pytest.approx((ce * w).mean().item())


def test_dagger_rolls_out_the_learner_and_labels_with_the_expert() -> None:
    """A learner that never goes visits the states where the expert would have gone and then
    kept going: the expert labels them "go", which its own roll-outs never show while the ego
    waits past an open gap."""
    env = make_env(GAP80)
    cfg = dataclasses.replace(load_scenario("smoke").bc, perturbed_fraction=0.0)
    rng = np.random.default_rng(0)
    expert_states, expert_labels = collect(env, GapExpert(80.0), list(range(6)), cfg, rng)
    states, labels = collect(env, GapExpert(80.0), list(range(6)), cfg, rng, lambda obs: 0)
    waiting = states[:, 10] == states[0, 10]  # the ego's x input: still at the line
    assert waiting.all()  # the learner never moved
    assert labels.sum() > 6  # the expert said go at several waiting states per episode
    go_at_the_line = (expert_labels == 1) & (expert_states[:, 10] == states[0, 10])
    assert go_at_the_line.sum() == 6  # the expert's own roll-outs: one such state per episode
    assert len(states) > len(expert_states)


def test_dagger_and_balanced_training_run_and_differ_from_plain_bc() -> None:
    env = make_env(GAP80)
    base = load_scenario("smoke").bc
    seeds = stream_seeds("bc_rollout", 0, base.episodes)
    sizes = {}
    for name, cfg in {
        "plain": base,
        "dagger": dataclasses.replace(base, dagger=True),
        "balanced": dataclasses.replace(base, class_balanced=True),
    }.items():
        model = new_dqn(env, GAP80, seed=0, stream="bc_rollout")
        sizes[name] = (train_bc(model, env, GapExpert(80.0), seeds, cfg, seed=0), model)
    assert sizes["dagger"][0] != sizes["plain"][0]  # round 2 followed the learner
    assert sizes["balanced"][0] == sizes["plain"][0]  # the same data, weighed differently
    plain, balanced = sizes["plain"][1], sizes["balanced"][1]
    differ = [
        not th.equal(a, b)
        for a, b in zip(plain.q_net.parameters(), balanced.q_net.parameters(), strict=True)
    ]
    assert any(differ)
