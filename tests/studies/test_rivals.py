"""The update's rivals (studies/rivals.py): each takes the kernel's step to 1e-5, with each
member's own clip; the comparison reports what it measured; what the rivals cannot serve is
refused."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from intersection_adapt.config import load_scenario
from intersection_adapt.studies import rivals

SMOKE = load_scenario("smoke")
SMALL = dataclasses.replace(SMOKE, dqn=dataclasses.replace(SMOKE.dqn, net_arch=[96]))
TOLERANCE = 1e-5  # the exactness bar of the ensemble's update against RegimeDQN.train


@pytest.fixture(scope="module")
def prob() -> rivals.Problem:
    return rivals.problem(SMALL, 3, n_batches=4)


def moved(prob: rivals.Problem, make) -> float:
    """How far ``AGREEMENT_STEPS`` steps carry a rival's parameters from the start."""
    rival = make()
    for i in range(rivals.AGREEMENT_STEPS):
        rival.step(i)
    return max(float(np.abs(a - b).max()) for a, b in zip(rival.params(), prob.params, strict=True))


@pytest.mark.parametrize("name", ["stacked", "tiled 64", "tiled 256"])
def test_a_torch_rival_takes_the_kernels_steps(prob, name) -> None:
    """96 hidden units: a tile of 64 leaves a remainder of 32, one of 256 covers all."""
    make = rivals.rivals(prob)[name]
    assert moved(prob, make) > 1e-4  # lr 1e-4 per Adam step: a rival that did nothing fails
    assert rivals.disagreement(prob, make) < TOLERANCE


@pytest.mark.parametrize("name", ["stacked", "tiled 64"])
def test_each_member_is_clipped_by_its_own_norm(prob, name) -> None:
    """A bound so small that Adam's eps dominates the clipped gradient: a step then scales
    with each member's clip factor, so a missing clip, or one norm over all members, moves
    the parameters where the kernel does not."""
    tight = dataclasses.replace(prob, max_norm=1e-9)
    assert rivals.disagreement(tight, rivals.rivals(tight)[name]) < TOLERANCE * 1e-2
    unclipped = dataclasses.replace(prob, max_norm=1e6)
    assert (
        moved(tight, rivals.rivals(tight)[name]) < moved(prob, rivals.rivals(unclipped)[name]) / 10
    )


def test_jax_takes_the_kernels_steps_where_it_installs(prob) -> None:
    pytest.importorskip("jax")
    make = rivals.rivals(prob)["jax"]
    assert moved(prob, make) > 1e-4
    assert rivals.disagreement(prob, make) < TOLERANCE


@pytest.mark.slow
def test_the_compiled_step_takes_the_kernels_steps(prob) -> None:
    """TorchInductor compiles for a minute or so: kept out of the fast suite."""
    assert rivals.disagreement(prob, rivals.rivals(prob)["torch.compile"]) < TOLERANCE


def test_the_comparison_reports_each_rival_against_the_kernel(monkeypatch) -> None:
    every = rivals.rivals
    monkeypatch.setattr(
        rivals,
        "rivals",
        lambda p: {n: f for n, f in every(p).items() if n in ("kernel", "stacked")},
    )
    result = rivals.bench_rivals(SMALL, repeats=1, ks=(2,))
    by_name = result["by_k"]["2"]
    assert set(by_name) == {"kernel", "stacked"}
    assert by_name["kernel"]["times_kernel"] == 1.0 and by_name["kernel"]["max_abs_difference"] == 0
    stacked = by_name["stacked"]
    assert stacked["fraction_of_floor"] == pytest.approx(
        result["flop_floor_ms"] / stacked["ms_per_member_update"]
    )
    assert 0 < stacked["max_abs_difference"] < TOLERANCE
    assert set(rivals.rows(result)) == {"flop floor [ms]", "K = 2, kernel", "K = 2, stacked"}


@pytest.mark.parametrize("change", [{"net_arch": [32, 32]}, {"dueling": True}])
def test_what_the_rivals_cannot_serve_is_refused(change) -> None:
    scenario = dataclasses.replace(SMOKE, dqn=dataclasses.replace(SMOKE.dqn, **change))
    with pytest.raises(ValueError, match="one hidden layer"):
        rivals.problem(scenario, 2)
