"""The paper's claims as records: its words, its evidence, and a pure function that measures.

Each ``Claim`` maps loaded results (``GridResults``, ``CrossingResults``) to a ``Measurement``:
the text of what we measured and a verdict by a rule stated in the function's docstring. The
verdicts are ``vocab.Verdict``: holds, partly, inconclusive (for a probability whose CI
straddles one half; the claims table writes it "partly (inconclusive at these seeds)") and does
not hold. ``analysis/report/`` loads the results and renders the records;
``tests/analysis/test_claims.py`` feeds each claim synthetic results.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from intersection_adapt.analysis.claim_inputs import (
    FAILS,
    HOLDS,
    INCONCLUSIVE,
    PARTLY,
    CrossingResults,
    DoseResults,
    GridResults,
    Measurement,
    ReportConfig,
    base_episodes_to_reach,
    by_count,
    ci_text,
    fewer_is_better,
    fmt,
    q_error_pairs,
)
from intersection_adapt.analysis.dose_response import combined_verdict, deciding_cells
from intersection_adapt.analysis.stats import (
    iqm,
    prob_improvement_ci,
    spearman_ci,
)
from intersection_adapt.analysis.survival import Times, total_time_text
from intersection_adapt.vocab import BaseKind, Verdict


@dataclass(frozen=True)
class Claim:
    """One claim of the paper and how we test it.

    Attributes:
        id: a short stable name.
        words: the paper's claim, in our words.
        evidence: what the paper shows for it.
        experiment: ``grid``, ``crossing`` or ``dose`` (which results ``measure`` takes).
        measure: results and the config -> the measurement and its verdict.
    """

    id: str
    words: str
    evidence: str
    experiment: str
    measure: Callable[..., Measurement]


# --- the grid -------------------------------------------------------------------------------
def grid_full_accuracy(g: GridResults, cfg: ReportConfig) -> Measurement:
    """Rule: exactly policy+expert and supervised reach accuracy 1.0 in every seed -> holds;
    one of them with others or alone -> partly; neither -> does not hold."""
    full = [r for r in g.regimes(1) if all(s.final_acc >= 1.0 for s in g.cell(1, r))]
    paper = {"policy+expert", "supervised"}
    verdict = HOLDS if set(full) == paper else PARTLY if paper & set(full) else FAILS
    return Measurement(f"ACC 1.00 in every seed for: {', '.join(full) or 'no regime'}", verdict)


def grid_op_ed_q_errors(g: GridResults, cfg: ReportConfig) -> Measurement:
    """Rule: policy+expert has the lowest mean MSE* and a mean MSEq above the median of the
    regimes' means: both -> holds, one -> partly."""
    star = {r: g.mean(1, r, "mse_star") for r in g.regimes(1)}
    q = {r: g.mean(1, r, "mse_q") for r in g.regimes(1)}
    median_q = float(np.median(list(q.values())))
    low_star = star["policy+expert"] == min(star.values())
    high_q = q["policy+expert"] > median_q
    text = (
        f"MSE* {fmt(star['policy+expert'], 4)} (lowest: {low_star}); MSEq "
        f"{fmt(q['policy+expert'])} vs the median over regimes {fmt(median_q)}"
    )
    return Measurement(text, by_count(low_star + high_q, 2))


def grid_random_lowers_mseq(g: GridResults, cfg: ReportConfig) -> Measurement:
    """Rule: every regime with random episodes has a lower mean MSEq than every regime without
    -> holds; lower on average -> partly."""
    q = {r: g.mean(1, r, "mse_q") for r in g.regimes(1)}
    with_r = [v for r, v in q.items() if "random" in r]
    without = [v for r, v in q.items() if "random" not in r]
    text = (
        f"MSEq with random episodes {fmt(min(with_r))}-{fmt(max(with_r))}; without "
        f"{fmt(min(without))}-{fmt(max(without))}"
    )
    if max(with_r) < min(without):
        return Measurement(text, HOLDS)
    return Measurement(text, PARTLY if np.mean(with_r) < np.mean(without) else FAILS)


