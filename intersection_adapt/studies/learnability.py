"""The learnability study (``study --design learnability``, issue 43; its rules in
docs/learnability.md, committed before its runs).

Every run is a DQN (or BC) base trained from scratch as the family's bases are, in the folder
``VARIANT/FLAGS/gapG/BASE/seedS``. What a run says: the first step of the "learnt" event (the
validation curve at or above the bar at ``event_evaluations`` consecutive evaluations ending
there: a stopping time), its last validation accuracy, and the chosen network's test-block
result (the record's ``final_evaluation``). The screen's runs choose the variants that go on
(``choose``); ``to_markdown`` is the study's table.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from intersection_adapt.config import LearnabilityStudyConfig
from intersection_adapt.records.curves import CurvePoint, from_csv, streak_end
from intersection_adapt.records.summaries import read_record
from intersection_adapt.run.train import base_label
from intersection_adapt.studies import ceiling
from intersection_adapt.vocab import BaseKind

TABLE, ROWS = "learnability.md", "learnability.csv"  # written into the study's folder


def run_label(variant: str, flags: str, gap: float, base: str, seed: int) -> str:
    """A run's folder in the study: ``VARIANT/FLAGS/gapG/BASE/seedS`` (a variant given as a
    scenario file is named by its stem)."""
    return f"{Path(variant).stem}/{base_label(flags, gap, base, seed)}"


def event_step(points: Sequence[CurvePoint], accuracy: float, evaluations: int) -> int | None:
    """The steps of the first evaluation ending ``evaluations`` consecutive ones at or above
    ``accuracy`` (None: no such run of evaluations) [env steps]. The evaluation at step 0
    (the untrained network) counts like any other."""
    return streak_end(points, [p.accuracy >= accuracy for p in points], evaluations)


@dataclass(frozen=True)
class LearnRun:
    """One finished run: where, its event [env steps] (None: censored at ``budget_steps``),
    its last validation accuracy, and the chosen network's test-block result."""

    variant: str
    flags: str
    gap_px: float
    base: str
    seed: int
    event_steps: int | None
    budget_steps: int
    last_validation: float
    selected_steps: int | None
    test_accuracy: float
    test_frozen: float
    test_collision: float
    test_unsafe: float


def read_run(root: Path, cfg: LearnabilityStudyConfig, variant, flags, gap, base, seed):
    """The run's ``LearnRun`` from its folder under ``root`` (None: not finished)."""
    folder = root / run_label(variant, flags, gap, base, seed)
    if not (folder / "summary.json").is_file():
        return None
    record = read_record(folder / "summary.json")
    final = record["final_evaluation"]
    points = from_csv((folder / "curve.csv").read_text())
    dqn = base == BaseKind.DQN
    event = event_step(points, cfg.event_accuracy, cfg.event_evaluations) if dqn else None
    return LearnRun(
        variant=Path(variant).stem,
        flags=str(flags),
        gap_px=float(gap),
        base=str(base),
        seed=int(seed),
        event_steps=event,
        budget_steps=int(record["settings"]["train"]["steps"]),
        last_validation=float(points[-1].accuracy),
        selected_steps=record.get("selected_steps"),
        test_accuracy=float(final["accuracy"]),
        test_frozen=float(final["frozen"]),
        test_collision=float(final["collision"]),
        test_unsafe=float(final["unsafe"]),
    )


def screen_runs(root: Path, cfg: LearnabilityStudyConfig, seeds: Sequence[int]):
    """Every screen run, per variant, or None while any is unfinished."""
    out: dict[str, list[LearnRun]] = {}
    for v in cfg.variants:
        runs = [
            read_run(root, cfg, v, cfg.screen_mode, cfg.screen_gap_px, BaseKind.DQN, s)
            for s in seeds[: cfg.screen_seeds]
        ]
        if any(r is None for r in runs):
            return None
        out[v] = runs
    return out


def censored_median(runs: Sequence[LearnRun]) -> float:
    """The median steps to the event, a censored run counting as its budget [env steps]."""
    return float(
        np.median([r.budget_steps if r.event_steps is None else r.event_steps for r in runs])
    )


