"""The Monte-Carlo ground truth: exact returns, re-seeded futures, adaptive roll-outs, errors."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch as th

from intersection_adapt.config import load_scenario
from intersection_adapt.studies import ground_truth as gt
from intersection_adapt.world.batched import BatchedCrossing

GAMMA = 0.99


@pytest.fixture(scope="module")
def family():
    return load_scenario("family-v1")


@pytest.fixture(scope="module")
def states(family) -> BatchedCrossing:
    rng = np.random.default_rng(0)
    seeds = list(range(500, 700))
    expert = gt.sample_states(family, gt.expert_policy(80.0), seeds[:100], 20, 0.2, rng)
    random = gt.sample_states(family, gt.random_policy(rng), seeds[100:], 20, 0.2, rng)
    return BatchedCrossing.concat([expert, random])


def _reference_return(states, row, action, seed, gap_px) -> float:
    """One scene alone, stepped to its end without any batching or compaction."""
    sim = states.take(np.array([row]))
    sim.scenario = states.scenario.with_gap(gap_px)
    sim.rngs = [np.random.default_rng(seed)]
    total, discount, a = 0.0, 1.0, np.array([action])
    while True:
        out = sim.step(a)
        total += discount * out["reward"][0] * sim.scenario.rewards.scale
        discount *= GAMMA
        if out["terminated"][0]:
            return total
        a = sim.expert_actions(gap_px)


def test_sampled_states_are_live_and_as_many_as_asked(family, states) -> None:
    assert states.n == 40
    out = states.take(np.arange(states.n))._outcome(states.ego_x.copy())
    assert not out["terminated"].any()  # a terminal state has no Q to estimate
    with pytest.raises(ValueError, match="2 episodes gave"):
        gt.sample_states(family, gt.expert_policy(80.0), [1, 2], 1000, 0.2, np.random.default_rng())


def test_batched_returns_equal_one_scene_at_a_time(states) -> None:
    """Compaction and batching change no return: every (scene, action) of a mixed batch, whose
    futures end at very different times, equals the same future stepped alone."""
    rows = np.repeat(np.arange(states.n), 2)
    actions = np.tile([0, 1], states.n)
    seeds = 1000 + np.arange(rows.size)
    for gap in (80.0, 120.0):
        got = gt.returns(states, rows, actions, seeds, gap, GAMMA)
        cases = zip(rows, actions, seeds, strict=True)
        want = [_reference_return(states, r, a, s, gap) for r, a, s in cases]
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        assert got.min() >= -20.0 - 1e-9 and got.max() <= 3.0 + 1e-9


def test_futures_are_deterministic_given_the_generator_and_differ_when_reseeded(states) -> None:
    check = gt.determinism_check(states, 80.0, GAMMA, states.n)
    assert check["max_abs_replay_difference"] == 0.0
    assert check["max_abs_reseeded_difference"] > 0.1


def test_rollouts_double_until_the_standard_error_is_small(states) -> None:
    def seed_of(idx):
        return 7_000 + np.asarray(idx)

    loose = gt.estimate(states, 120.0, GAMMA, seed_of, 4, 4, 1.0)
    assert (loose.rollouts == 4).all()
    tight = gt.estimate(states, 120.0, GAMMA, seed_of, 4, 64, 0.01)
    # every pair is either below the bar or at the cap; pairs with noisy futures got more
    assert (tight.converged | (tight.rollouts == 64)).all()
    assert tight.rollouts.max() > 4 and set(np.unique(tight.rollouts)) <= {4, 8, 16, 32, 64}
    assert (tight.se[tight.converged] < 0.01 * tight.spread).all()
    # a pair's first roll-outs are the same futures in both estimates (indexed per pair)
    same = tight.rollouts == 4
    np.testing.assert_allclose(tight.q[same], loose.q[same])
    # its value is the mean of its futures
    row, action = 3, 0
    futures = [
        _reference_return(states, row, action, int(seed_of((2 * row + action) * 4 + j)), 120.0)
        for j in range(4)
    ]
    assert loose.q[row, action] == pytest.approx(np.mean(futures), abs=1e-12)
    assert loose.se[row, action] == pytest.approx(np.std(futures, ddof=1) / 2, abs=1e-12)


def _table(states, q: np.ndarray) -> gt.GroundTruth:
    n = states.n
    return gt.GroundTruth(
        obs=states.observe(),
        source=np.array(["a"] * (n // 2) + ["b"] * (n - n // 2)),
        rules_px=np.array([80.0, 120.0]),
        q=q,
        se=np.zeros_like(q),
        rollouts=np.full(q.shape, 8),
        expert_action=np.stack([states.expert_actions(80.0), states.expert_actions(120.0)]),
        spread=q.reshape(2, -1).std(axis=1),
    )


def test_q_errors_per_rule_action_and_source(states, tmp_path) -> None:
    rng = np.random.default_rng(1)
    q = rng.normal(size=(2, states.n, 2))
    table = _table(states, q)
    table.save(tmp_path / "gt.npz")
    loaded = gt.GroundTruth.load(tmp_path / "gt.npz")
    np.testing.assert_array_equal(loaded.q, q)
    lookup = {tuple(o): i for i, o in enumerate(table.obs.tolist())}
    if len(lookup) < states.n:
        pytest.skip("two sampled states share an observation")
    # a model that returns the source rule's values exactly
    exact = th.tensor(q[0], dtype=th.float32)

    def q_net(obs):
        return exact[[lookup[tuple(o)] for o in obs.tolist()]]

    errors = gt.q_errors(SimpleNamespace(q_net=q_net), loaded)
    assert errors["mse_r80"] == pytest.approx(0.0, abs=1e-12)
    assert errors["mse_r120"] == pytest.approx(float(((q[0] - q[1]) ** 2).mean()), rel=1e-6)
    on_expert = (q[0] - q[1])[np.arange(states.n), table.expert_action[1]] ** 2
    assert errors["mse_expert_r120"] == pytest.approx(float(on_expert.mean()), rel=1e-6)
    b = table.source == "b"
    assert errors["mse_r120_from_b"] == pytest.approx(float(((q[0] - q[1])[b] ** 2).mean()), 1e-6)
    described = loaded.describe(0.05)
    assert described["states"] == states.n
    assert described["states_per_source"] == {"a": states.n // 2, "b": states.n - states.n // 2}
    assert described["per_rule"]["120"]["rollouts_total"] == 8 * 2 * states.n


@pytest.mark.parametrize("steps_left", [1, 3])
def test_the_q_of_an_ego_already_crossing_an_empty_lane_by_hand(family, steps_left) -> None:
    """An ego inside the crossing with the lane empty, ``steps_left`` policy steps from the far
    side: going earns ``steps_left - 1`` progress steps then the safe crossing, discounted;
    stopping first costs one no-progress step and then the same, one step later."""
    sim = BatchedCrossing(family, 1)
    sim.reset_scene(0, seed=0)
    sim.alive[:] = False  # an empty lane (cars spawned later are far upstream)
    per_step = family.scene.ego_go_speed_mps / family.scene.policy_hz  # 2.2 m
    sim.ego_x[:] = sim.g.crossed_x_m - per_step * steps_left + 0.1
    sim.entry_gap[:] = np.inf  # it entered an unbounded gap
    sim._prediction = None
    r, s, g = family.rewards, family.rewards.scale, GAMMA
    go = sum(g**t * r.progress_step for t in range(steps_left - 1))
    go = s * (go + g ** (steps_left - 1) * r.safe_crossing)
    stop = s * r.no_progress_step + g * go
    est = gt.estimate(sim, 80.0, GAMMA, lambda i: 1000 + i, initial=4, maximum=8, se_share=0.05)
    assert est.q[0, 1] == pytest.approx(go, rel=1e-12)
    assert est.q[0, 0] == pytest.approx(stop, rel=1e-12)
    assert est.se[0].max() == 0.0  # nothing random happens before it has crossed


def _by_hand_table() -> gt.GroundTruth:
    """A table by hand: 3 states (2 from the expert, 1 random), rules 80 and 120 px."""
    q = np.array([[[1.0, 2.0], [3.0, 5.0], [-1.0, 0.0]], [[0.0, 4.0], [2.0, 2.0], [1.0, 3.0]]])
    se = np.array([[[0.1, 0.2], [0.3, 0.1], [0.4, 0.1]], [[0.5, 0.1], [0.1, 0.1], [0.2, 0.3]]])
    rollouts = np.array([[[8, 16], [8, 8], [32, 8]], [[8, 8], [8, 8], [8, 64]]])
    return gt.GroundTruth(
        obs=np.zeros((3, 16), np.float32),
        source=np.array(["expert", "expert", "random"]),
        rules_px=np.array([80.0, 120.0]),
        q=q,
        se=se,
        rollouts=rollouts,
        expert_action=np.array([[1, 1, 0], [0, 1, 1]]),
        spread=np.array([2.0, 1.0]),
    )


def test_the_table_describes_itself_by_hand() -> None:
    d = _by_hand_table().describe(share=0.1)
    assert d["states"] == 3 and d["states_per_source"] == {"expert": 2, "random": 1}
    assert d["rules_px"] == [80.0, 120.0]
    assert d["per_rule"]["80"] == {
        "spread": 2.0,
        "max_se": 0.4,
        "median_se": pytest.approx(0.15),
        "max_se_share_of_spread": 0.2,
        "pairs_below_share": 3,  # 0.1, 0.1, 0.1 < 0.2
        "pairs": 6,
        "rollouts_min": 8,
        "rollouts_median": 8.0,
        "rollouts_max": 32,
        "rollouts_total": 80,
        "q_min": -1.0,
        "q_max": 5.0,
    }
    assert d["per_rule"]["120"]["pairs_below_share"] == 0  # none below 0.1 * 1.0
    assert d["per_rule"]["120"]["rollouts_total"] == 104 and d["per_rule"]["120"]["q_max"] == 4.0


def test_a_table_saves_loads_and_finds_its_rules(tmp_path) -> None:
    table = _by_hand_table()
    table.save(tmp_path / "t.npz")
    back = gt.GroundTruth.load(tmp_path / "t.npz")
    for name in table.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(back, name), getattr(table, name))
    assert table.rule(80.0) == 0 and table.rule(120.0) == 1 and table.rule(120.0 + 1e-12) == 1
    with pytest.raises(ValueError):
        table.rule(100.0)


def test_q_errors_of_a_model_by_hand() -> None:
    class Net(th.nn.Module):
        def forward(self, x):
            return th.tensor([[1.0, 2.0], [3.0, 3.0], [0.0, 0.0]]) + 0 * x[:, :2]

    errors = gt.q_errors(SimpleNamespace(q_net=Net()), _by_hand_table())
    # rule 80: squared errors [[0, 0], [0, 4], [1, 0]]; rule 120: [[1, 4], [1, 1], [1, 9]]
    assert errors == {
        "mse_r80": pytest.approx(5 / 6),
        "mse_expert_r80": pytest.approx((0 + 4 + 1) / 3),
        "mse_r80_from_expert": pytest.approx(4 / 4),
        "mse_r80_from_random": pytest.approx(1 / 2),
        "mse_r120": pytest.approx(17 / 6),
        "mse_expert_r120": pytest.approx((1 + 1 + 9) / 3),
        "mse_r120_from_expert": pytest.approx(7 / 4),
        "mse_r120_from_random": pytest.approx(10 / 2),
        # value: V = mean of the two actions; the advantage part: the centred values' error;
        # value + advantage = the MSE over actions
        "value_r80": pytest.approx(1.25 / 3),
        "advantage_r80": pytest.approx(2.5 / 6),
        # every true go-minus-stop (1, 2, 1) beyond twice its SE (0.45, 0.63, 0.82); the model's
        # argmax (1, 0 on the tie, 0) matches the truth's (1, 1, 1) once
        "agreement_r80": pytest.approx(1 / 3),
        "clear_states_r80": 3,
        "value_r120": pytest.approx(1.75),
        "advantage_r120": pytest.approx(6.5 / 6),
        # the second state's true gap is 0: not clear; of the other two the first matches
        "agreement_r120": pytest.approx(1 / 2),
        "clear_states_r120": 2,
    }
    assert errors["value_r80"] + errors["advantage_r80"] == pytest.approx(errors["mse_r80"])


def test_the_behaviour_policies(family) -> None:
    sim = BatchedCrossing(family, 400)
    for i in range(sim.n):
        sim.reset_scene(i, 9000 + i)
    obs = sim.observe()
    expert = sim.expert_actions(80.0)
    np.testing.assert_array_equal(gt.expert_policy(80.0)(sim, obs), expert)
    rng = np.random.default_rng(3)
    random = gt.random_policy(rng)(sim, obs)
    assert random.shape == (400,) and set(random.tolist()) == {0, 1}
    assert 150 < random.sum() < 250  # uniform
    never = gt.perturbed_expert(80.0, 0.0, np.random.default_rng(1))(sim, obs)
    np.testing.assert_array_equal(never, expert)
    always = gt.perturbed_expert(80.0, 1.0, np.random.default_rng(1))(sim, obs)
    draw = np.random.default_rng(1)
    draw.random(400)
    np.testing.assert_array_equal(always, draw.integers(2, size=400))  # every action redrawn
    half = gt.perturbed_expert(80.0, 0.5, np.random.default_rng(2))(sim, obs)
    assert 0 < (half != expert).sum() < 400

    class Net(th.nn.Module):
        def forward(self, x):
            return th.stack([x[:, 0], -x[:, 0]], dim=1)  # go (1) where the first input < 0

    greedy = gt.model_policy(SimpleNamespace(q_net=Net()))(sim, obs)
    np.testing.assert_array_equal(greedy, (obs[:, 0] < 0).astype(int))


def test_sampling_keeps_each_state_with_its_probability_and_in_episode_order(family) -> None:
    seeds = list(range(800, 810))
    every = gt.sample_states(
        family, gt.expert_policy(80.0), seeds, 30, 1.0, np.random.default_rng(0), batch=4
    )
    first = BatchedCrossing(family, 4)
    for i in range(4):
        first.reset_scene(i, seeds[i])
    np.testing.assert_array_equal(every.observe()[:4], first.observe())  # the first step's scenes
    assert every.n == 30
    for rng_state in (0, 1):
        again = gt.sample_states(
            family,
            gt.expert_policy(80.0),
            seeds,
            30,
            1.0,
            np.random.default_rng(rng_state),
            batch=4,
        )
        np.testing.assert_array_equal(
            again.observe(), every.observe()
        )  # keep_prob 1: no draw matters
    sparse = gt.sample_states(
        family, gt.expert_policy(80.0), seeds, 5, 0.05, np.random.default_rng(0)
    )
    assert sparse.n == 5


# Written against the survivors of mutmut run 6 (docs/testing.md).


def test_estimate_rolls_out_only_the_pairs_asked_each_future_once(states) -> None:
    """Two pairs, never converged (``se_share`` 0), so 2 then 2 then 4 roll-outs each: every
    pair's roll-out indices ``pair * maximum + j`` are ``j = 0..7`` once, none repeated."""
    seen: list[int] = []

    def seed_of(index: np.ndarray) -> np.ndarray:
        seen.extend(int(i) for i in index)
        return 1000 + index

    pairs = np.array([[3, 1], [0, 0]])
    est = gt.estimate(states, 80.0, GAMMA, seed_of, 2, 8, 0.0, pairs=pairs)
    assert sorted(seen) == list(range(16))
    assert est.q.shape == est.se.shape == est.rollouts.shape == est.converged.shape == (2,)
    np.testing.assert_array_equal(est.rollouts, [8, 8])
    one = gt.returns(states, np.repeat([3], 8), np.ones(8, int), 1000 + np.arange(8), 80.0, GAMMA)
    assert est.q[0] == pytest.approx(one.mean(), rel=1e-12)
    assert est.se[0] == pytest.approx(one.std(ddof=1) / np.sqrt(8), rel=1e-9)
    assert est.spread == pytest.approx(float(est.q.std()), rel=1e-12)
    np.testing.assert_array_equal(est.converged, [False, False])  # se_share 0: never


