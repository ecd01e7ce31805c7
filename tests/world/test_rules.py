"""The reward table of the gap rules, and the wrapper around the env."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from intersection_adapt.config import RewardConfig
from intersection_adapt.world.env import CrossingEnv, make_env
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
    assert rule._saved_kwargs == {"gap_px": 0.5, "rewards": rewards}  # gymnasium's spec
    _, info = rule.reset(seed=0)
    assert info["is_success"] is False