def grid_supervised_fastest(base: str) -> Callable[[GridResults, ReportConfig], Measurement]:
    def measure(g: GridResults, cfg: ReportConfig) -> Measurement:
        """Rule: supervised retraining has the lowest mean EPI of the regimes that settle in every
        seed (a regime with unsettled seeds would otherwise be judged by its lucky seeds alone),
        and its mean MSEq ranks among the ``among_highest`` highest: both -> holds, one ->
        partly."""
        regimes = g.regimes(2)
        epi = {r: g.epi_mean(2, r, base) for r in regimes}
        every = {r for r in regimes if g.settled(2, r, base)[0] == g.settled(2, r, base)[1]}
        settled = {r: v for r, v in epi.items() if r in every and not np.isnan(v)}
        fastest = min(settled, key=settled.get) if settled else "no regime"
        q = {r: g.mean(2, r, "mse_q", base) for r in regimes}
        rank = 1 + sum(v > q["supervised"] for v in q.values())  # ties share the best rank
        text = (
            f"fastest to settle: {fastest}; supervised EPI {fmt(epi['supervised'], 0)}, "
            f"MSEq rank {rank} of {len(regimes)} (1 = highest)"
        )
        return Measurement(
            text, by_count((fastest == "supervised") + (rank <= cfg.among_highest), 2)
        )

    return measure


def grid_single_behaviour_never_settles(base: str):
    def measure(g: GridResults, cfg: ReportConfig) -> Measurement:
        """Rule: a regime "does not reach 100%" when fewer than ``settle_share`` of its seeds
        settle there; both policy and expert alone -> holds, one -> partly."""
        parts, never = [], 0
        for regime in ("policy", "expert"):
            k, n = g.settled(2, regime, base)
            parts.append(f"{regime}: settled at 100% in {k}/{n} seeds")
            never += k < cfg.settle_share * n
        return Measurement("; ".join(parts), by_count(never, 2))

    return measure


def grid_op_ed_converges(base: str):
    def measure(g: GridResults, cfg: ReportConfig) -> Measurement:
        """Rule: three parts (every seed settles; mean EPI at most the median of the regimes
        that settle; the lowest mean MSE*): all -> holds, none -> does not hold."""
        regimes = g.regimes(2)
        k, n = g.settled(2, "policy+expert", base)
        epi = {r: g.epi_mean(2, r, base) for r in regimes}
        median = float(np.median([v for v in epi.values() if not np.isnan(v)]))
        star = {r: g.mean(2, r, "mse_star", base) for r in regimes}
        lowest = min(star, key=star.get)
        hits = (k == n) + (epi["policy+expert"] <= median) + (lowest == "policy+expert")
        text = (
            f"EPI {fmt(epi['policy+expert'], 0)} (settled in {k}/{n} seeds) vs the median "
            f"EPI of the regimes that settle, {fmt(median, 0)}; lowest MSE*: {lowest}"
        )
        return Measurement(text, by_count(hits, 3))

    return measure


def grid_dqn_base_lower_q_error(g: GridResults, cfg: ReportConfig) -> Measurement:
    """Rule: mean MSEq after retraining is lower from the DQN base for every regime -> holds;
    for more than half -> partly."""
    regimes = g.regimes(2)
    lower = sum(
        g.mean(2, r, "mse_q", "policy+expert") < g.mean(2, r, "mse_q", "supervised")
        for r in regimes
    )
    text = f"MSEq lower from the DQN base for {lower} of {len(regimes)} regimes"
    if lower == len(regimes):
        return Measurement(text, HOLDS)
    return Measurement(text, PARTLY if lower > len(regimes) / 2 else FAILS)


def crossing_bc_learns_faster(c: CrossingResults, cfg: ReportConfig) -> Measurement:
    """Rule: P(BC needs fewer episodes to first reach 90% than DQN) with its CI above 0.5
    holds (``verdict_from_p``); a base that never reached it is later than every base that did,
    and ties with every other that never did."""
    bc, dqn = base_episodes_to_reach(c, BaseKind.BC), base_episodes_to_reach(c, BaseKind.DQN)
    return fewer_is_better("episodes to 90%", ("BC", bc), ("DQN", dqn), iqm, 0, "BC faster", cfg)


def hold_what(cfg: ReportConfig) -> str:
    """How a claim names steps to hold (docs/statistics.md, rule 1)."""
    return (
        f"steps to hold (accuracy >= {cfg.target_accuracy:.0%} at {cfg.hold_evaluations} "
        "evaluations running)"
    )


