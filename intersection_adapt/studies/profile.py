"""Where an ensemble step's time goes (``bench --profile``, issue 42's profile).

``profile_phases`` trains K members together (``agents/ensemble.py``) with every phase of the
loop timed in place: the instance's methods and its compiled update (``agents/kernel.py``:
both forwards, the loss, the backward, the clip and Adam in one call) are wrapped for the run
and restored after, so the code timed is the code a study runs. A phase's time is its own
(exclusive); acting includes the greedy forward. ``evaluation_share`` times a small
base-training cell with its curve evaluations (``run/together.EnsembleCurve``), as a study
cell runs them.
"""

from __future__ import annotations

import statistics
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from intersection_adapt.config import Scenario

#: the phases of one VecEnv step of an ensemble, in the loop's order
PHASES = ("act", "env step", "replay add", "replay sample", "update")


class PhaseClock:
    """Exclusive wall seconds per phase: the time in a wrapped call less the time of the
    wrapped calls made inside it."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self._inner: list[float] = []

    def wrap(self, fn: Callable, phase: str) -> Callable:
        """``fn`` with its calls' exclusive time added to ``phase``."""

        def timed(*args, **kwargs):
            start = time.perf_counter()
            self._inner.append(0.0)
            try:
                return fn(*args, **kwargs)
            finally:
                spent = time.perf_counter() - start
                self.seconds[phase] += spent - self._inner.pop()
                if self._inner:
                    self._inner[-1] += spent

        return timed


@contextmanager
def timed(ens, clock: PhaseClock) -> Iterator[None]:
    """``ens``'s phases wrapped with ``clock`` for the block, then restored."""
    targets = [
        (ens, "act", "act"),
        (ens.sim, "step", "env step"),
        (ens.sim, "observe", "env step"),
        (ens.sim, "reset_scene", "env step"),
        (ens.replay, "add", "replay add"),
        (ens.replay, "sample", "replay sample"),
    ]
    for owner, name, phase in targets:
        setattr(owner, name, clock.wrap(getattr(owner, name), phase))
    kernel = ens.kernel
    ens.kernel = clock.wrap(kernel, "update")
    try:
        yield
    finally:
        ens.kernel = kernel
        for owner, name, _ in targets:
            delattr(owner, name)  # the instance attribute goes: the class's method is back


