"""The expert: its success rate on a short seeded run, and that the observation encodes it."""

import pytest

from intersection_adapt.env import FIRST_FLAG, IN_CROSSING, make_env
from intersection_adapt.evaluate import eval_seeds, evaluate
from intersection_adapt.expert import GapExpert
from intersection_adapt.policies import make_policy


@pytest.mark.parametrize("rule", ["gap80", "gap120"])
def test_expert_succeeds_under_its_own_rule(rule) -> None:
    env = make_env(rule)
    policy = make_policy("expert", env, env.gap_px)
    result = evaluate(policy, env, eval_seeds(env.unwrapped.scenario.evaluation.seed_offset, 7, 30))
    assert result.accuracy >= 0.95
    assert result.collision == 0.0


def test_gap80_expert_fails_the_gap120_rule_often() -> None:
    env = make_env("gap120")
    policy = make_policy("expert", env, 80.0)
    result = evaluate(policy, env, eval_seeds(env.unwrapped.scenario.evaluation.seed_offset, 7, 40))
    assert result.accuracy <= 0.75
    assert result.unsafe >= 0.25


@pytest.mark.parametrize(("gap", "flag"), [(80.0, 0), (120.0, 1)])
def test_expert_decision_is_a_function_of_the_observation(gap, flag) -> None:
    env = make_env("gap80", gap_px=gap)
    expert = GapExpert(gap)
    k = env.unwrapped.scenario.scene.observed_ado
    decisions = 0
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:
            action = expert.act(env)
            from_obs = int(obs[k + IN_CROSSING] == 1.0 or obs[k + FIRST_FLAG + flag] == 1.0)
            assert action == from_obs
            decisions += 1
            obs, _, done, _, _ = env.step(action)
    assert decisions > 20


def test_expert_rejects_a_bad_threshold() -> None:
    with pytest.raises(ValueError):
        GapExpert(-1)