def choose(screen: dict[str, list[LearnRun]], cfg: LearnabilityStudyConfig) -> list[str]:
    """The screen's rule (docs/learnability.md): of the variants but the first (today's,
    which goes on anyway), the ``carried`` with the fewest median steps to the event
    (censored runs counting as the budget), ties to the earlier (simpler) variant, among
    those with the event in at least two thirds of their seeds (2 of 3); if fewer than
    ``carried`` have it that often, the ``carried`` with the highest median last validation
    accuracy, ties to the simpler."""
    order = list(cfg.variants[1:])
    rank = {v: i for i, v in enumerate(order)}

    def often(v: str) -> bool:
        runs = screen[v]
        return sum(r.event_steps is not None for r in runs) * 3 >= 2 * len(runs)

    eligible = [v for v in order if often(v)]
    if len(eligible) >= cfg.carried:
        return sorted(eligible, key=lambda v: (censored_median(screen[v]), rank[v]))[: cfg.carried]
    by_accuracy = lambda v: (-float(np.median([r.last_validation for r in screen[v]])), rank[v])  # noqa: E731
    return sorted(order, key=by_accuracy)[: cfg.carried]


def all_runs(root: Path, cfg: LearnabilityStudyConfig) -> list[LearnRun]:
    """Every finished run of the study's folder: variants in the table's order, then rules,
    modes and the seeds found."""
    out = []
    variants = [(v, BaseKind.DQN) for v in cfg.variants]
    for v, base in [*variants, *((v, BaseKind.BC) for v in cfg.bc_variants)]:
        for gap in dict.fromkeys((cfg.screen_gap_px, *cfg.gaps_px)):
            for flags in dict.fromkeys((cfg.screen_mode, *cfg.modes)):
                parent = (root / run_label(v, flags, gap, base, 0)).parent
                seeds = sorted(
                    int(p.name[4:]) for p in parent.glob("seed*") if p.name[4:].isdigit()
                )
                for s in seeds:
                    run = read_run(root, cfg, v, flags, gap, base, s)
                    if run is not None:
                        out.append(run)
    return out


def to_csv(runs: Sequence[LearnRun]) -> str:
    """One row per run."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(asdict(runs[0])), lineterminator="\n")
    writer.writeheader()
    writer.writerows(asdict(r) for r in runs)
    return buf.getvalue()


def to_markdown(
    runs: Sequence[LearnRun], cfg: LearnabilityStudyConfig, chosen, q_errors=None
) -> str:
    """The learnability table: per variant, rule and mode, the event count and median steps,
    the test accuracy (median, range) and how many seeds reach the bar, the median frozen and
    collision shares, and with ``q_errors`` (``{run folder: q_error_row}``) the median Q error
    (MSE over both actions, scaled rewards; DQN only: a BC network's outputs are no Q-values,
    its row in ``Q_ERRORS`` is kept but not shown), the greedy agreement against the truth
    and the go recall on the ceiling's held-out decision states ("-": not measured)."""
    bar = cfg.event_accuracy
    q_cols = " | Q error (MSE) | agreement | go recall (held out)" if q_errors else ""
    lines = [
        f"Learnt: validation accuracy >= {bar:g} at {cfg.event_evaluations} consecutive "
        "evaluations (censored at the budget); test: the chosen network on the test block.",
        "",
        f"Chosen by the screen: {', '.join(Path(v).stem for v in chosen) or 'not yet'}.",
        "",
        "| variant | base | rule | mode | runs | learnt | median steps to learnt "
        f"| test accuracy, median (range) | test >= bar | frozen | collision{q_cols} |",
        "|---|---|---:|---|---:|---:|---:|---|---:|---:|---:|" + ("---:|" * 3 if q_errors else ""),
    ]
    cells: dict[tuple, list[LearnRun]] = {}
    for r in runs:
        cells.setdefault((r.variant, r.base, r.gap_px, r.flags), []).append(r)
    for (variant, base, gap, flags), group in cells.items():
        acc = [r.test_accuracy for r in group]
        dqn = base == BaseKind.DQN
        learnt = f"{sum(r.event_steps is not None for r in group)}/{len(group)}" if dqn else "-"
        steps = f"{censored_median(group):,.0f}" if dqn else "-"
        row = (
            f"| {variant} | {base} | {gap:g} | {flags} | {len(group)} | {learnt} | {steps} "
            f"| {np.median(acc):.3f} ({min(acc):.3f}-{max(acc):.3f}) "
            f"| {sum(a >= bar for a in acc)}/{len(group)} "
            f"| {np.median([r.test_frozen for r in group]):.3f} "
            f"| {np.median([r.test_collision for r in group]):.3f} |"
        )
        if q_errors:
            found = [q_errors.get(run_label(variant, flags, gap, base, r.seed)) for r in group]
            found = [f for f in found if f is not None]
            mse = f"{np.median([f['mse'] for f in found]):.3f}" if found and dqn else "-"
            agree = f"{np.nanmedian([f['agreement'] for f in found]):.3f}" if found else "-"
            recalls = [f["go_recall"] for f in found if "go_recall" in f]
            recall = f"{np.median(recalls):.3f} ({len(recalls)})" if recalls else "-"
            row += f" {mse} | {agree} | {recall} |"
        lines.append(row)
    return "\n".join(lines) + "\n"


