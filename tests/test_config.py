"""Scenario files: every one loads and builds an env; bad files fail with a clear message."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from intersection_adapt.config import SCENARIO_DIR, ScenarioError, deep_merge, load_scenario
from intersection_adapt.world.env import make_env

SCENARIOS = sorted(SCENARIO_DIR.glob("*.toml"))


def test_the_required_scenarios_exist() -> None:
    assert {"gap80", "gap120", "smoke"} <= {p.stem for p in SCENARIOS}


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_every_scenario_loads_and_builds_an_env(path: Path) -> None:
    scenario = load_scenario(path)
    env = make_env(scenario)
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape
    assert env.unwrapped.scenario == scenario


def test_gap120_differs_from_gap80_only_in_its_rule() -> None:
    a, b = load_scenario("gap80"), load_scenario("gap120")
    assert (a.rule.gap_px, b.rule.gap_px) == (80.0, 120.0)
    assert a.scene == b.scene and a.rewards == b.rewards and a.expert == b.expert


def test_deep_merge_keeps_sibling_keys() -> None:
    base = {"scene": {"a": 1, "b": 2}, "x": 1}
    assert deep_merge(base, {"scene": {"b": 3}}) == {"scene": {"a": 1, "b": 3}, "x": 1}
    assert base == {"scene": {"a": 1, "b": 2}, "x": 1}


def test_extends_merges_deeply(tmp_path: Path, gap80) -> None:
    (tmp_path / "gap80.toml").write_text((SCENARIO_DIR / "gap80.toml").read_text())
    child = tmp_path / "child.toml"
    child.write_text('extends = "gap80"\n[scene]\nmax_duration_s = 5.0\n')
    s = load_scenario(child)
    assert s.scene.max_duration_s == 5.0
    assert s.scene.ado_speed_mps == gap80.scene.ado_speed_mps
    assert s.name == "child"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[scene]\nmax_duration = 5.0\n", "unknown key 'scene.max_duration'"),
        ("[rule]\ngap = 80\n", "unknown key 'rule.gap'"),
        ("colour = 'red'\n", "unknown key 'colour'"),
        ("[scene]\npolicy_hz = 5.5\n", "'scene.policy_hz' must be a whole number"),
        ("[rule]\ngap_px = 'wide'\n", "'rule.gap_px' must be a number"),
        ("[scene]\nfast = 1\n", "'scene.fast' must be true or false"),
        ("scene = 3\n", "'scene' must be a table"),
        ("[scene\n", "not valid TOML"),
        ("extends = 'nowhere'\n", "no such scenario file"),
        ("[dose_study]\nladder_steps = [200, 1]\n", "'dose_study.ladder_steps' must be increasing"),
        ("[dose_study]\nregimes = ['oracle']\n", "unknown regime 'oracle'"),
        ("[dose_study]\ngt_rollouts = 1\n", "2 <= gt_rollouts <= gt_max_rollouts"),
        ("[dose_study]\nregime_seeds = []\n", "'dose_study.regime_seeds' must not be empty"),
        ("[dose_study]\nbcq_seeds = [-1]\n", "'dose_study.bcq_seeds'"),
        ("[observation]\nflags = 'leaky'\n", "'observation.flags' must be one of"),
        ("[sim]\nbackend = 'gpu'\n", "'sim.backend' must be one of"),
        ("[sim]\nensemble_size = 0\n", "'sim.ensemble_size' must be positive"),
        ("[transfer_study]\nbases = ['dqn', 'ppo']\n", "'transfer_study.bases' must be one of"),
        ("[base_study]\nkinds = ['dqn', 'scratch']\n", "scratch is no base"),
        ("[power_study]\ndirections = ['80to160']\n", "a direction is 'SOURCE-TARGET' in px"),
        ("[power_study]\ndirections = ['80-80']\n", "two different positive rules"),
        ("[power_study]\ndirections = []\n", "'power_study.directions' must not be empty"),
        ("[power_study]\nablation_kinds = ['scratch']\n", "scratch has no base to ablate"),
        ("[power_study]\nsettle_share = 1.5\n", "'power_study.settle_share'"),
        ("[base_study]\nsources_px = []\n", "'base_study.sources_px' must not be empty"),
        ("[base_study]\nmodes = ['oracle', 'x']\n", "'base_study.modes' must be one of"),
        ("[observation]\nflags = 3\n", "'observation.flags' must be a string"),
        ("[rule]\ngap_px = -1\n", "'rule.gap_px' must be positive"),
        ("[rule]\npatience_gaps = -1\n", "'rule.patience_gaps' must be at least 0"),
        ("[rule]\npatience_gaps = 1.5\n", "'rule.patience_gaps' must be a whole number"),
    ],
)
def test_bad_files_name_the_problem_and_the_file(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert message in str(err.value)
    assert "bad.toml" in str(err.value) or "nowhere" in str(err.value)


def test_a_file_outside_scenarios_can_extend_a_shipped_scenario(tmp_path: Path) -> None:
    mine = tmp_path / "elsewhere" / "mine.toml"
    mine.parent.mkdir()
    mine.write_text('extends = "family"\n[rule]\ngap_px = 100.0\n')
    s, family = load_scenario(mine), load_scenario("family")
    assert s.rule.gap_px == 100.0 and s.scene == family.scene and s.name == "mine"


def test_a_parent_beside_the_file_wins_over_a_shipped_one(tmp_path: Path) -> None:
    (tmp_path / "family.toml").write_text("[scene]\nmax_duration_s = 7.0\n")
    (tmp_path / "child.toml").write_text('extends = "family"\n')
    assert load_scenario(tmp_path / "child.toml").scene.max_duration_s == 7.0


def test_the_patient_family_is_the_v1_family_with_patience_2_and_fewer_wide_gaps() -> None:
    """``family-v2`` (the shipped studies' ``family``) extends ``family-v1`` (the shipped
    transfer study's scenario) by patience and a smaller mean excess of the free headways, by
    its bases' training (budget, regime, BC variant, the bases study) and by the power study's
    adaptation budget only; it keeps its bases in their own folder; the dose study stays on
    v1."""
    v1, family = load_scenario("family-v1"), load_scenario("family-v2")
    assert (v1.rule.patience_gaps, family.rule.patience_gaps) == (0, 2)
    assert (v1.scene.long_headway_mean_m, family.scene.long_headway_mean_m) == (14.0, 12.0)
    assert family == dataclasses.replace(
        v1,
        name="family-v2",
        description=family.description,
        rule=v1.rule.__class__(gap_px=80.0, patience_gaps=2),
        scene=dataclasses.replace(v1.scene, long_headway_mean_m=12.0),
        bases_folder="family-v2",
        train=dataclasses.replace(
            v1.train, steps=1_200_000, regime="policy+expert", keep_best=True
        ),
        adapt=dataclasses.replace(v1.adapt, steps=1_000_000),
        bc=dataclasses.replace(v1.bc, episodes=3200, rounds=16, dagger=True, class_balanced=True),
        base_study=family.base_study,
    )
    assert v1.bases_folder == "family" and load_scenario("family-dose").rule.patience_gaps == 0


def test_the_family_is_the_patient_family_with_the_learner_the_study_chose() -> None:
    """``family`` is ``family-v2`` with the learnability study's chosen learner and nothing else:
    the second arm's settings (family-learn-margin: observation, [dqn], [evaluation], [train]),
    the BC arm's ([bc]), and a bases folder of its own; scene, rules and adaptation unchanged."""
    v2, family = load_scenario("family-v2"), load_scenario("family")
    chosen, bc = load_scenario("family-learn-margin"), load_scenario("family-learn-bc")
    assert family == dataclasses.replace(
        v2,
        name="family",
        description=family.description,
        bases_folder="family-v3",
        observation=chosen.observation,
        dqn=chosen.dqn,
        evaluation=chosen.evaluation,
        train=chosen.train,
        bc=bc.bc,
    )
    assert family.dqn.margin_weight > 0 and family.observation.standardise
    assert (family.rule, family.scene, family.adapt) == (v2.rule, v2.scene, v2.adapt)


def test_spellings_become_enum_members() -> None:
    from intersection_adapt.vocab import Backend, BaseKind, FlagMode

    s = load_scenario("family")
    assert s.observation.flags is FlagMode.PAPER and s.sim.backend is Backend.BATCHED
    assert all(isinstance(b, BaseKind) for b in s.transfer_study.bases)
    assert s.with_flags("none").observation.flags is FlagMode.NONE


def test_missing_scenario() -> None:
    """A named scenario is named relative to the repository root, never by this machine's
    path; a file outside the repository keeps the path as given."""
    with pytest.raises(ScenarioError) as err:
        load_scenario("no-such-scenario")
    assert str(err.value) == "scenarios/no-such-scenario.toml: no such scenario file"
    with pytest.raises(ScenarioError, match=r"^/nowhere/x\.toml: no such scenario file$"):
        load_scenario("/nowhere/x.toml")


def test_share_zero_draws_headways_exactly_as_the_shipped_scenarios_did() -> None:
    scene = load_scenario("gap80").scene
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    drawn = [scene.draw_headway(a) for _ in range(50)]
    assert drawn == [float(b.uniform(10.0, 30.0)) for _ in range(50)]
    assert scene.largest_gap_px == 150.0


@pytest.mark.parametrize(("name", "mean_m"), [("family-v1", 14.0), ("family", 12.0)])
def test_the_family_mixes_bunched_and_free_headways(name, mean_m) -> None:
    scene = load_scenario(name).scene
    rng = np.random.default_rng(0)
    h = np.array([scene.draw_headway(rng) for _ in range(20000)])
    free = h > scene.headway_max_m
    assert h.min() >= 10.0 and h.max() <= 50.0 and scene.largest_gap_px == 250.0
    # P(free draw) = 0.33, of which P(excess > 2 m) = exp(-2 / mean): the free cars above 18 m
    assert free.mean() == pytest.approx(0.33 * np.exp(-2 / mean_m), abs=0.015)
    assert (h == 50.0).mean() == pytest.approx(0.33 * np.exp(-34 / mean_m), abs=0.01)  # the cap


def test_a_mode_without_input_statistics_is_refused_when_the_scenario_is_built(tmp_path) -> None:
    """A standardised scenario under a mode its statistics file lacks fails at once with one
    message naming the modes it has, not at the first observation."""
    family = load_scenario("family")
    with pytest.raises(
        ScenarioError, match=r"no input statistics for mode oracle.*gaps, none, paper"
    ):
        family.with_flags("oracle")
    assert family.with_raw_inputs().with_flags("oracle").observation.standardise == ""
    mine = tmp_path / "mine.toml"
    mine.write_text('extends = "family"\n[observation]\nflags = "oracle"\n')
    with pytest.raises(ScenarioError, match="no input statistics for mode oracle"):
        load_scenario(mine)