def with_old(new: Measurement, old: Measurement) -> Measurement:
    """``new``'s verdict, with the old reading (steps to settle, defined from the budget's
    end) and its verdict beside it, labelled (docs/statistics.md, rule 1)."""
    text = f"{new.text}; old, from the budget's end: {old.text} -> {old.phrase}"
    brief = f"{new.text} (old, steps to settle: {old.phrase})"
    return Measurement(text, new.verdict, new.reason, brief)


def sooner_to_hold(
    c: CrossingResults, cfg: ReportConfig, a: tuple[str, str], b: tuple[str, str], better: str
) -> Measurement:
    """P(kind ``a`` holds in fewer steps than kind ``b``), each a (name, kind), by
    ``fewer_is_better`` on steps to hold, with the old reading (steps to settle) beside it."""
    held = [(name, c.held(kind, cfg)) for name, kind in (a, b)]
    new = fewer_is_better(hold_what(cfg), *held, iqm, 0, better, cfg)
    settled = [(name, c.adapt(kind, "steps_to_settle")) for name, kind in (a, b)]
    old = fewer_is_better("steps to settle", *settled, iqm, 0, better, cfg)
    return with_old(new, old)


def crossing_dqn_settles_sooner(c: CrossingResults, cfg: ReportConfig) -> Measurement:
    """Rule: P(the DQN base holds at >= 90% (steps to hold, docs/statistics.md rule 1) in fewer
    steps than the BC base), CI above 0.5 -> holds; a run that held from its first
    evaluations counts their steps, one that never held the budget. The old reading (steps to
    settle) beside it."""
    return sooner_to_hold(c, cfg, ("DQN", BaseKind.DQN), ("BC", BaseKind.BC), "DQN sooner")


def crossing_bc_less_stable(c: CrossingResults, cfg: ReportConfig) -> Measurement:
    """Rule: P(the DQN base relapses below 90% fewer times than the BC base after first
    reaching it), CI above 0.5 -> holds."""
    t = cfg.target_accuracy
    a, b = c.relapses(BaseKind.DQN, t), c.relapses(BaseKind.BC, t)
    what = f"evaluations below {t:.0%} after first reaching it"
    return fewer_is_better(what, ("DQN", a), ("BC", b), np.mean, 1, "DQN fewer", cfg)


def crossing_dqn_beats_scratch(c: CrossingResults, cfg: ReportConfig) -> Measurement:
    """Rule: P(the DQN base holds in fewer steps than a fresh network), CI above 0.5 ->
    holds (same counting as ``crossing_dqn_settles_sooner``, the old reading beside it)."""
    scratch = (str(BaseKind.SCRATCH), BaseKind.SCRATCH)
    return sooner_to_hold(c, cfg, ("DQN base", BaseKind.DQN), scratch, "DQN sooner")


def crossing_total_time(c: CrossingResults, cfg: ReportConfig) -> str:
    """Rule 7 (docs/statistics.md) beside "starting from the trained DQN helps": the DQN
    base's training steps plus its adaptations' median steps to hold, against scratch's."""
    seeds, budget = c.adapt_seeds(), c.budget()

    def event_times(base: str) -> Times:
        events = c.hold_events(base, cfg)
        return Times.of(events, [budget] * len(events))

    steps = float(np.median([c.runs["adapt-dqn"][s]["transfer"]["base_env_steps"] for s in seeds]))
    text = total_time_text(steps, event_times(BaseKind.DQN), event_times(BaseKind.SCRATCH), "hold")
    return f'Beside "starting from the trained DQN helps" (docs/statistics.md, rule 7): {text}.\n'


