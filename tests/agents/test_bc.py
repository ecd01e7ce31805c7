"""Behaviour cloning: the short CI regression, the dataset, and the saved checkpoint."""

import numpy as np
import pytest
import torch as th

from intersection_adapt.agents.bc import bc_loss, collect, train_bc
from intersection_adapt.agents.dqn import new_dqn
from intersection_adapt.config import load_scenario
from intersection_adapt.harness.evaluate import evaluate, greedy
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
