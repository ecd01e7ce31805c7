"""The batched simulator against the highway-env scene: the same seeds and actions give the same
observations, rewards, terminations and gap, over whole episodes, for every rule and observation
mode; and the VecEnv around it behaves as SB3's DummyVecEnv of highway-env crossings."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from intersection_adapt.config import load_scenario
from intersection_adapt.harness.evaluate import evaluate, evaluate_batched, expert_batch
from intersection_adapt.harness.vecenv import BatchedVecEnv
from intersection_adapt.seeds import eval_seeds
from intersection_adapt.vocab import FlagMode
from intersection_adapt.world.batched import OUTCOMES, BatchedCrossing
from intersection_adapt.world.env import make_env
from intersection_adapt.world.expert import GapExpert

TOL = 1e-9
SEEDS = list(range(8))
POLICIES = ("expert", "random", "go", "stop")  # safe crossings, mixed, collisions, frozen


def _actions(policy: str, sim: BatchedCrossing, gap: float, rng) -> np.ndarray:
    if policy == "expert":
        return sim.expert_actions(gap)
    if policy == "random":
        return (rng.random(sim.n) < 0.15).astype(np.int64)
    return np.full(sim.n, 1 if policy == "go" else 0)


@pytest.mark.parametrize("flags", list(FlagMode))
@pytest.mark.parametrize("gap", [80.0, 100.0, 120.0])
@pytest.mark.parametrize("policy", POLICIES)
def test_whole_episodes_agree_with_the_highway_env_scene(gap, policy, flags) -> None:
    scenario = load_scenario("smoke" if policy == "stop" else "gap80").with_gap(gap)
    scenario = scenario.with_flags(flags)
    sim = BatchedCrossing(scenario, len(SEEDS))
    envs = [make_env(scenario) for _ in SEEDS]
    reference = []
    for i, seed in enumerate(SEEDS):
        sim.reset_scene(i, seed)
        reference.append(envs[i].reset(seed=seed)[0])
    np.testing.assert_allclose(sim.observe(), np.array(reference), atol=TOL, rtol=0)
    rng, done, outcomes, steps = np.random.default_rng(7), np.zeros(len(SEEDS), bool), {}, 0
    while not done.all():
        actions = _actions(policy, sim, gap, rng)
        out = sim.step(actions, active=~done)
        for i in np.flatnonzero(~done):
            if policy == "expert":
                assert actions[i] == GapExpert(gap).act(envs[i])
            obs, _, terminated, _, info = envs[i].step(int(actions[i]))
            np.testing.assert_allclose(out["obs"][i], obs, atol=TOL, rtol=0)
            assert out["reward"][i] == info["reward_unscaled"]
            assert bool(out["terminated"][i]) == terminated
            assert OUTCOMES[out["outcome"][i]] == info["outcome"]
            if info["gap_px"] is None:
                assert np.isnan(out["gap_px"][i])
            else:
                assert abs(out["gap_px"][i] - info["gap_px"]) <= TOL or out["gap_px"][i] == np.inf
            if terminated:
                done[i] = True
                outcomes[i] = info["outcome"]
        steps += 1
        assert steps < 400
    expected = {"expert": {"safe"}, "go": {"collision", "safe", "unsafe"}, "stop": {"frozen"}}
    if policy in expected:
        assert set(outcomes.values()) <= expected[policy]
    if policy == "go":
        assert "collision" in outcomes.values()  # crashes and their impacts are covered


@pytest.mark.parametrize("flags", list(FlagMode))
@pytest.mark.parametrize("gap", [100.0, 160.0])
def test_the_family_scene_agrees_with_the_highway_env_scene(gap, flags) -> None:
    """The family's mixed headways (bunched and free cars) are drawn alike in both simulators,
    at the first fill and at every spawn, over whole expert episodes of up to 120 s."""
    scenario = load_scenario("family").with_gap(gap).with_flags(flags)
    seeds = list(range(4))
    sim = BatchedCrossing(scenario, len(seeds))
    envs = [make_env(scenario) for _ in seeds]
    for i, seed in enumerate(seeds):
        sim.reset_scene(i, seed)
        envs[i].reset(seed=seed)
    done = np.zeros(len(seeds), bool)
    while not done.all():
        actions = sim.expert_actions(gap)
        out = sim.step(actions, active=~done)
        for i in np.flatnonzero(~done):
            obs, _, terminated, _, info = envs[i].step(int(actions[i]))
            np.testing.assert_allclose(out["obs"][i], obs, atol=TOL, rtol=0)
            assert OUTCOMES[out["outcome"][i]] == info["outcome"]
            done[i] = terminated
    assert all(envs[i].unwrapped.crossed for i in range(len(seeds)))


MODES = list(FlagMode)
PATIENCE_RULES = (80.0, 120.0, 160.0)
#: k x rule x mode as a Latin square: every pair of the three appears, in 9 cases.
PATIENCE_CASES = [
    (k, rule, MODES[(k + j) % len(MODES)])
    for k in (1, 2, 3)
    for j, rule in enumerate(PATIENCE_RULES)
]


def _patience_actions(sim: BatchedCrossing, rule: float) -> np.ndarray:
    """Scene 0 the 160-px expert (over-cautious under laxer rules), 1 the rule's own expert, 2
    the 80-px expert, and scene 2 + m (m = 1, 2, 3) the rule's expert once it has let m
    acceptable gaps pass."""
    actions = sim.expert_actions(rule)
    for i, g in enumerate((160.0, rule, 80.0)):
        actions[i] = sim.expert_actions(g)[i]
    m = np.arange(sim.n) - 2
    actions[(m > 0) & (sim.rejected < m)] = 0
    return actions


@pytest.mark.parametrize(("k", "rule", "flags"), PATIENCE_CASES)
def test_patience_agrees_with_the_highway_env_rule(k, rule, flags) -> None:
    """``[rule] patience_gaps = k``: both simulators count the same rejected gaps and waiting
    time at every step, and end the same episodes frozen at the k-th rejection."""
    base = load_scenario("family").with_gap(rule).with_flags(flags)
    scenario = dataclasses.replace(base, rule=dataclasses.replace(base.rule, patience_gaps=k))
    seeds = list(range(6))
    sim = BatchedCrossing(scenario, len(seeds))
    envs = [make_env(scenario) for _ in seeds]
    for i, seed in enumerate(seeds):
        sim.reset_scene(i, seed)
        envs[i].reset(seed=seed)
    done, rejected, impatient = np.zeros(len(seeds), bool), [], 0
    while not done.all():
        actions = _patience_actions(sim, rule)
        out = sim.step(actions, active=~done)
        for i in np.flatnonzero(~done):
            obs, _, terminated, _, info = envs[i].step(int(actions[i]))
            np.testing.assert_allclose(out["obs"][i], obs, atol=TOL, rtol=0)
            assert out["reward"][i] == info["reward_unscaled"]
            assert OUTCOMES[out["outcome"][i]] == info["outcome"]
            assert bool(out["terminated"][i]) == terminated
            assert out["rejected_gaps"][i] == info["rejected_gaps"] <= k
            assert out["wait_s"][i] == pytest.approx(info["wait_s"], abs=1e-12)
            if terminated:
                done[i] = True
                rejected.append(info["rejected_gaps"])
                if info["outcome"] == "frozen":
                    assert info["rejected_gaps"] == k and envs[i].unwrapped.time < 119.9
                    impatient += 1
    assert impatient >= 1 and (k == 1 or any(0 < r < k for r in rejected))


def test_the_vecenv_matches_a_dummy_vecenv_of_highway_envs_across_resets() -> None:
    scenario = load_scenario("smoke")
    n = 4
    batched, reference = BatchedVecEnv(scenario, n), DummyVecEnv([lambda: make_env(scenario)] * n)
    batched.seed(100)
    reference.seed(100)
    np.testing.assert_allclose(batched.reset(), reference.reset(), atol=TOL, rtol=0)
    rng, ends = np.random.default_rng(3), 0
    for _ in range(150):  # several episodes per env: auto-reset continues each generator
        actions = (rng.random(n) < 0.3).astype(np.int64)
        ob, rb, db, ib = batched.step(actions)
        orf, rr, dr, ir = reference.step(actions)
        np.testing.assert_allclose(ob, orf, atol=TOL, rtol=0)
        np.testing.assert_allclose(rb, rr, atol=1e-6, rtol=0)  # float32 rewards
        np.testing.assert_array_equal(db, dr)
        for b, r in zip(ib, ir, strict=True):
            assert b["outcome"] == r["outcome"] and b["is_success"] == r["is_success"]
            if "terminal_observation" in r:
                np.testing.assert_allclose(
                    b["terminal_observation"], r["terminal_observation"], atol=TOL, rtol=0
                )
        ends += int(db.sum())
    assert ends >= 8
    experts = batched.env_method("expert_action", 80.0)
    assert experts == [int(a) for a in reference.env_method("expert_action", 80.0)]


def test_batched_evaluation_is_the_highway_evaluation() -> None:
    scenario = load_scenario("gap120")
    seeds = eval_seeds(scenario.evaluation.seed_offset, 3, 24)
    env = make_env(scenario)
    expert = GapExpert(80.0)  # the 80-px expert under the 120 rule: safe and unsafe outcomes
    slow = evaluate(lambda obs, e: expert.act(e), env, seeds)
    fast = evaluate_batched(expert_batch(80.0), scenario, seeds)
    assert fast == slow
    assert 0 < slow.accuracy < 1 and slow.unsafe > 0


def test_concat_of_taken_scenes_plays_on_exactly_as_the_scenes_would_have() -> None:
    """``take`` and ``concat`` keep every scene's state and generator: scenes split in two and
    joined in another order step on exactly like the same scenes in one simulator."""
    scenario = load_scenario("family")
    one, two = BatchedCrossing(scenario, 6), BatchedCrossing(scenario, 6)
    for sim in (one, two):
        for i in range(6):
            sim.reset_scene(i, seed=40 + i)
    order = np.array([4, 1, 5, 0, 2, 3])
    joined = BatchedCrossing.concat([two.take(order[:2]), two.take(order[2:])])
    assert joined.n == 6
    rng = np.random.default_rng(0)
    for _ in range(120):
        actions = rng.integers(2, size=6)
        a, b = one.step(actions), joined.step(actions[order])
        np.testing.assert_array_equal(a["obs"][order], b["obs"])
        np.testing.assert_array_equal(a["reward"][order], b["reward"])


@pytest.mark.parametrize(
    ("entry_px", "safe"),
    [(120.0, True), (120.0 + 1e-9, True), (120.0 - 1e-6, False), (119.0, False)],
)
def test_the_batched_outcome_at_the_rule_threshold(entry_px: float, safe: bool) -> None:
    """A crossing through a gap of exactly the rule's width is safe (``>=``), a hair less is
    unsafe: the rule table's at-threshold row, on the batched simulator."""
    scenario = load_scenario("gap120")
    sim = BatchedCrossing(scenario, 1)
    sim.reset_scene(0, seed=0)
    sim.ego_x[:] = sim.g.crossed_x_m + 0.1  # across
    sim.entry_gap[:] = entry_px / scenario.scene.px_per_m
    out = sim._outcome(sim.ego_x - 1.0)
    r = scenario.rewards
    assert bool(out["success"][0]) is safe and bool(out["crossed"][0])
    assert OUTCOMES[int(out["outcome"][0])] == ("safe" if safe else "unsafe")
    assert out["reward"][0] == (r.safe_crossing if safe else r.unsafe_crossing)


