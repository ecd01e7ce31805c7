"""The batched simulator against the highway-env scene: the same seeds and actions give the same
observations, rewards, terminations, gap, rejected gaps and waiting time, over whole episodes,
for every rule and observation mode; and the VecEnv around it behaves as SB3's DummyVecEnv of
highway-env crossings. The episodes are replayed from a recording of highway-env
(``highway_episodes.py``, in milliseconds), and a ``whole`` test plays them again on highway-env
and requires the recording."""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from intersection_adapt.config import load_scenario
from intersection_adapt.run.evaluate import evaluate, evaluate_batched, expert_batch
from intersection_adapt.run.vecenv import BatchedVecEnv
from intersection_adapt.seeds import eval_seeds
from intersection_adapt.world import kinematics
from intersection_adapt.world.batched import OUTCOMES, BatchedCrossing
from intersection_adapt.world.env import make_env
from intersection_adapt.world.expert import GapExpert
from tests.world import highway_episodes

TOL = 1e-9
FROZEN = OUTCOMES.index("frozen")
CASES = {c.name: c for c in highway_episodes.cases()}
RECORDED = highway_episodes.load()


def _replay(case: highway_episodes.Case, rec: dict[str, np.ndarray]) -> None:
    """Play the recorded actions on ``BatchedCrossing`` and require, at every step of every
    live scene, what highway-env returned and what its experts would have done (the arrays are
    padded as ``highway_episodes.record`` pads them and compared whole, once per field)."""
    sim = BatchedCrossing(case.build(), len(case.seeds))
    for i, seed in enumerate(case.seeds):
        sim.reset_scene(i, seed)
    pad = highway_episodes.blank(sim.n, len(case.expert_gaps), rec["obs"].shape[2])
    played = {key: [] for key in pad}
    first, done = sim.observe(), np.zeros(sim.n, bool)
    for t in range(rec["actions"].shape[1]):
        a = ~done
        experts = np.stack([sim.expert_actions(g) for g in case.expert_gaps], axis=1)
        out = sim.step(np.where(a, rec["actions"][:, t], 0), active=a)
        out = {**out, "actions": rec["actions"][:, t], "experts": experts}
        for key, value in pad.items():
            live = a.reshape(-1, *([1] * (value.ndim - 1)))
            played[key].append(np.where(live, out[key], value))
        done |= out["terminated"]
    assert done.all()
    got = {key: np.stack(v, axis=1) for key, v in played.items()}
    np.testing.assert_allclose(first, rec["obs"][:, 0], atol=TOL, rtol=0)
    np.testing.assert_allclose(got["obs"], rec["obs"][:, 1:], atol=TOL, rtol=0, err_msg="obs")
    np.testing.assert_allclose(got["wait_s"], rec["wait_s"], atol=1e-12, rtol=0)
    for key in ("experts", "reward", "terminated", "outcome", "rejected_gaps"):
        np.testing.assert_array_equal(got[key], rec[key], err_msg=key)
    gap, ref = got["gap_px"], rec["gap_px"]
    entered = ~np.isnan(ref)
    np.testing.assert_array_equal(np.isnan(gap), ~entered, err_msg="gap logged")
    gap, ref = gap[entered], ref[entered]
    assert ((gap == ref) | (np.abs(gap - ref) <= TOL) | (gap == np.inf)).all()


@pytest.mark.parametrize("name", list(CASES))
def test_whole_episodes_agree_with_the_recorded_highway_env_scene(name) -> None:
    """Every policy, rule and mode of the original scene; the family's mixed headways (bunched
    and free cars, drawn alike at the first fill and at every spawn); and patience (both
    simulators count the same rejected gaps and waiting time, and end the same episodes frozen
    at the k-th rejection), replayed from ``highway_episodes.npz``."""
    _replay(CASES[name], RECORDED[name])


def _outcomes(rec: dict[str, np.ndarray]) -> set[str]:
    return {OUTCOMES[o] for o in rec["outcome"][rec["terminated"]]}


def test_the_recorded_cases_cover_what_they_stand_for() -> None:
    """Each policy ends the episodes it is there for: the expert crosses safely, always going
    collides, always waiting runs out the limit, and patience freezes some episodes at the k-th
    rejection and lets others cross having rejected fewer."""
    assert set(RECORDED) == set(CASES)
    expected = {"expert": {"safe"}, "go": {"collision", "safe", "unsafe"}, "stop": {"frozen"}}
    for name, case in CASES.items():
        outcomes = _outcomes(RECORDED[name])
        if case.policy in expected:
            assert outcomes <= expected[case.policy], name
        if case.policy == "go":
            assert "collision" in outcomes, name  # crashes and their impacts are covered
        if case.policy == "patience":
            rec, k = RECORDED[name], case.patience
            ended = rec["terminated"]
            rejected, frozen = rec["rejected_gaps"][ended], rec["outcome"][ended] == FROZEN
            assert frozen.any() and (rejected[frozen] == k).all(), name
            assert (rejected <= k).all() and (k == 1 or ((rejected > 0) & (rejected < k)).any())


