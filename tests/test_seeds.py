"""The seed layout: every stream disjoint from every other, for every seed the commands accept.

Each stream's seeds form one interval, computed from the layout's extremes; two intervals that do
not overlap share no seed, and inside a stream (seed, index) -> seed is injective because the
index field is narrower than the stride. Together that is a proof over the whole accepted range,
not a check of examples.
"""

import itertools

import pytest

from intersection_adapt import seeds
from intersection_adapt.config import SCENARIO_DIR, EvalConfig, ScenarioError, load_scenario


def _intervals(offset: int) -> dict[str, tuple[int, int]]:
    out = {name: seeds.stream_interval(name) for name in seeds.STREAMS}
    out["evaluation"] = seeds.eval_interval(offset)
    return out


@pytest.mark.parametrize(
    "offset", [0, 1_000_000, (1 << 48) - seeds.SEEDS_PER_BLOCK * seeds.MAX_SEED]
)
def test_stream_intervals_are_pairwise_disjoint(offset) -> None:
    intervals = _intervals(offset)
    for (a, (lo_a, hi_a)), (b, (lo_b, hi_b)) in itertools.combinations(intervals.items(), 2):
        assert hi_a <= lo_b or hi_b <= lo_a, (a, b)


def test_every_accepted_seed_lies_inside_its_streams_interval() -> None:
    last_seed, last_index = seeds.MAX_SEED - 1, 2**seeds.INDEX_BITS - 1
    for name in seeds.STREAMS:
        lo, hi = seeds.stream_interval(name)
        assert seeds.stream_seed(name, 0, 0) == lo
        assert seeds.stream_seed(name, last_seed, last_index) == hi - 1
        # the index field never reaches the next seed's: the map is injective
        assert seeds.stream_seed(name, 1, 0) - seeds.stream_seed(name, 0, 0) > last_index
    offset = load_scenario("gap80").evaluation.seed_offset
    lo, hi = seeds.eval_interval(offset)
    assert seeds.eval_seeds(offset, 0, 1) == [lo]
    assert seeds.eval_seeds(offset, last_seed, seeds.SEEDS_PER_BLOCK)[-1] == hi - 1
    block = seeds.eval_seeds(offset, 1, 1)[0] - seeds.eval_seeds(offset, 0, 1)[0]
    assert block == seeds.SEEDS_PER_BLOCK  # blocks of 10,000 never overlap


@pytest.mark.parametrize("bad", [-1, seeds.MAX_SEED, 2**40, True, 1.5])
def test_seeds_outside_the_accepted_range_are_refused(bad) -> None:
    with pytest.raises(ValueError, match="must be a whole number"):
        seeds.stream_seed("adapt", bad)
    with pytest.raises(ValueError):
        seeds.eval_seeds(0, bad, 1)


def test_the_shipped_scenarios_keep_evaluation_below_every_training_stream() -> None:
    for name in ("gap80", "gap120", "smoke"):
        _, hi = seeds.eval_interval(load_scenario(name).evaluation.seed_offset)
        assert hi <= min(seeds.stream_interval(s)[0] for s in seeds.STREAMS)
    with pytest.raises(ValueError, match="seed_offset"):
        EvalConfig(seed_offset=1 << 48)


def test_a_scenario_offset_that_would_overlap_training_is_refused(tmp_path) -> None:
    path = tmp_path / "bad.toml"
    parent = SCENARIO_DIR / "gap80.toml"
    path.write_text(f'extends = "{parent}"\n[evaluation]\nseed_offset = {1 << 48}\n')
    with pytest.raises(ScenarioError, match="seed_offset"):
        load_scenario(path)


def test_a_members_generators_are_its_own_and_not_an_env_seeds() -> None:
    import numpy as np

    from intersection_adapt.agents.ensemble import member_rngs

    explore, replay = member_rngs("adapt", 3)
    again, _ = member_rngs("adapt", 3)
    assert explore.integers(0, 2**62) == again.integers(0, 2**62)  # reproducible
    draws = {
        name: member_rngs(stream, seed)[i].integers(0, 2**62)
        for name, (stream, seed, i) in {
            "explore": ("adapt", 3, 0),
            "replay": ("adapt", 3, 1),
            "other seed": ("adapt", 4, 0),
            "other stream": ("dqn_train", 3, 0),
        }.items()
    }
    assert len(set(draws.values())) == 4
    entropy = np.random.default_rng(seeds.stream_seed("adapt", 3)).bit_generator.seed_seq.entropy
    assert entropy != replay.bit_generator.seed_seq.entropy