def test_estimate_is_the_same_in_small_chunks_and_stops_each_pair_when_it_converges(
    states, monkeypatch
) -> None:
    """Roll-outs computed 3 rows at a time give the same values. Of these five pairs only
    (30, stop) has a random future (its standard error after 4 roll-outs 0.140, after 16
    0.114; the spread of the values about 5.45): a target of 0.03 x spread (0.16) stops it
    after the first round, 0.02 (0.11) never does, and it runs to the cap."""

    def seed_of(index: np.ndarray) -> np.ndarray:
        return 2000 + index

    pairs = np.array([[1, 0], [2, 1], [5, 1], [30, 0], [33, 1]])
    whole = gt.estimate(states, 120.0, GAMMA, seed_of, 4, 16, 0.0, pairs=pairs)
    monkeypatch.setattr(gt, "CHUNK_ROWS", 3)
    chunked = gt.estimate(states, 120.0, GAMMA, seed_of, 4, 16, 0.0, pairs=pairs)
    np.testing.assert_array_equal(chunked.q, whole.q)
    np.testing.assert_array_equal(chunked.se, whole.se)
    stops = gt.estimate(states, 120.0, GAMMA, seed_of, 4, 16, 0.03, pairs=pairs)
    np.testing.assert_array_equal(stops.rollouts, [4, 4, 4, 4, 4])
    assert stops.converged.all() and stops.se[3] > 0.1
    capped = gt.estimate(states, 120.0, GAMMA, seed_of, 4, 16, 0.02, pairs=pairs)
    np.testing.assert_array_equal(capped.rollouts, [4, 4, 4, 16, 4])
    np.testing.assert_array_equal(capped.converged, [True, True, True, False, True])


