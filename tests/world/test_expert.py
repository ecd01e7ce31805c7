"""The expert: its success rate on a short seeded run, and that the observation encodes it."""

import pytest

from intersection_adapt.agents.policies import make_policy
from intersection_adapt.run.evaluate import evaluate
from intersection_adapt.seeds import eval_seeds
from intersection_adapt.world.env import FIRST_FLAG, IN_CROSSING, make_env
from intersection_adapt.world.expert import GapExpert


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


def test_expert_works_for_a_threshold_with_no_observation_flag() -> None:
    """Given a 22 m (110 px) gap arriving at the crossing, the 100-px expert goes and the 120-px
    expert waits; neither reads an observation flag (there is none for 100 or 110 px)."""
    from tests.conftest import scene

    env = scene("gap80", [13.0, -9.0, -40.0], speed_mps=0.0)  # 13 - (-9) = 22 m = 110 px
    crossing = env.unwrapped
    assert 100.0 not in crossing.scenario.flag_gaps_px
    gap_px = crossing.predict_go().gap_m * crossing.scenario.scene.px_per_m
    assert 100.0 <= gap_px < 120.0
    assert GapExpert(100.0).act(env) == crossing.expert_action(100.0) == 1
    assert GapExpert(120.0).act(env) == 0


@pytest.mark.parametrize(("gap", "least_accuracy"), [(100.0, 0.9), (140.0, 0.5)])
def test_expert_is_never_unsafe_at_thresholds_without_a_flag(gap, least_accuracy) -> None:
    """The true-state expert never crosses unsafely or crashes, whatever its threshold; at 140
    px today's headways (at most 150 px) often bring no wide enough gap within 60 s, so the
    rest of its episodes freeze (the task family of a later issue widens the headways)."""
    env = make_env("gap80", gap_px=gap)
    result = evaluate(make_policy("expert", env, gap), env, eval_seeds(1_000_000, 7, 20))
    assert result.unsafe == 0.0 and result.collision == 0.0
    assert result.accuracy >= least_accuracy
    assert result.accuracy + result.frozen == pytest.approx(1.0)