def crossing_pooled_q_error(c: CrossingResults, cfg: ReportConfig) -> Measurement:
    """Rule (the shipped test, kept for comparison): Spearman rho(Q error, steps to hold)
    over the reproduction's DQN and BC bases pooled, CI above 0 -> holds, below 0 -> does not
    hold, else partly; the old reading (rho with steps to settle) beside it. Pooled over two
    kinds of base it measures their difference, whatever it is; the central claim is decided
    by ``closer_q_adapts_faster`` instead."""

    def reading(cost) -> tuple[tuple, tuple, int]:
        """P(DQN lower Q error) and rho, drawn from one generator as the shipped test drew."""
        rng = np.random.default_rng(cfg.rng_seed)
        xs, ys, kinds = q_error_pairs(c, cost)
        q = {k: xs[np.array(kinds) == k] for k in BaseKind.trained()}
        lower = prob_improvement_ci(-q[BaseKind.DQN], -q[BaseKind.BC], rng, cfg.resamples)
        return lower, spearman_ci(xs, ys, rng, cfg.resamples), len(xs)

    def verdict(rho: tuple) -> Verdict:
        return HOLDS if rho[1] > 0 else FAILS if rho[2] < 0 else INCONCLUSIVE

    lower, rho, n = reading(lambda base: c.held(base, cfg))
    _, old, _ = reading(None)
    text = (
        f"P(DQN base has the lower Q error) = {ci_text(lower)}; Spearman rho(Q error, steps "
        f"to hold) over {n} bases = {ci_text(rho)} (rule: CI above 0 -> holds)"
    )
    was = Measurement("", verdict(old)).phrase
    full = f"{text}; old, from the budget's end: rho(Q error, steps to settle) = {ci_text(old)}"
    return Measurement(f"{full} -> {was}", verdict(rho), None, f"{text} (old: {was})")


#: an interventional verdict (``vocab.Verdict``, parts included) as a claim's verdict
CAUSE_VERDICT = {
    Verdict.HOLDS: Verdict.HOLDS,
    Verdict.ACTION_GAP: Verdict.PARTLY,
    Verdict.VALUE_PART: Verdict.PARTLY,
    Verdict.FAILS: Verdict.FAILS,
    Verdict.INCONCLUSIVE: Verdict.INCONCLUSIVE,
}


def closer_q_adapts_faster(d: DoseResults, cfg: ReportConfig) -> Measurement:
    """Rule (docs/dose.md, fixed before the crossing's numbers). Once both experiments'
    interventions have run, they decide: the interventional verdict the grid and the crossing
    agree on (a part only: partly), inconclusive when they differ (and the row says so: more
    seeds cannot decide that); the within-kind test is shown beside it and never overrides it.
    Until then the observational rule decides: in each experiment every cell (retraining
    regime x Q-error measure) must have its within-kind Spearman's 95% BCa CI above 0; the
    claim holds only if it holds in both experiments, does not hold if any cell's CI lies
    below 0, and is inconclusive otherwise (or if a study is missing)."""
    observed = _observational(d)
    if d.grid_interventions is None or d.crossing_interventions is None:
        return observed
    grid, crossing = Verdict(d.grid_interventions), Verdict(d.crossing_interventions)
    cause = grid if grid == crossing else Verdict.INCONCLUSIVE
    verdict = CAUSE_VERDICT[cause]
    agree = "agrees" if observed.verdict == verdict else "disagrees"
    text = (
        f"interventions on the Q error: grid {grid}, crossing {crossing} -> {cause} (the two "
        f"must agree); the within-kind test {agree} ({observed.verdict}): {observed.text}"
    )
    reason = "the experiments disagree" if grid != crossing else None
    return Measurement(text, verdict, reason)


def _observational(d: DoseResults) -> Measurement:
    """The within-kind test over both dose studies (the rule of ``closer_q_adapts_faster``
    before the interventions). Only the cells that decide are shown (``deciding_cells``): the
    split of the Q error is reported in the dose table and decides nothing."""
    parts, verdicts = [], []
    for name, study in (("grid", d.grid), ("crossing", d.crossing)):
        if study is None:
            parts.append(f"{name}: not run")
            verdicts.append(Verdict.INCONCLUSIVE)
            continue
        cells = [
            f"{r['spearman'][0]:.2f} [{r['spearman'][1]:.2f}, {r['spearman'][2]:.2f}]"
            for r in deciding_cells(study["results"])
        ]
        n = sum(next(iter(study["results"].values()))["mse_q"]["n_per_kind"].values())
        parts.append(f"{name} ({n} bases): {', '.join(cells)} -> {study['verdict']}")
        verdicts.append(Verdict(study["verdict"]))
    verdict = combined_verdict(verdicts)
    text = "within-kind rho per cell, " + "; ".join(parts) + " (every cell must hold)"
    return Measurement(text, verdict)