# --- the Q error of every run against a Monte-Carlo truth -----------------------------------

TRUTH_DIR, Q_ERRORS = "truth", "q_errors.csv"  # in the study's folder
TRUTH_SOURCES = ("expert", "perturbed", "random")  # whose episodes give the states
#: Monte-Carlo run seeds (stream ``monte_carlo``): source j's sampling uses run 299, index j;
#: every rule's roll-outs use run 303 (``TRUTH_SEED + len(TRUTH_SOURCES)``)
TRUTH_SEED = 300


@dataclass(frozen=True)
class TruthDesign:
    """The truth's sizes: ``states_per_source`` live states from the episodes of each of
    ``TRUTH_SOURCES`` (the rule's expert, that expert perturbed with ``perturb_prob``, a
    uniformly random policy) in evaluation block ``block``, each kept with ``keep_prob``;
    roll-outs doubled from ``rollouts`` until a pair's standard error is below ``se_share``
    of the rule's spread of values, at most ``max_rollouts`` (``ground_truth.estimate``)."""

    block: int = 7
    states_per_source: int = 300
    keep_prob: float = 0.2
    perturb_prob: float = 0.3
    rollouts: int = 32
    max_rollouts: int = 1024
    se_share: float = 0.05


def truth_path(root: Path, gap: float, flags: str) -> Path:
    """A rule's truth seen in one mode: ``TRUTH_DIR/gapG-MODE.npz``."""
    return root / TRUTH_DIR / f"gap{gap:g}-{flags}.npz"