def profile_phases(scenario: Scenario, k: int, steps: int, seed: int = 0) -> dict[str, float]:
    """Milliseconds per VecEnv step of ``k`` members training together (``steps`` env steps
    per member past the first update), per phase of ``PHASES``, the rest of the loop
    (``other``: the target copy, the schedules, bookkeeping) and the ``total``."""
    from intersection_adapt.run.vecenv import n_envs
    from intersection_adapt.studies.bench import members_together, past_first_update
    from intersection_adapt.vocab import Backend

    sc = past_first_update(scenario, Backend.BATCHED)
    n = n_envs(sc)
    ens = members_together(sc, "base", k, seed)
    ens.learn(sc.dqn.learning_starts + n)  # past the first update: the loop as it runs
    clock = PhaseClock()
    vec_steps = -(-steps // n)
    with timed(ens, clock):
        start = time.perf_counter()
        ens.learn(ens.num_timesteps + vec_steps * n)
        total = time.perf_counter() - start
    ms = {p: clock.seconds.get(p, 0.0) / vec_steps * 1e3 for p in PHASES}
    return {
        **ms,
        "other": total / vec_steps * 1e3 - sum(ms.values()),
        "total": total / vec_steps * 1e3,
    }


def evaluation_share(scenario: Scenario, k: int, intervals: int) -> dict[str, float]:
    """A base-training cell of ``k`` members as a study trains one (``train_together``'s
    ensemble and curve schedule) for ``intervals`` of the scenario's evaluation interval: its
    wall seconds, its env steps per second (all members), the seconds in the curve
    evaluations and their share."""
    from intersection_adapt.run import together
    from intersection_adapt.studies.bench import members_together
    from intersection_adapt.vocab import Backend

    sc = scenario.with_sim(Backend.BATCHED)
    every = sc.train.eval_every_steps
    ens = members_together(sc, "base", k)
    curve = together.EnsembleCurve(sc, every, k, sc.train.keep_best)
    clock = PhaseClock()
    curve.evaluate_now = clock.wrap(curve.evaluate_now, "evaluation")
    wall = curve.learn(ens, intervals * every)
    spent = clock.seconds["evaluation"]
    return {
        "wall_s": wall,
        "env_steps_per_s": k * intervals * every / wall,
        "evaluation_s": spent,
        "evaluation_share": spent / wall,
    }


def study_rate(scenario: Scenario) -> dict[str, float]:
    """``bench --ensemble``'s ``study_rate`` (issue 42): a base-training cell at the scenario's
    ensemble size (``[sim] ensemble_size``) over ``CELL_INTERVALS`` evaluation intervals, as
    ``evaluation_share`` measures it (env steps per core-second, evaluations included)."""
    k = scenario.sim.ensemble_size
    return {"k": k, **evaluation_share(scenario, k, CELL_INTERVALS)}


#: ``study_rate`` of another checkout (``--against``), in a fresh process of that tree
OTHER = (
    "import json, sys, torch\n"
    "torch.set_num_threads(1)\n"
    "from intersection_adapt.config import load_scenario\n"
    "from intersection_adapt.studies.profile import study_rate\n"
    "print(json.dumps(study_rate(load_scenario(sys.argv[1]).with_flags(sys.argv[2] or None))))"
)


def study_rate_against(scenario: Scenario, flags: str | None, other: Path, repeats: int) -> dict:
    """``study_rate`` of this checkout and of the checkout at ``other`` (the old path, from a
    worktree at a named commit) on the same cell, alternating ``repeats`` times: each side's
    median env steps/s, evaluation share and the ratio, with the other tree's commit."""
    import json
    import subprocess
    import sys

    ours, theirs = [], []
    for _ in range(repeats):
        ours.append(study_rate(scenario))
        argv = [sys.executable, "-c", OTHER, scenario.name, flags or ""]
        out = subprocess.run(argv, cwd=other, capture_output=True, text=True, check=True)
        theirs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    commit = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=other, capture_output=True, text=True, check=True
    ).stdout.strip()

    def median(rows, key):
        return statistics.median(r[key] for r in rows)

    new, old = median(ours, "env_steps_per_s"), median(theirs, "env_steps_per_s")
    return {
        "against": commit,
        "k": ours[0]["k"],
        "env_steps_per_s": new,
        "against_env_steps_per_s": old,
        "evaluation_share": median(ours, "evaluation_share"),
        "against_evaluation_share": median(theirs, "evaluation_share"),
        "ratio": new / old,
    }


def profile(scenario: Scenario, ks: tuple[int, ...], steps: int, repeats: int) -> dict:
    """``profile_phases`` at every K of ``ks``, in alternating repeats (medians per phase),
    each phase's share of its K's total, and ``evaluation_share`` of a cell at the largest K."""
    runs: dict[int, list[dict[str, float]]] = {k: [] for k in ks}
    for _ in range(repeats):
        for k in ks:
            runs[k].append(profile_phases(scenario, k, steps))
    medians = {
        k: {p: statistics.median(r[p] for r in rows) for p in rows[0]} for k, rows in runs.items()
    }
    shares = {
        k: {p: v / m["total"] for p, v in m.items() if p != "total"} for k, m in medians.items()
    }
    cell = evaluation_share(scenario, max(ks), CELL_INTERVALS)
    return {
        "steps": steps,
        "repeats": repeats,
        "ms_per_vec_step": medians,
        "shares": shares,
        "cell": cell,
    }


#: a profiled cell's length in evaluation intervals: 11 evaluations for 10 intervals, near a
#: study cell's 61 for 60
CELL_INTERVALS = 10


def rows(result: dict) -> dict[str, str]:
    """``bench --profile``'s table: per K, each phase's ms per VecEnv step and share."""
    out = {}
    for k, ms in result["ms_per_vec_step"].items():
        for phase, v in ms.items():
            share = "" if phase == "total" else f" ({result['shares'][k][phase]:.0%})"
            out[f"K = {k}, {phase} [ms/step]"] = f"{v:.3f}{share}"
    cell = result["cell"]
    out["cell: env steps/s (all members)"] = f"{cell['env_steps_per_s']:,.0f}"
    out["cell: evaluation share"] = f"{cell['evaluation_share']:.1%}"
    return out
