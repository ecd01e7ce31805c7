"""The ensemble profile (studies/profile.py): exclusive phase times on a fake clock, the wrapped
phases restored, a profiled run learning exactly what an unprofiled one learns."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from intersection_adapt.agents.ensemble import EnsembleDQN
from intersection_adapt.config import load_scenario
from intersection_adapt.studies import profile
from intersection_adapt.studies.bench import bench_members, bench_scenario
from intersection_adapt.vocab import Backend

SMOKE = load_scenario("smoke")


class FakeClock:
    """``perf_counter`` that moves only when told (seconds)."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_a_phase_counts_its_own_time_not_its_nested_phases(monkeypatch) -> None:
    """outer spends 1 s, calls inner (2 s, calling leaf for 4 s) and spends 8 s more: outer
    1 + 8, inner 2, leaf 4; a second call of leaf adds to it."""
    fake = FakeClock()
    monkeypatch.setattr(profile.time, "perf_counter", fake)
    clock = profile.PhaseClock()

    def spend(seconds: float) -> None:
        fake.now += seconds

    leaf = clock.wrap(lambda: spend(4.0), "leaf")
    inner = clock.wrap(lambda: (spend(2.0), leaf()), "inner")
    outer = clock.wrap(lambda: (spend(1.0), inner(), spend(8.0)), "outer")
    outer()
    assert dict(clock.seconds) == {"leaf": 4.0, "inner": 2.0, "outer": 9.0}
    leaf()
    assert clock.seconds["leaf"] == 8.0


def test_a_phase_that_raises_is_still_counted_and_its_caller_sees_the_error(monkeypatch) -> None:
    fake = FakeClock()
    monkeypatch.setattr(profile.time, "perf_counter", fake)
    clock = profile.PhaseClock()

    def fail() -> None:
        fake.now += 3.0
        raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        clock.wrap(fail, "f")()
    assert clock.seconds["f"] == 3.0 and not clock._inner


def _ensemble(k: int = 2) -> EnsembleDQN:
    sc = bench_scenario(SMOKE, Backend.BATCHED, 64)
    return EnsembleDQN(bench_members(sc, "base", k, 0), sc, list(range(k)), "dqn_train")


def test_the_phases_are_unwrapped_after_the_block_even_when_it_fails() -> None:
    ens = _ensemble()
    kernel = ens.kernel
    with pytest.raises(RuntimeError), profile.timed(ens, profile.PhaseClock()):
        assert ens.act.__name__ == "timed" and ens.kernel is not kernel
        raise RuntimeError("stop")
    assert ens.kernel is kernel
    assert ens.act.__func__ is EnsembleDQN.act and "act" not in vars(ens)
    assert "step" not in vars(ens.sim) and "sample" not in vars(ens.replay)
    assert "kernel" in vars(ens)  # the instance's own, put back


def test_a_profiled_run_learns_what_an_unprofiled_one_learns() -> None:
    """Every phase is timed and each is called; the networks after are bit for bit those of
    the same run without the profile."""
    plain, profiled = _ensemble(), _ensemble()
    plain.learn(400)
    clock = profile.PhaseClock()
    with profile.timed(profiled, clock):
        profiled.learn(400)
    assert set(clock.seconds) == set(profile.PHASES)
    assert all(v > 0 for v in clock.seconds.values())
    for a, b in zip(plain.q.parameters(), profiled.q.parameters(), strict=True):
        assert th.equal(a, b)
    np.testing.assert_array_equal(plain.episodes, profiled.episodes)


def test_the_phases_and_the_rest_make_the_total() -> None:
    ms = profile.profile_phases(SMOKE, 2, 200)
    assert set(ms) == {*profile.PHASES, "other", "total"}
    assert sum(ms[p] for p in (*profile.PHASES, "other")) == pytest.approx(ms["total"])
    assert all(ms[p] > 0 for p in profile.PHASES) and ms["other"] >= 0


def test_a_cells_evaluations_are_timed_at_its_curve_schedule(monkeypatch) -> None:
    """Two intervals: the evaluation at the start and after each interval, three in all."""
    calls = []
    real = profile.PhaseClock.wrap

    def counting(self, fn, phase):
        def counted(*args, **kwargs):
            calls.append(phase)
            return fn(*args, **kwargs)

        return real(self, counted, phase)

    monkeypatch.setattr(profile.PhaseClock, "wrap", counting)
    cell = profile.evaluation_share(SMOKE, 2, 2)
    assert calls == ["evaluation"] * 3
    assert 0 < cell["evaluation_share"] < 1 and cell["evaluation_s"] < cell["wall_s"]
    every = SMOKE.train.eval_every_steps
    assert cell["env_steps_per_s"] == pytest.approx(2 * 2 * every / cell["wall_s"])


def test_the_profile_gives_every_k_its_phases_shares_and_the_cell(monkeypatch) -> None:
    monkeypatch.setattr(profile, "CELL_INTERVALS", 1)
    result = profile.profile(SMOKE, (1, 2), 100, 1)
    assert set(result["ms_per_vec_step"]) == {1, 2}
    for k in (1, 2):
        shares = result["shares"][k]
        assert sum(shares.values()) == pytest.approx(1.0)
    rows = profile.rows(result)
    assert "K = 2, update [ms/step]" in rows and "cell: evaluation share" in rows


def test_study_rate_against_alternates_this_checkout_and_the_other_and_names_its_commit(
    monkeypatch, tmp_path
) -> None:
    """Each repeat measures here, then in a fresh process of the other checkout (its own
    code: a stand-in printing its rate); medians of each side, their ratio, the other's
    commit."""
    import subprocess

    order, rates = [], iter([100.0, 300.0, 200.0])
    here = {"k": 8, "evaluation_share": 0.1}
    monkeypatch.setattr(
        profile,
        "study_rate",
        lambda sc: order.append("here") or {**here, "env_steps_per_s": next(rates)},
    )
    other = tmp_path / "other"
    (other / "intersection_adapt" / "studies").mkdir(parents=True)
    (other / "intersection_adapt" / "__init__.py").write_text("")
    (other / "intersection_adapt" / "studies" / "__init__.py").write_text("")
    (other / "log").write_text("")
    code = (
        "import json, sys, pathlib\n"
        "log = pathlib.Path('log'); log.write_text(log.read_text() + 'x')\n"
        "rate = {1: 50.0, 2: 40.0, 3: 100.0}[len(log.read_text())]\n"
        "print('noise'); print(json.dumps({'k': 8, 'env_steps_per_s': rate, "
        "'evaluation_share': 0.3, 'argv': sys.argv[1:]}))"
    )
    monkeypatch.setattr(profile, "OTHER", code)
    subprocess.run(["git", "init", "-q"], cwd=other, check=True)
    author = ["-c", "user.email=a@b", "-c", "user.name=a"]
    subprocess.run(
        ["git", *author, "commit", "-q", "--allow-empty", "-m", "old"], cwd=other, check=True
    )
    commit = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=other, capture_output=True, text=True, check=True
    ).stdout.strip()
    got = profile.study_rate_against(SMOKE, "none", other, 3)
    assert order == ["here"] * 3 and (other / "log").read_text() == "xxx"
    assert got["against"] == commit and got["k"] == 8
    assert got["env_steps_per_s"] == 200.0 and got["against_env_steps_per_s"] == 50.0
    assert got["ratio"] == 4.0
    assert got["evaluation_share"] == 0.1 and got["against_evaluation_share"] == 0.3