def build_truth(scenario, modes, design: TruthDesign = TruthDesign()):
    """The expert's Monte-Carlo Q under ``scenario``'s rule at the states of
    ``TRUTH_SOURCES``, seen in every mode of ``modes`` (raw inputs: a standardised learner's
    are computed from them): ``{mode: GroundTruth}`` (one Q table, one observation each) and
    the record's summary. The states do not depend on the mode: every source acts on the
    scene's true state."""

    from intersection_adapt.seeds import eval_seeds, stream_seed
    from intersection_adapt.studies import ground_truth as gt
    from intersection_adapt.world import observation
    from intersection_adapt.world.batched import BatchedCrossing

    gap, gamma, ev = scenario.rule.gap_px, scenario.dqn.gamma, scenario.evaluation
    raw = scenario.with_raw_inputs()
    parts, names = [], []
    for j, name in enumerate(TRUTH_SOURCES):
        rng = np.random.default_rng(stream_seed("monte_carlo", TRUTH_SEED - 1, j))
        policy = {
            "expert": gt.expert_policy(gap),
            "perturbed": gt.perturbed_expert(gap, design.perturb_prob, rng),
            "random": gt.random_policy(rng),
        }[name]
        seeds = eval_seeds(ev.seed_offset, design.block, 10_000)[j :: len(TRUTH_SOURCES)]
        part = gt.sample_states(raw, policy, seeds, design.states_per_source, design.keep_prob, rng)
        parts.append(part)
        names += [name] * part.n
    states = BatchedCrossing.concat(parts)
    seed_of = gt.rollout_seeds(TRUTH_SEED + len(TRUTH_SOURCES))
    est = gt.estimate(
        states, gap, gamma, seed_of, design.rollouts, design.max_rollouts, design.se_share
    )
    tables = {}
    for mode in modes:  # the same scenes, observed in each mode
        states.scenario = raw.with_flags(mode)
        states.obs_size = observation.size(states.scenario)
        tables[str(mode)] = gt.GroundTruth(
            obs=states.observe(),
            source=np.array(names),
            rules_px=np.array([gap]),
            q=est.q[None],
            se=est.se[None],
            rollouts=est.rollouts[None],
            expert_action=states.expert_actions(gap)[None],
            spread=np.array([est.spread]),
        )
    summary = next(iter(tables.values())).describe(design.se_share)
    return tables, {**summary, "design": asdict(design), "gamma": gamma}


def q_error_row(run: LearnRun, root: Path, variant: str) -> dict[str, object]:
    """One run's Q error against its rule's truth in its mode (``ground_truth.q_errors``:
    the MSE over both actions, on the expert's action, the value and advantage parts and
    the greedy agreement), its inputs standardised as its own scenario's; with its rule's
    decision states in the study (``decisions_path``), also its greedy policy's go recall
    and accuracy near the rule there (``ceiling.decision_scores``, as the ceiling's)."""
    from dataclasses import replace as swap

    from intersection_adapt.agents.checkpoints import load_dqn
    from intersection_adapt.config import load_scenario
    from intersection_adapt.studies import ground_truth as gt
    from intersection_adapt.world.observation import standardise

    table = gt.GroundTruth.load(truth_path(root, run.gap_px, run.flags))
    scenario = load_scenario(variant).with_gap(run.gap_px).with_flags(run.flags)
    table = swap(table, obs=standardise(table.obs, scenario))
    folder = root / run_label(variant, run.flags, run.gap_px, run.base, run.seed)
    model = load_dqn(folder / "model.zip")
    errors = gt.q_errors(model, table)
    tag = f"r{run.gap_px:g}"
    keep = ("mse", "mse_expert", "value", "advantage", "agreement")
    row = {"run": str(folder.relative_to(root)), **{k: errors[f"{k}_{tag}"] for k in keep}}
    decisions = decisions_path(root, run.gap_px, run.flags)
    if decisions.is_file():
        held = load_decisions(decisions)
        held = swap(held, x=standardise(held.x, scenario))
        near_px = ceiling.CeilingDesign().near_px
        recall, near = ceiling.decision_scores(Greedy(model), held, scenario, near_px)
        row |= {"go_recall": recall, "near_accuracy": near}
    return row


class Greedy:
    """A DQN model's greedy policy on a batch of observations, as ``ceiling.decision_scores``
    reads a classifier: ``act(obs (n, D)) -> (n,)``."""

    def __init__(self, model) -> None:
        self.q_net = model.q_net

    def act(self, obs: np.ndarray) -> np.ndarray:
        import torch as th

        with th.no_grad():
            q = self.q_net(th.from_numpy(np.asarray(obs, np.float32)))
        return q.argmax(dim=1).numpy()


def decisions_path(root: Path, gap: float, flags: str) -> Path:
    """Where the study keeps its rule's held-out decision states in one mode."""
    return root / TRUTH_DIR / f"decisions-gap{gap:g}-{flags}.npz"