def test_the_standard_error_is_the_sample_deviation_over_root_k() -> None:
    x = np.array([[1.0, 3.0], [2.0, 2.0], [0.0, 5.0]])
    mean, se = gt._mean_se(x.sum(axis=1), (x**2).sum(axis=1), np.array([2, 2, 2]))
    np.testing.assert_allclose(mean, x.mean(axis=1))
    np.testing.assert_allclose(se, x.std(axis=1, ddof=1) / np.sqrt(2))


def test_the_determinism_record_names_its_pairs_and_measures_differences_not_sums(states) -> None:
    check = gt.determinism_check(states, 80.0, GAMMA, 3)
    assert check["pairs"] == 6  # three scenes, both actions
    assert check["max_abs_replay_difference"] == 0.0
    rows, acts = np.repeat(np.arange(3), 2), np.tile([0, 1], 3)
    first = gt.returns(states, rows, acts, None, 80.0, GAMMA)
    reseeded = gt.returns(states, rows, acts, np.arange(6) + 1, 80.0, GAMMA)
    assert check["max_abs_reseeded_difference"] == float(np.abs(first - reseeded).max())


def test_decompose_weighs_both_actions_errors_and_counts_clear_states_strictly() -> None:
    q = np.array([[0.0, 3.0], [0.0, 2.0], [0.0, 1.0], [0.0, 1.0]])
    se = np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.0], [0.0, 0.6]])  # gap_se 1, 1, 0.5, 0.6
    hat = np.array([[0.0, 1.0], [1.0, 0.0], [0.0, 1.0], [1.0, 0.0]])
    d = gt.decompose(hat, q, se)
    # |gap| 3 > 2 is clear; 2 = 2 * 1 and 1 = 2 * 0.5 are not (strict); 1 < 2 * 0.6 is not
    assert d["clear_states"] == 1 and d["agreement"] == 1.0
    assert np.isnan(gt.decompose(hat, q, np.ones_like(q) * 10)["agreement"])  # none clear


