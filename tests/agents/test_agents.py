"""RegimeDQN: who acts per episode, the losses, and the SB3 fine-tuning traps at load time."""

import numpy as np
import pytest

from intersection_adapt.agents.checkpoints import load_dqn
from intersection_adapt.agents.dqn import RegimeDQN, new_dqn
from intersection_adapt.config import load_scenario
from intersection_adapt.run.adapt import retrain_overrides
from intersection_adapt.world.env import make_env
from intersection_adapt.world.expert import expert_from_obs

SMOKE = load_scenario("smoke")


def _tiny(regime: str, **overrides) -> RegimeDQN:
    env = make_env(SMOKE)
    model = new_dqn(
        env, SMOKE, seed=0, stream="dqn_train", policy_kwargs={"net_arch": [16]}, **overrides
    )
    model.set_regime(regime, 80.0, SMOKE)
    return model


class _Log:
    """Wraps ``_sample_action`` to log the behaviour and action of every step."""

    def __init__(self, model: RegimeDQN):
        self.rows = []
        original = model._sample_action

        def logged(*args, **kwargs):
            actions, buffer = original(*args, **kwargs)
            obs = model._last_obs
            self.rows.append(
                (
                    model.behaviour(0),
                    int(actions[0]),
                    int(expert_from_obs(obs, SMOKE, 80.0)[0]),
                    int(model.episodes_started[0]),
                )
            )
            return actions, buffer

        model._sample_action = logged


def test_behaviours_alternate_per_episode() -> None:
    model = _tiny("random+expert")
    log = _Log(model)
    model.learn(400)
    episodes = {}
    for behaviour, action, expert, episode in log.rows:
        episodes.setdefault(episode, set()).add(behaviour)
        if behaviour == "expert":
            assert action == expert
    assert len(episodes) >= 4
    for episode, behaviours in episodes.items():
        assert behaviours == {("random", "expert")[episode % 2]}
    random_actions = [a for b, a, _, _ in log.rows if b == "random"]
    assert 0 < np.mean(random_actions) < 1


def test_policy_episodes_follow_the_network_without_random_warm_up() -> None:
    model = _tiny(
        "policy", exploration_initial_eps=0.0, exploration_final_eps=0.0, learning_starts=10_000
    )
    log = _Log(model)
    model.learn(100)
    obs_actions = [a for _, a, _, _ in log.rows]
    assert len(set(obs_actions)) == 1  # an untrained greedy net does one thing, not random


@pytest.mark.parametrize("loss", ["huber", "mse"])
def test_training_runs_with_either_loss(loss) -> None:
    model = _tiny("expert", learning_starts=50)
    model.loss = loss
    before = [p.detach().clone() for p in model.q_net.parameters()]
    model.learn(300)
    assert model._n_updates > 0
    assert any(
        not np.allclose(a, b.detach())
        for a, b in zip(before, model.q_net.parameters(), strict=True)
    )


def test_load_overrides_exploration_and_keeps_the_regime(tmp_path) -> None:
    model = _tiny("random+expert")
    model.learn(200)
    path = tmp_path / "m.zip"
    model.save(path)
    env = make_env(SMOKE)
    loaded = load_dqn(path, env, cls=RegimeDQN, **retrain_overrides(SMOKE))
    assert loaded.regime == "random+expert" and loaded.expert_gap_px == 80.0
    assert loaded.exploration_initial_eps == SMOKE.adapt.exploration_eps
    loaded.set_regime("policy", 80.0, SMOKE)
    loaded.learn(50)
    assert loaded.exploration_rate == pytest.approx(SMOKE.adapt.exploration_eps)  # not 1.0
    for a, b in zip(model.q_net.parameters(), load_dqn(path).q_net.parameters(), strict=True):
        np.testing.assert_array_equal(a.detach().numpy(), b.detach().numpy())


def test_learning_rate_override_reaches_the_optimiser_at_the_first_train_step(tmp_path) -> None:
    model = _tiny("expert")
    path = tmp_path / "m.zip"
    model.save(path)
    loaded = load_dqn(
        path, make_env(SMOKE), cls=RegimeDQN, learning_rate=3e-3, learning_starts=20, train_freq=4
    )
    loaded.set_regime("expert", 80.0, SMOKE)
    assert loaded.policy.optimizer.param_groups[0]["lr"] == pytest.approx(SMOKE.dqn.learning_rate)
    loaded.learn(40)
    assert loaded.policy.optimizer.param_groups[0]["lr"] == pytest.approx(3e-3)


def test_replay_buffer_is_not_in_the_checkpoint(tmp_path) -> None:
    model = _tiny("expert")
    model.learn(200)
    path = tmp_path / "m.zip"
    model.save(path)
    loaded = load_dqn(path, make_env(SMOKE), cls=RegimeDQN)
    assert model.replay_buffer.size() > 0
    assert loaded.replay_buffer.size() == 0


def test_expert_episodes_use_the_true_state_expert_for_any_threshold() -> None:
    env = make_env(SMOKE.with_gap(100.0))
    model = new_dqn(env, SMOKE, seed=0, stream="dqn_train", policy_kwargs={"net_arch": [16]})
    model.set_regime("expert", 100.0, SMOKE)
    inner = model.get_env().envs[0].unwrapped
    rows = []
    original = model._sample_action

    def logged(*args, **kwargs):
        expected = inner.expert_action(100.0)
        actions, buffer = original(*args, **kwargs)
        rows.append((int(actions[0]), expected))
        return actions, buffer

    model._sample_action = logged
    model.learn(300)
    assert len(rows) == 300 and all(a == e for a, e in rows)
    assert {a for a, _ in rows} == {0, 1}


def _weights_after(model, step, gradient_steps: int = 30) -> list[np.ndarray]:
    import copy

    state = copy.deepcopy(model.policy.state_dict())
    opt_state = copy.deepcopy(model.policy.optimizer.state_dict())
    rng = np.random.get_state()
    step(gradient_steps, 64)
    after = [p.detach().numpy().copy() for p in model.q_net.parameters()]
    model.policy.load_state_dict(state)
    model.policy.optimizer.load_state_dict(opt_state)
    np.random.set_state(rng)
    return after


def test_our_train_is_sb3s_update_and_fused_adam_the_same_update() -> None:
    from stable_baselines3 import DQN

    model = _tiny("random+expert", learning_starts=50)
    model.learn(400)
    for group in model.policy.optimizer.param_groups:  # SB3's own Adam: learn left it fused
        group["fused"], group["foreach"] = None, None
    before = [p.detach().numpy().copy() for p in model.q_net.parameters()]
    sb3 = _weights_after(model, lambda g, b: DQN.train(model, g, b))
    assert any(not np.array_equal(a, b) for a, b in zip(before, sb3, strict=True))  # it trained
    assert model.policy.optimizer.param_groups[0]["fused"] is None
    model.fused_adam = False
    ours = _weights_after(model, model.train)
    for a, b in zip(sb3, ours, strict=True):
        np.testing.assert_array_equal(a, b)  # bit for bit
    model.fused_adam = True
    fused = _weights_after(model, model.train)
    for a, b in zip(sb3, fused, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)
