"""The claim-by-claim report: ``python -m intersection_adapt.report``.

    python -m intersection_adapt.report [--grid results/grid] [--intersection results/intersection]
        [--out results/REPORT.md] [--allow-mixed]

Reads only saved results (the grid study's CSVs, the crossing study's run folders), computes
every statistic shown, draws the figures next to the report, and writes each claim of the paper
with its evidence, our measurement and a verdict that follows from the numbers by a stated rule.
It refuses results whose run records name different commits, a dirty tree or no commit, unless
``--allow-mixed``; the report's header names the commit(s) either way.
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np

from intersection_adapt import provenance
from intersection_adapt.cli import Parser, UsageError, run_cli, writable_dir, write_atomic
from intersection_adapt.curves import from_csv
from intersection_adapt.stats import bootstrap_ci, iqm, prob_improvement_ci, spearman_ci

RNG_SEED = 2024
BASES = ("dqn", "bc", "scratch")


def _rows(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        raise UsageError(f"missing result file {path}: run the study first")
    return list(csv.DictReader(path.open()))


def _f(x: float, digits: int = 2) -> str:
    if x is None or (isinstance(x, float) and np.isnan(x)):
        return "–"
    return f"{x:,.{digits}f}"


def _ci(t: tuple[float, float, float], digits: int = 2) -> str:
    return f"{_f(t[0], digits)} [{_f(t[1], digits)}, {_f(t[2], digits)}]"


def verdict_from_p(p: tuple[float, float, float]) -> str:
    """Rule: the 95% CI of the probability of improvement above 0.5 -> holds; below -> does not
    hold; straddling 0.5 -> partly (not resolved by these seeds)."""
    if p[1] > 0.5:
        return "holds"
    if p[2] < 0.5:
        return "does not hold"
    return "partly (inconclusive at these seeds)"


# --- the grid -------------------------------------------------------------------------------
def _settled_count(outcomes: str) -> int:
    """Seeds that settled at 100%, read from an ``outcomes`` cell like "settled at 100% (7/10)"."""
    head = "settled at 100% ("
    if head not in outcomes:
        return 0
    return int(outcomes.split(head, 1)[1].split("/", 1)[0])


def grid_claims(grid: Path) -> list[tuple[str, str, str, str]]:
    t1 = _rows(grid / "table1.csv")
    t2 = _rows(grid / "table2.csv")
    claims = []
    full = [r["label"] for r in t1 if float(r["acc_lo"]) >= 1.0]
    claims.append((
        "Grid: after 20,000 episodes only on-policy + expert (and supervised learning) reach 100%",
        "Table 1: ACC 1.00 for rows 6 and 8 only",
        f"ACC 1.00 in every seed (CI low = 1) for: {', '.join(full) or 'none'}",
        "holds" if {r["number"] for r in t1 if float(r["acc_lo"]) >= 1.0} == {"6", "8"} else
        "partly" if {"6", "8"} & {r["number"] for r in t1 if float(r["acc_lo"]) >= 1.0} else
        "does not hold",
    ))  # fmt: skip
    r6 = next(r for r in t1 if r["number"] == "6")
    ms = sorted(float(r["mse_star_mean"]) for r in t1)
    mq_median = float(np.median([float(r["mse_q_mean"]) for r in t1]))
    low_star = float(r6["mse_star_mean"]) == ms[0]
    high_q = float(r6["mse_q_mean"]) > mq_median
    claims.append((
        "Grid: on-policy + expert has a very low MSE* but a high MSEq",
        "Table 1 row 6: MSE* 0.0019 (lowest), MSEq 1100.96",
        f"MSE* {_f(float(r6['mse_star_mean']), 4)} (lowest: {low_star}); MSEq "
        f"{_f(float(r6['mse_q_mean']))} vs the median over regimes {_f(mq_median)}",
        "holds" if low_star and high_q else "partly" if low_star or high_q else "does not hold",
    ))  # fmt: skip
    with_r = [float(r["mse_q_mean"]) for r in t1 if "random" in r["regime"]]
    without = [float(r["mse_q_mean"]) for r in t1 if "random" not in r["regime"]]
    claims.append((
        "Grid: random exploration gives more accurate Q-values over all states (lower MSEq)",
        "Table 1: regime 4 has the lowest MSEq; the text credits random exploration",
        f"MSEq with random episodes {_f(min(with_r))}-{_f(max(with_r))}; without "
        f"{_f(min(without))}-{_f(max(without))}",
        "holds" if max(with_r) < min(without) else "partly" if np.mean(with_r) < np.mean(without)
        else "does not hold",
    ))  # fmt: skip
    for base, title in (("supervised", "one-hot base"), ("policy+expert", "DQN base")):
        rows = [r for r in t2 if r["base"] == base]
        settled = [r for r in rows if r["epi_mean"] not in ("", "nan")]
        fastest = min(settled, key=lambda r: float(r["epi_mean"]))["regime"] if settled else "none"
        sup = next(r for r in rows if r["regime"] == "supervised")
        mq_rank = sorted(rows, key=lambda r: -float(r["mse_q_mean"])).index(sup) + 1
        claims.append((
            f"Grid, {title}: supervised retraining settles at 100% fastest but has among the "
            "highest Q errors",
            "Table 2: supervised EPI 1300 / 60, MSEq among the highest",
            f"fastest to settle: {fastest}; supervised EPI {_f(float(sup['epi_mean']), 0)}, "
            f"MSEq rank {mq_rank} of {len(rows)} (1 = highest)",
            "holds" if fastest == "supervised" and mq_rank <= 3 else
            "partly" if fastest == "supervised" or mq_rank <= 3 else "does not hold",
        ))  # fmt: skip
        po = [r for r in rows if r["regime"] in ("policy", "expert")]
        # rule: a regime "does not reach 100%" when fewer than half of its seeds settle there
        never = [r["regime"] for r in po if 2 * _settled_count(r["outcomes"]) < int(r["seeds"])]
        claims.append((
            f"Grid, {title}: on-policy alone or expert demos alone do not reach 100% in 20,000 "
            "episodes",
            "Table 2: they settle at 0-23%",
            "; ".join(f"{r['regime']}: {r['outcomes']}" for r in po),
            "holds" if len(never) == 2 else "partly" if never else "does not hold",
        ))  # fmt: skip
        pe = next(r for r in rows if r["regime"] == "policy+expert")
        lowest = min(rows, key=lambda r: float(r["mse_star_mean"]))["regime"]
        median_epi = float(np.median([float(r["epi_mean"]) for r in settled]))
        parts = sum([
            _settled_count(pe["outcomes"]) == int(pe["seeds"]),
            float(pe["epi_mean"]) <= median_epi,
            lowest == "policy+expert",
        ])  # fmt: skip
        claims.append((
            f"Grid, {title}: on-policy + expert converges quickly and has the lowest MSE*",
            "Table 2: EPI 3320 / 1590, MSE* 0.0036 / 1.77",
            f"EPI {_f(float(pe['epi_mean']), 0)} ({pe['outcomes']}) vs the median EPI of the "
            f"regimes that settle, {_f(median_epi, 0)}; lowest MSE*: {lowest}",
            # rule: all three parts (every seed settles, EPI at most the median, lowest MSE*)
            {3: "holds", 0: "does not hold"}.get(parts, "partly"),
        ))  # fmt: skip
    by = {(r["base"], r["regime"]): r for r in t2}
    regimes = sorted({r["regime"] for r in t2})
    lower = sum(float(by[("policy+expert", g)]["mse_q_mean"]) < float(by[("supervised", g)]
                ["mse_q_mean"]) for g in regimes)  # fmt: skip
    claims.append((
        "Grid: retraining from the DQN base gives much lower Q errors than from the one-hot base",
        "Table 2: lower MSE* and MSEq from the DQN base in every row",
        f"MSEq lower from the DQN base for {lower} of {len(regimes)} regimes",
        "holds" if lower == len(regimes) else "partly" if lower > len(regimes) / 2 else
        "does not hold",
    ))  # fmt: skip
    return claims


# --- the crossing ---------------------------------------------------------------------------
def _load_runs(root: Path) -> dict[str, dict[int, dict]]:
    runs: dict[str, dict[int, dict]] = {}
    for seed_dir in sorted(root.glob("seed*")):
        seed = int(seed_dir.name[4:])
        for run in seed_dir.iterdir():
            summary = run / "summary.json"
            if summary.is_file():
                data = json.loads(summary.read_text())
                if (run / "curve.csv").is_file():
                    data["points"] = from_csv((run / "curve.csv").read_text())
                runs.setdefault(run.name, {})[seed] = data
    if not runs:
        raise UsageError(f"no study results in {root}: run python -m intersection_adapt.study")
    return runs


def _settle_steps(summary: dict, budget: int) -> float:
    """Steps to settle at >= 90%; a run that never settled counts as the whole budget."""
    s = summary["curve"]["steps_to_settle"]
    return float(budget if s is None else s)


def _relapses(points, threshold: float = 0.9) -> int:
    """Evaluations below ``threshold`` after the first one at or above it."""
    first = next((i for i, p in enumerate(points) if p.accuracy >= threshold), len(points))
    return sum(1 for p in points[first + 1 :] if p.accuracy < threshold)


def _curves_figure(panels, path: Path, xlabel: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 4), squeeze=False)
    for ax, (title, series) in zip(axes[0], panels, strict=True):
        for label, runs, xkey in series:
            aligned = [r for r in runs if len(r) == len(runs[0])]
            # x: the mean over seeds (episode counts at an evaluation differ a little by seed)
            xs = np.array([[getattr(p, xkey) for p in r] for r in aligned], dtype=float).mean(0)
            acc = np.array([[p.accuracy for p in r] for r in aligned])
            mean = acc.mean(axis=0)
            se = acc.std(axis=0, ddof=1) / np.sqrt(len(acc)) if len(acc) > 1 else 0 * mean
            (line,) = ax.plot(xs, mean, lw=1.5, label=f"{label} (n={len(acc)})")
            lo, hi = np.clip(mean - 1.96 * se, 0, 1), np.clip(mean + 1.96 * se, 0, 1)
            ax.fill_between(xs, lo, hi, alpha=0.2,
                            color=line.get_color(), lw=0)  # fmt: skip
        ax.set_title(title, fontsize=9)
        ax.set_xlabel(xlabel if xkey == "steps" else "training episodes")
        ax.set_ylabel("accuracy (safe crossings)")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _scatter(xs, ys, labels, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 4))
    for lab in sorted(set(labels)):
        m = np.array(labels) == lab
        ax.scatter(np.array(xs)[m], np.array(ys)[m], label=lab)
    ax.set_xscale("log")
    ax.set_xlabel("base Q error: MSE vs Monte-Carlo expert Q (both actions)")
    ax.set_ylabel("env steps to settle at >= 90% (gap 120)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def crossing(root: Path, figdir: Path) -> tuple[list[tuple[str, str, str, str]], str]:
    rng = np.random.default_rng(RNG_SEED)
    runs = _load_runs(root)
    adapt = {b: runs.get(f"adapt-{b}", {}) for b in BASES}
    seeds = sorted(set.intersection(*(set(v) for v in adapt.values()))) if all(adapt.values()) \
        else []  # fmt: skip
    if not seeds:
        raise UsageError(f"{root} has no seed with all three adaptations finished")
    budget = int(adapt["dqn"][seeds[0]]["env_steps"])
    settle = {b: np.array([_settle_steps(adapt[b][s], budget) for s in seeds]) for b in BASES}
    reach = {b: np.array([float(adapt[b][s]["curve"]["steps_to_reach"] or budget) for s in seeds])
             for b in BASES}  # fmt: skip
    settle_ep = {
        b: np.array([float(adapt[b][s]["curve"]["episodes_to_settle"] or adapt[b][s]["episodes"])
                     for s in seeds])
        for b in BASES
    }  # fmt: skip
    final = {b: np.array([adapt[b][s]["final_evaluation"]["accuracy"] for s in seeds])
             for b in BASES}  # fmt: skip
    auc = {b: np.array([adapt[b][s]["curve"]["normalised_auc"] for s in seeds]) for b in BASES}
    dips = {b: np.array([_relapses(adapt[b][s]["points"]) for s in seeds]) for b in BASES}

    lines = [f"Seeds: {', '.join(map(str, seeds))}. Budget {budget:,} env steps; a run that never "
             "settles counts as the whole budget. IQM and 95% stratified-bootstrap CIs.\n",
             "| base | steps to first 90% | steps to settle >= 90% | episodes to settle | "
             "final accuracy (500 ep.) | normalised AUC | relapses below 90% |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for b in BASES:
        cells = [
            _ci(bootstrap_ci(reach[b], iqm, rng), 0),
            _ci(bootstrap_ci(settle[b], iqm, rng), 0),
            _ci(bootstrap_ci(settle_ep[b], iqm, rng), 0),
            _ci(bootstrap_ci(final[b], iqm, rng), 3),
            _ci(bootstrap_ci(auc[b], iqm, rng), 3),
            _ci(bootstrap_ci(dips[b], np.mean, rng), 1),
        ]
        lines.append(f"| {b} | " + " | ".join(cells) + " |")
    tables = "\n".join(lines) + "\n"

    train = {b: runs.get(f"train-{b}", {}) for b in ("dqn", "bc")}
    tseeds = sorted(set(train["dqn"]) & set(train["bc"]))
    ep90 = {
        b: np.array([float(train[b][s]["curve"]["episodes_to_reach"] or np.nan) for s in tseeds])
        for b in ("dqn", "bc")
    }
    base_acc = {b: np.array([train[b][s]["final_evaluation"]["accuracy"] for s in tseeds])
                for b in ("dqn", "bc")}  # fmt: skip
    tables += (
        "\n| base (gap 80) | episodes to first 90% | final accuracy (500 ep.) |\n|---|---|---|\n"
    )
    for b in ("dqn", "bc"):
        e, a = bootstrap_ci(ep90[b], iqm, rng), bootstrap_ci(base_acc[b], iqm, rng)
        tables += f"| {b} | {_ci(e, 0)} | {_ci(a, 3)} |\n"

    qerr = {b: runs.get(f"qerror-{b}", {}) for b in ("dqn", "bc")}
    qseeds = sorted(set(qerr["dqn"]) & set(qerr["bc"]) & set(seeds))
    tables += ("\n| base | Q MSE, expert's action | Q MSE, both actions | both, expert states | "
               "both, random states |\n|---|---|---|---|---|\n")  # fmt: skip
    for b in ("dqn", "bc"):
        vals = {
            k: np.array([qerr[b][s][k] for s in qseeds])
            for k in (
                "mse_expert_action",
                "mse_both",
                "mse_both_expert_states",
                "mse_both_random_states",
            )
        }
        cells = [_ci(bootstrap_ci(v, iqm, rng), 3) for v in vals.values()]
        tables += f"| {b} | " + " | ".join(cells) + " |\n"

    original = [
        (
            f"original task (gap 80): {title}",
            [(b, [train[b][s]["points"] for s in tseeds], "episodes")],
        )
        for b, title in (("bc", "supervised"), ("dqn", "Q-learning"))
    ]
    _curves_figure(original, figdir / "fig_original_task.png", "env steps")
    adapting = [(b, [adapt[b][s]["points"] for s in seeds], "steps") for b in BASES]
    _curves_figure([("adapting to gap 120", adapting)], figdir / "fig_adaptation.png", "env steps")
    xs = [qerr[b][s]["mse_both"] for b in ("dqn", "bc") for s in qseeds]
    ys = [_settle_steps(adapt[b][s], budget) for b in ("dqn", "bc") for s in qseeds]
    labs = [b for b in ("dqn", "bc") for _ in qseeds]
    _scatter(xs, ys, labs, figdir / "fig_qerror_vs_adaptation.png")
    rho = spearman_ci(np.array(xs), np.array(ys), rng)

    def fewer_is_better(claim, evidence, what, a, b, stat, digits, better) -> tuple:
        """A claim that condition ``a`` has smaller values than ``b`` (names, arrays)."""
        (a_name, a_vals), (b_name, b_vals) = a, b
        p = prob_improvement_ci(-a_vals, -b_vals, rng)
        a_ci = _ci(bootstrap_ci(a_vals, stat, rng), digits)
        b_ci = _ci(bootstrap_ci(b_vals, stat, rng), digits)
        text = f"{what}: {a_name} {a_ci}, {b_name} {b_ci}; P({better}) = {_ci(p)}"
        return claim, evidence, text, verdict_from_p(p)

    claims = [
        fewer_is_better(
            "Crossing: the supervised (BC) model learns the original task far faster than "
            "Q-learning", "BC: 100% within 10,000 episodes; DQN: 1.5M episodes to exceed 75%",
            "episodes to 90%", ("BC", ep90["bc"]), ("DQN", ep90["dqn"]), iqm, 0, "BC faster"),
        fewer_is_better(
            "Crossing: adapting from the DQN base settles above 90% sooner than from the BC base",
            "Figure 4: DQN base settles almost instantly; BC base varies more",
            "steps to settle", ("DQN", settle["dqn"]), ("BC", settle["bc"]), iqm, 0, "DQN sooner"),
        fewer_is_better(
            "Crossing: adaptation from the BC base is less stable (more variance)",
            "Figure 4: more variance, does not fully converge",
            "evaluations below 90% after first reaching it", ("DQN", dips["dqn"]),
            ("BC", dips["bc"]), np.mean, 1, "DQN fewer"),
        fewer_is_better(
            "Crossing: starting from the trained DQN helps compared with a fresh network (our "
            "control)", "not tested in the paper (no scratch control)", "steps to settle",
            ("DQN base", settle["dqn"]), ("scratch", settle["scratch"]), iqm, 0, "DQN sooner"),
    ]  # fmt: skip
    q_of = {b: np.array([qerr[b][s]["mse_both"] for s in qseeds]) for b in ("dqn", "bc")}
    q_lower = prob_improvement_ci(-q_of["dqn"], -q_of["bc"], rng)
    verdict = ("holds" if rho[1] > 0 else "does not hold" if rho[2] < 0 else
               "partly (inconclusive at these seeds)")  # fmt: skip
    claims.append((
        "Closer to the true Q-values adapts faster",
        "Conclusions; the grid caveat says the intersection's Q error could not be measured",
        f"P(DQN base has the lower Q error) = {_ci(q_lower)}; Spearman rho(Q error, steps to "
        f"settle) over {len(xs)} bases = {_ci(rho)} (rule: CI above 0 -> holds)",
        verdict))  # fmt: skip
    return claims, tables


def _command(study: dict) -> str:
    command = study.get("command", "?")
    if isinstance(command, list):  # records before commands were kept as typed
        return " ".join(["python", *command[1:]])
    return command


def provenance_line(grid: Path, intersection: Path, allow_mixed: bool) -> str:
    """The report's provenance sentence; refuses mixed results unless ``allow_mixed``.

    Reads the commit of every run record: the grid's ``run.json`` and each ``summary.json``
    under the crossing study.

    Raises:
        UsageError: several commits, a dirty tree or an unknown commit, without ``allow_mixed``.
    """
    records = [grid / "run.json", *sorted(intersection.rglob("summary.json"))]
    labels = [provenance.of_file(r) for r in records if r.is_file()]
    if not labels:
        raise UsageError(f"no run records under {grid} or {intersection}: run the studies first")
    problem = provenance.mixture(labels)
    if problem is None:
        return f"Every result comes from commit `{labels[0]}` ({len(labels)} run records).\n"
    if not allow_mixed:
        raise UsageError(
            f"refusing to combine {problem} (rerun from one clean commit, or pass --allow-mixed)"
        )
    return (
        f"**Mixed provenance** (generated with `--allow-mixed`): {problem}. The numbers "
        "below were not all produced by one clean commit.\n"
    )


def main(argv: list[str] | None = None) -> int:
    p = Parser(prog="python -m intersection_adapt.report", description=__doc__.split("\n")[0])
    p.add_argument("--grid", type=Path, default=Path("results/grid"))
    p.add_argument("--intersection", type=Path, default=Path("results/intersection"))
    p.add_argument("--out", type=Path, default=Path("results/REPORT.md"))
    p.add_argument(
        "--allow-mixed",
        action="store_true",
        help="combine results from several commits or a dirty tree (the header says so)",
    )
    args = p.parse_args(argv)
    origin = provenance_line(args.grid, args.intersection, args.allow_mixed)
    if args.out.is_dir():
        raise UsageError(f"--out {args.out} is a folder; name the report file")
    figdir = writable_dir(args.out.parent / "report_figures", "report folder")
    claims = grid_claims(args.grid)
    more, tables = crossing(args.intersection, figdir)
    claims += more
    study = json.loads((args.intersection / "study.json").read_text()) \
        if (args.intersection / "study.json").is_file() else {}  # fmt: skip
    rel = figdir.relative_to(args.out.parent)
    text = ["# Report: does the paper's every claim hold?\n",
            "Generated by `python -m intersection_adapt.report` from saved results only "
            f"(`{args.grid}`, `{args.intersection}`); no number here is typed by hand. Verdict "
            "rules: a probability of improvement whose 95% CI lies above 0.5 *holds*, below 0.5 "
            "*does not hold*, and across 0.5 is *partly* (these seeds do not resolve it); grid "
            "claims are checked against the 10-seed tables with the rule written in each row.\n",
            f"Crossing study: `{_command(study)}`, wall "
            f"{study.get('wall_s', float('nan')) / 60:.0f} min.\n",
            origin,
            "| claim | the paper's evidence | our measurement | verdict |",
            "|---|---|---|---|"]  # fmt: skip
    text += [f"| {c} | {e} | {m} | **{v}** |" for c, e, m, v in claims]
    text += ["\n## The crossing, in numbers\n", tables,
             f"\n![original task]({rel}/fig_original_task.png)\n",
             f"![adaptation]({rel}/fig_adaptation.png)\n",
             f"![Q error vs adaptation]({rel}/fig_qerror_vs_adaptation.png)\n",
             "\nThe grid's tables and figures are in `results/grid/` (see the README).\n",
             ]  # fmt: skip
    write_atomic(args.out, "\n".join(text))
    print(f"report written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