def test_the_batched_prediction_rounds_the_entry_time_up_to_a_frame() -> None:
    """``BatchedCrossing.predict_go`` enters the gap at the first frame after the exact entry
    time, as ``world.gaps.predict_go`` does (a car passes the path between the two)."""
    from intersection_adapt.world.gaps import predict_go

    scenario = load_scenario("gap80")
    sim = BatchedCrossing(scenario, 1)
    sim.reset_scene(0, seed=0)
    frame, go, v = sim.dt, scenario.scene.ego_go_speed_mps, 9.0
    a_y = -v * 3.75 * frame
    sim.alive[:] = False
    sim.alive[0, :3] = True
    sim.y[0, :3], sim.v[0, :3], sim.acc[0, :3] = [20.0, a_y, -30.0], v, 0.0
    sim.ego_x[:] = sim.g.entry_x_m - go * 3.5 * frame
    sim._prediction = None
    gap, _ = sim.predict_go()
    t = 4 * frame
    assert gap[0] == pytest.approx((a_y + v * t) - (-30.0 + v * t))
    margin = scenario.expert.safety_margin_m
    ref = predict_go(
        sim.ego_x[0], sim.y[0, :3], sim.v[0, :3], np.zeros(3), go, sim.g, margin, frame
    )
    assert gap[0] == pytest.approx(ref.gap_m)