@pytest.mark.whole
@pytest.mark.parametrize("name", list(CASES))
def test_the_recorded_episodes_are_what_highway_env_plays_now(name) -> None:
    """The recording is the scene's: every case played again on highway-env gives the stored
    arrays (re-record with ``python -m tests.world.highway_episodes`` after a scene change)."""
    fresh, stored = highway_episodes.record(CASES[name]), RECORDED[name]
    assert set(fresh) == set(stored)
    for key, value in fresh.items():
        np.testing.assert_allclose(value, stored[key], atol=TOL, rtol=0, err_msg=key)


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


def test_concat_of_nothing_and_a_full_scene_are_clear_errors() -> None:
    with pytest.raises(ValueError, match=r"^concat needs at least one simulator$"):
        BatchedCrossing.concat([])
    sim = BatchedCrossing(load_scenario("gap80"), 2)
    sim.reset_scene(1, seed=0)
    free = int((~sim.alive[1]).sum())
    sim._place(1, [-1000.0 - 10 * j for j in range(free)])  # every slot of scene 1 taken
    assert sim.alive[1].all()
    with pytest.raises(RuntimeError, match=rf"^scene 1: more than {sim.capacity} ado cars$"):
        sim._place(1, [-5000.0])
    with pytest.raises(RuntimeError, match=rf"^scene 1: more than {sim.capacity} ado cars$"):
        sim._place_one(np.array([0, 1]), -5000.0)


def test_one_car_placed_in_many_scenes_at_once_is_placed_as_one_scene_at_a_time() -> None:
    """``_place_one`` over scenes with and without cars (a slot freed mid-row) leaves every
    per-scene array as ``_place(i, [y])`` scene by scene does."""
    one, each = (BatchedCrossing(load_scenario("gap80"), 4) for _ in range(2))
    for sim in (one, each):
        for i in range(4):
            sim.reset_scene(i, seed=i)
        sim.alive[2, 1] = False  # scene 2's first free slot is now slot 1
        sim.alive[3] = False
        sim.last[3] = -1
    scenes = np.array([0, 2, 3])
    one._place_one(scenes, -40.0)
    for i in scenes:
        each._place(int(i), [-40.0])
    assert one.alive[2, 1] and one.last[2] == 1 and one.leader[3, 0] == -1
    for name in BatchedCrossing.PER_SCENE:
        np.testing.assert_array_equal(getattr(one, name), getattr(each, name), err_msg=name)


def test_the_elementwise_helpers_equal_their_scalar_references_at_the_edges() -> None:
    """``_not_zero`` is highway-env's ``not_zero`` (at 0, on both sides of and at the eps);
    ``_extrapolate`` and ``_gap_at_crossing`` are ``world.gaps``' (a braking car past and
    before its stop, a car exactly at the crossing, a side with no car)."""
    from highway_env.utils import not_zero

    from intersection_adapt.world.gaps import extrapolate, gap_at_crossing

    xs = np.array([0.0, 1e-2, -1e-2, 5e-3, -5e-3, 0.5, -0.5, 1e-3, -1e-3])
    assert kinematics._not_zero(xs).tolist() == [not_zero(float(x)) for x in xs]
    y, v = np.array([[-40.0, -20.0, 0.0, 5.0]]), np.array([[10.0, 8.0, 9.0, 0.0]])
    a = np.array([[-4.0, 0.0, 2.0, -1.0]])  # stops at 2.5 s; steady; speeding up; at rest
    for t in (0.5, 2.5, 4.0):
        np.testing.assert_allclose(
            kinematics._extrapolate(y, v, a, np.array([[t]])),
            [extrapolate(y[0], v[0], a[0], t)],
            atol=1e-12,
        )
    rows = np.array(
        [[-30.0, 0.0, 12.0, 40.0], [-30.0, -10.0, 12.0, 40.0], [-30.0, -10.0, -5.0, 40.0]]
    )
    alive = np.array(
        [[True, True, True, False], [True, True, True, True], [True, True, True, False]]
    )
    got = kinematics._gap_at_crossing(rows, alive)
    assert got.tolist() == [gap_at_crossing(r[m]) for r, m in zip(rows, alive, strict=True)]
    assert got[0] == 30.0  # the car at exactly 0 has reached the crossing
    assert got[2] == np.inf  # no car past the crossing