def _per_base(base: str, title: str) -> list[Claim]:
    return [
        Claim(
            f"grid-{base}-supervised-fastest",
            f"Grid, {title}: supervised retraining settles at 100% fastest but has among the "
            "highest Q errors",
            "Table 2: supervised EPI 1300 / 60, MSEq among the highest",
            "grid",
            grid_supervised_fastest(base),
        ),
        Claim(
            f"grid-{base}-single-behaviour",
            f"Grid, {title}: on-policy alone or expert demos alone do not reach 100% in "
            "20,000 episodes",
            "Table 2: they settle at 0-23%",
            "grid",
            grid_single_behaviour_never_settles(base),
        ),
        Claim(
            f"grid-{base}-op-ed-converges",
            f"Grid, {title}: on-policy + expert converges quickly and has the lowest MSE*",
            "Table 2: EPI 3320 / 1590, MSE* 0.0036 / 1.77",
            "grid",
            grid_op_ed_converges(base),
        ),
    ]


CLAIMS: tuple[Claim, ...] = (
    Claim(
        "grid-full-accuracy",
        "Grid: after 20,000 episodes only on-policy + expert (and supervised learning) reach 100%",
        "Table 1: ACC 1.00 for rows 6 and 8 only",
        "grid",
        grid_full_accuracy,
    ),
    Claim(
        "grid-op-ed-q-errors",
        "Grid: on-policy + expert has a very low MSE* but a high MSEq",
        "Table 1 row 6: MSE* 0.0019 (lowest), MSEq 1100.96",
        "grid",
        grid_op_ed_q_errors,
    ),
    Claim(
        "grid-random-lowers-mseq",
        "Grid: random exploration gives more accurate Q-values over all states (lower MSEq)",
        "Table 1: regime 4 has the lowest MSEq; the text credits random exploration",
        "grid",
        grid_random_lowers_mseq,
    ),
    *_per_base("supervised", "one-hot base"),
    *_per_base("policy+expert", "DQN base"),
    Claim(
        "grid-dqn-base-lower-q-error",
        "Grid: retraining from the DQN base gives much lower Q errors than from the one-hot base",
        "Table 2: lower MSE* and MSEq from the DQN base in every row",
        "grid",
        grid_dqn_base_lower_q_error,
    ),
    Claim(
        "crossing-bc-learns-faster",
        "Crossing: the supervised (BC) model learns the original task far faster than Q-learning",
        "BC: 100% within 10,000 episodes; DQN: 1.5M episodes to exceed 75%",
        "crossing",
        crossing_bc_learns_faster,
    ),
    Claim(
        "crossing-dqn-settles-sooner",
        "Crossing: adapting from the DQN base settles above 90% sooner than from the BC base",
        "Figure 4: DQN base settles almost instantly; BC base varies more",
        "crossing",
        crossing_dqn_settles_sooner,
    ),
    Claim(
        "crossing-bc-less-stable",
        "Crossing: adaptation from the BC base is less stable (more variance)",
        "Figure 4: more variance, does not fully converge",
        "crossing",
        crossing_bc_less_stable,
    ),
    Claim(
        "crossing-dqn-beats-scratch",
        "Crossing: starting from the trained DQN helps compared with a fresh network (our control)",
        "not tested in the paper (no scratch control)",
        "crossing",
        crossing_dqn_beats_scratch,
    ),
    Claim(
        "crossing-pooled-q-error",
        "Crossing: the DQN bases have lower Q errors than the BC bases and settle sooner (two "
        "kinds pooled; not the central test)",
        "Conclusions; the grid caveat says the intersection's Q error could not be measured",
        "crossing",
        crossing_pooled_q_error,
    ),
    Claim(
        "closer-q-adapts-faster",
        "Closer to the true Q-values adapts faster (within a kind of base, both experiments)",
        "Conclusions",
        "dose",
        closer_q_adapts_faster,
    ),
)


def evaluate_claims(
    grid: GridResults,
    crossing: CrossingResults,
    cfg: ReportConfig,
    dose: DoseResults | None = None,
) -> list[tuple[Claim, Measurement]]:
    """Every claim with its measurement."""
    data = {"grid": grid, "crossing": crossing, "dose": dose or DoseResults()}
    return [(c, c.measure(data[c.experiment], cfg)) for c in CLAIMS]