def build_decisions(scenario, design: ceiling.CeilingDesign | None = None):
    """Held-out states of ``scenario``'s rule and mode, on raw inputs, rolled out as the
    supervised ceiling's are (``ceiling.roll_out`` then ``split``): the ceiling's own states
    for the same ``design`` (by default the ceiling's default design)."""
    design = design or ceiling.CeilingDesign()
    states = ceiling.roll_out(scenario.with_raw_inputs(), design)
    return ceiling.split(states, design.held_out_every)[1]


def save_decisions(states, path: Path) -> None:
    """``states`` (``ceiling.LabelledStates``) as arrays in ``path`` (npz, no pickles)."""
    with path.open("wb") as f:
        np.savez(f, **{k: getattr(states, k) for k in DECISION_FIELDS})


def load_decisions(path: Path):
    """The states ``save_decisions`` wrote (read without pickles)."""
    with np.load(path, allow_pickle=False) as data:
        return ceiling.LabelledStates(*(data[k] for k in DECISION_FIELDS))


DECISION_FIELDS = ("x", "y", "episode", "waiting", "gap_px")


def ensure_decisions(root: Path, cfg: LearnabilityStudyConfig, runs: Sequence[LearnRun]):
    """Roll out the decision states of every rule and mode of the ``runs`` whose model is
    still there (a packed study's runs are not measured again) that the study has not got yet
    (``build_decisions`` on the study's first variant, into ``decisions_path``; megabytes a
    rule, so they stay out of ``results/``, as the models do); one line per file written."""
    from intersection_adapt.atomic import atomic_path
    from intersection_adapt.config import load_scenario

    lines = []
    for gap, mode in dict.fromkeys((r.gap_px, r.flags) for r in with_models(root, cfg, runs)):
        path = decisions_path(root, gap, mode)
        if path.is_file():
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        held = build_decisions(load_scenario(cfg.variants[0]).with_gap(gap).with_flags(mode))
        with atomic_path(path) as tmp:
            save_decisions(held, tmp)
        lines.append(f"decision states of the {gap:g} px rule in {mode}: {int(held.waiting.sum())}")
    return lines


def read_q_errors(root: Path) -> dict[str, dict[str, object]]:
    """The rows of ``root``'s ``Q_ERRORS`` by run folder, numbers as floats ({} if none); a
    value a row has not got (measured before its column existed) is left out of it."""
    path = root / Q_ERRORS
    if not path.is_file():
        return {}
    rows = csv.DictReader(io.StringIO(path.read_text()))
    return {
        r["run"]: {k: (v if k == "run" else float(v)) for k, v in r.items() if v != ""}
        for r in rows
    }


def q_errors_csv(rows: Sequence[dict[str, object]]) -> str:
    """``rows`` as ``Q_ERRORS``: every column any row has, in the order first seen; a row
    without one leaves it empty."""
    fields = list(dict.fromkeys(k for r in rows for k in r))
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return text.getvalue()


def measure_q_errors(root: Path, cfg: LearnabilityStudyConfig, runs: Sequence[LearnRun]):
    """Every run's ``q_error_row``; a run whose ``model.zip`` is gone (a packed study) keeps
    the row ``Q_ERRORS`` had for it, and one with neither is left out."""
    names = variant_paths(cfg)
    before, rows, measurable = read_q_errors(root), [], set(with_models(root, cfg, runs))
    for r in runs:
        if r in measurable:
            rows.append(q_error_row(r, root, names[r.variant]))
        elif (label := run_label(names[r.variant], r.flags, r.gap_px, r.base, r.seed)) in before:
            rows.append(before[label])
    return rows


def variant_paths(cfg: LearnabilityStudyConfig) -> dict[str, str]:
    """Each variant's scenario path by the name a run carries."""
    return {Path(v).stem: v for v in (*cfg.variants, *cfg.bc_variants)}


def with_models(root: Path, cfg: LearnabilityStudyConfig, runs: Sequence[LearnRun]):
    """The ``runs`` whose ``model.zip`` is in the study (a packed study keeps none)."""
    names = variant_paths(cfg)
    return [
        r
        for r in runs
        if (root / run_label(names[r.variant], r.flags, r.gap_px, r.base, r.seed))
        .joinpath("model.zip")
        .is_file()
    ]