def _one_scene(name: str = "gap80") -> BatchedCrossing:
    sim = BatchedCrossing(load_scenario(name), 1)
    sim.reset_scene(0, seed=0)
    sim.alive[:], sim.leader[:], sim.last[:] = False, -1, -1  # an empty lane
    sim._prediction = None
    return sim


def test_the_egos_state_predicates_at_their_edges() -> None:
    """Waiting is at the start (within 1e-6); in the crossing is ``|x|`` below half the lane
    plus half a car; the expert goes once committed (moved off the start), in the crossing or
    at an open gap, and waits otherwise."""
    sim = _one_scene()
    g = sim.g
    sim.ego_x[:] = g.ego_start_x_m + 1e-7
    assert sim.waiting()[0] and not sim.in_crossing()[0]
    sim.ego_x[:] = g.ego_start_x_m + 0.5
    assert not sim.waiting()[0]
    edge = g.half_lane_m + g.car_length_m / 2
    sim.ego_x[:] = -(edge - 0.05)
    assert sim.in_crossing()[0]
    sim.ego_x[:] = edge
    assert not sim.in_crossing()[0]
    # committed but short of the crossing, the lane closed by a car at the path: still go
    sim.ego_x[:] = g.ego_start_x_m + 0.5
    sim.alive[0, 0], sim.y[0, 0], sim.v[0, 0], sim.acc[0, 0] = True, -2.0, 9.0, 0.0
    sim._prediction = None
    assert not sim.gap_open(80.0)[0] and sim.expert_actions(80.0)[0] == 1
    sim.ego_x[:] = g.ego_start_x_m
    sim._prediction = None
    assert sim.expert_actions(80.0)[0] == 0


def test_a_gap_of_exactly_the_rule_is_open() -> None:
    sim = _one_scene()
    px = sim.scenario.scene.px_per_m
    fits = np.array([True])
    assert sim.gap_open(80.0, (np.array([80.0 / px]), fits))[0]
    assert not sim.gap_open(80.0, (np.array([80.0 / px - 1e-9]), fits))[0]
    assert not sim.gap_open(80.0, (np.array([200.0 / px]), np.array([False])))[0]


def test_progress_and_crossing_at_their_edges() -> None:
    sim = _one_scene()
    g = sim.g
    sim.ego_x[:] = g.crossed_x_m
    assert sim._outcome(sim.ego_x - 0.5)["crossed"][0]
    sim.ego_x[:] = g.ego_start_x_m + 0.5
    out = sim._outcome(sim.ego_x - 0.5)
    assert out["progress"][0] and not out["crossed"][0]
    assert not sim._outcome(sim.ego_x.copy())["progress"][0]  # standing still is no progress


def test_the_observation_clips_what_lies_beyond_its_range() -> None:
    """Cars and the ego beyond the observation range read as +-1, and the far side at most 1."""
    from intersection_adapt.world.observation import EGO_X, EGO_Y, TO_FAR_SIDE

    sim = _one_scene()
    k, r = sim.scenario.scene.observed_ado, sim.scenario.scene.observation_range_m
    sim.alive[0, :2] = True
    sim.y[0, :2] = [-3 * r, 3 * r]
    sim.ego_x[:], sim.ego_y[:] = -2 * r, 2 * r
    obs = sim.observe()[0]
    assert obs[:2].tolist() == [-1.0, 1.0] and (obs[2:k] == 1.0).all()  # no car: 1
    assert (obs[k + EGO_X], obs[k + EGO_Y], obs[k + TO_FAR_SIDE]) == (-1.0, 1.0, 1.0)
    sim.ego_x[:], sim.ego_y[:] = 2 * r, -2 * r
    obs = sim.observe()[0]
    assert (obs[k + EGO_X], obs[k + EGO_Y], obs[k + TO_FAR_SIDE]) == (1.0, -1.0, 0.0)


def test_the_idm_by_hand_for_a_slow_free_car_and_a_car_on_its_leaders_bumper() -> None:
    from intersection_adapt.world import batched

    sim = _one_scene()
    target = sim.scenario.scene.ado_speed_mps
    sim._place(0, [-10.0, -10.5])  # the second car 0.5 m behind the first: brakes at the limit
    sim.v[0, :2] = [0.5, 0.5]
    acc = sim._idm()[0, :2]
    assert acc[0] == pytest.approx(batched.COMFORT_ACC_MAX * (1 - (0.5 / target) ** 4))
    assert acc[1] == -batched.ACC_MAX
