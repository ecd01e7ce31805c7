"""The reward table of the gap rules, and the wrapper around the env."""

import dataclasses
import itertools

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from intersection_adapt.config import RewardConfig, RuleConfig, load_scenario
from intersection_adapt.world.env import CrossingEnv, make_env
from intersection_adapt.world.expert import GapExpert
from intersection_adapt.world.rules import GapRule, judge

R = RewardConfig()


def _info(**kw):
    base = {"crashed": False, "crossed": False, "frozen": False, "progress": False}
    return base | {"gap_px": None} | kw


@pytest.mark.parametrize(
    ("info", "gap_px", "reward", "success", "kind"),
    [
        (_info(crossed=True, gap_px=100.0), 80, 3000.0, True, "safe"),
        (_info(crossed=True, gap_px=100.0), 120, -9500.0, False, "unsafe"),
        (_info(crossed=True, gap_px=80.0), 80, 3000.0, True, "safe"),  # at the threshold
        (_info(crossed=True, gap_px=79.9), 80, -9500.0, False, "unsafe"),
        (_info(crashed=True), 80, -9500.0, False, "collision"),
        (_info(crashed=True, crossed=True, gap_px=200.0), 80, -9500.0, False, "collision"),
        (_info(frozen=True), 120, -20000.0, False, "frozen"),
        (_info(progress=True), 80, -1.0, False, "progress"),
        (_info(), 80, -6.0, False, "waiting"),
    ],
)
def test_reward_table(info, gap_px, reward, success, kind) -> None:
    outcome = judge(info, gap_px, R)
    assert (outcome.reward, outcome.success, outcome.kind) == (reward, success, kind)


def test_wrapper_keeps_spaces_and_scales_rewards(gap80) -> None:
    bare = CrossingEnv(gap80)
    wrapped = GapRule(CrossingEnv(gap80), gap_px=120, rewards=RewardConfig(scale=0.001))
    assert wrapped.observation_space == bare.observation_space
    assert wrapped.action_space == bare.action_space
    wrapped.reset(seed=0)
    _, reward, _, _, info = wrapped.step(0)
    assert info["reward_unscaled"] == -6.0
    assert reward == pytest.approx(-0.006)
    assert info["is_success"] is False


def test_bad_threshold_is_rejected(gap80) -> None:
    with pytest.raises(ValueError, match="gap_px must be positive"):
        GapRule(CrossingEnv(gap80), gap_px=0)


def test_make_env_applies_the_rule() -> None:
    assert make_env("gap80").gap_px == 80.0
    assert make_env("gap120").gap_px == 120.0
    assert make_env("gap80", gap_px=120).gap_px == 120.0


# --- properties ------------------------------------------------------------------------------

GAPS = st.floats(min_value=0.0, max_value=500.0, allow_nan=False)


@given(entered=GAPS, low=GAPS, high=GAPS)
def test_the_judge_is_monotone_in_the_rule(entered, low, high) -> None:
    """A crossing safe under a stricter rule is safe under every laxer one; and one unsafe under
    a laxer rule is unsafe under every stricter one."""
    low, high = sorted((low, high))
    info = {"crashed": False, "crossed": True, "gap_px": entered, "frozen": False}
    lax, strict = judge(info, low, RewardConfig()), judge(info, high, RewardConfig())
    assert strict.success <= lax.success
    assert lax.success == (entered >= low) and strict.success == (entered >= high)


@given(rule=GAPS, entered=GAPS, wider=GAPS)
def test_the_judge_is_monotone_in_the_gap_entered(rule, entered, wider) -> None:
    entered, wider = sorted((entered, wider))
    info = {"crashed": False, "crossed": True, "frozen": False}
    narrow = judge({**info, "gap_px": entered}, rule, RewardConfig())
    wide = judge({**info, "gap_px": wider}, rule, RewardConfig())
    assert narrow.success <= wide.success
    assert narrow.reward <= wide.reward


def test_the_rule_records_its_arguments_and_resets_success(gap80) -> None:
    rewards = RewardConfig(scale=0.5)
    rule = GapRule(CrossingEnv(gap80), gap_px=0.5, rewards=rewards)  # any positive gap
    saved = {"gap_px": 0.5, "rewards": rewards, "patience_gaps": 0}
    assert rule._saved_kwargs == saved  # gymnasium's spec
    _, info = rule.reset(seed=0)
    assert info["is_success"] is False


# --- patience: acceptable gaps let pass ---------------------------------------------------------


def _patient(k: int, gap_px: float = 80.0):
    scenario = load_scenario("family").with_gap(gap_px)
    return make_env(dataclasses.replace(scenario, rule=RuleConfig(gap_px, patience_gaps=k)))


def test_rejected_gaps_are_the_open_windows_that_closed_on_a_waiting_ego() -> None:
    """Counted independently: an ego that always stops, the expert's go-signal at every state;
    each run of go-signals that ends is one rejected gap, and the k-th ends the episode."""
    for seed in range(3):
        env = _patient(0)
        env.reset(seed=seed)
        signal = [env.unwrapped.gap_open(80.0)]
        counts, done = [], False
        while not done:
            _, _, done, _, info = env.step(0)
            signal.append(env.unwrapped.gap_open(80.0))
            counts.append(info["rejected_gaps"])
        closed = [int(a and not b) for a, b in itertools.pairwise(signal)]
        assert counts == list(np.cumsum(closed))
        assert info["outcome"] == "frozen" and counts[-1] >= 3  # ran out the 120 s
        assert info["wait_s"] == pytest.approx(len(counts) / 5)  # every step waited
        for k in (1, 2, 3):
            env = _patient(k)
            env.reset(seed=seed)
            steps, done = 0, False
            while not done:
                _, _, done, _, info = env.step(0)
                steps += 1
            assert steps == counts.index(k) + 1  # frozen at the k-th rejection
            assert info["outcome"] == "frozen" and info["rejected_gaps"] == k
            assert info["reward_unscaled"] == -20000.0


def test_an_ego_that_goes_at_its_first_gap_rejects_none_and_waits_until_it_goes() -> None:
    env = _patient(1)
    env.reset(seed=4)
    expert = GapExpert(80.0)
    steps, go_at, done = 0, None, False
    while not done:
        action = expert.act(env)
        if action == 1 and go_at is None:
            go_at = steps
        _, _, done, _, info = env.step(action)
        steps += 1
    assert info["outcome"] == "safe" and info["rejected_gaps"] == 0
    assert info["wait_s"] == pytest.approx(go_at / 5)


def test_patience_must_be_a_count() -> None:
    for bad in (-1, 1.5):
        with pytest.raises(ValueError, match="patience_gaps"):
            GapRule(CrossingEnv(load_scenario("gap80")), gap_px=80.0, patience_gaps=bad)