def test_sampling_moves_through_the_seeds_and_keeps_only_live_scenes(family) -> None:
    """``batch=1``: each episode in turn, so three short episodes run out with an error that
    counts them; keep_prob 1 past every termination keeps live scenes only."""
    seeds = [800, 801, 802]
    with pytest.raises(ValueError, match="3 episodes gave"):
        gt.sample_states(
            family, gt.expert_policy(80.0), seeds, 10_000, 1.0, np.random.default_rng(0), batch=1
        )
    every = gt.sample_states(
        family, gt.expert_policy(80.0), seeds * 10, 200, 1.0, np.random.default_rng(0), batch=2
    )
    out = every.take(np.arange(every.n))._outcome(every.ego_x.copy())
    assert every.n == 200 and not out["terminated"].any()
    assert all(isinstance(g, np.random.Generator) for g in every.rngs)


def test_sampling_draws_one_keep_per_scene_and_batches_64_by_default(family) -> None:
    """At the first step, the kept scenes are those whose own draw fell below keep_prob (one
    draw per scene, in row order); past the first 64 episodes, the default batch decides."""
    seeds = list(range(900, 1100))
    got = gt.sample_states(family, gt.expert_policy(80.0), seeds, 20, 0.5, np.random.default_rng(0))
    first = BatchedCrossing(family, 64)
    for i in range(64):
        first.reset_scene(i, seeds[i])
    rows = np.flatnonzero(np.random.default_rng(0).random(64) < 0.5)[:20]
    np.testing.assert_array_equal(got.observe(), first.observe()[rows])
    args = (family, gt.expert_policy(80.0), seeds, 60, 0.02)
    default = gt.sample_states(*args, np.random.default_rng(1))
    explicit = gt.sample_states(*args, np.random.default_rng(1), batch=64)
    np.testing.assert_array_equal(default.observe(), explicit.observe())


def test_sampling_follows_the_policy_it_is_given_on_its_observations(family) -> None:
    """Policies that read their observations: one that always waits keeps the ego where it
    started in every kept state; one that always goes moves it."""

    def wait(sim, obs: np.ndarray) -> np.ndarray:
        return (obs[:, 0] > 1e9).astype(int)  # reads obs, always 0 (stop)

    def go(sim, obs: np.ndarray) -> np.ndarray:
        return (obs[:, 0] < 1e9).astype(int)  # reads obs, always 1 (go)

    seeds, rng = list(range(900, 910)), np.random.default_rng(0)
    start = BatchedCrossing(family, 1)
    start.reset_scene(0, 900)
    waited = gt.sample_states(family, wait, seeds, 100, 1.0, rng)
    np.testing.assert_array_equal(waited.ego_x, np.full(waited.n, start.ego_x[0]))
    went = gt.sample_states(family, go, seeds, 20, 1.0, rng)
    assert (went.ego_x != start.ego_x[0]).any()
