"""The calibration's verdict and table: every bound checked against the played policies' scores
(``checks``), and the markdown of the table, the checks and the patience columns."""

from __future__ import annotations

from dataclasses import dataclass

from intersection_adapt.vocab import FlagMode


@dataclass(frozen=True)
class Bounds:
    """What a calibrated family must show (issue 11's four bounds, the single-input one, issue
    21's pairs, and that the observation carries each rule)."""

    expert_min: float = 0.99  # each rule's expert under its own rule
    # the rule computed from the observation alone (``observation_expert``), under its rule: a
    # learner of this observation can meet the 0.90 bar only where this is above it
    observed_min: float = 0.95
    source_expert_max: float = 0.60  # the source expert under the wider target rules
    random_max: float = 0.20  # a uniformly random policy under every rule
    rewired_max: float = 0.60  # "go iff the 120-px paper input" under the widest rule
    single_input_max: float = 0.60  # the best single-input policy, paper and none, every rule
    # issue 21: each expert of a pair under the other's rule (both directions)
    far_pair: tuple[float, float] = (80.0, 160.0)
    far_pair_max: float = 0.60  # the 160-px expert under 80 is the over-caution bound
    adjacent_pairs: tuple[tuple[float, float], ...] = ((80.0, 120.0), (120.0, 160.0))
    adjacent_pair_max: float = 0.80


def checks(rows, single, rules, source_px, rewired_px, bounds: Bounds) -> list[dict[str, object]]:
    """Each bound, its measured value and whether it is met."""
    names = [f"{r:g}" for r in rules]
    widest = f"{max(rules):g}"
    wider = [f"{r:g}" for r in rules if r > rewired_px - 1e-9]
    out = []

    def check(what: str, value: float, limit: float, at_least: bool) -> None:
        ok = value >= limit if at_least else value <= limit
        sign = ">=" if at_least else "<="
        bound = f"{sign} {limit:g}"
        if any(c["check"] == what and c["bound"] == bound for c in out):
            return  # one check stated by two bounds (the source expert under the widest rule)
        out.append({"check": what, "value": value, "bound": bound, "met": bool(ok)})

    for rule, acc in rows["expert"].items():
        check(f"expert {rule} under rule {rule}", acc, bounds.expert_min, True)
    for rule in names:
        if f"observed{rule}" in rows:
            acc = rows[f"observed{rule}"][rule]
            check(f"observation expert {rule} under rule {rule}", acc, bounds.observed_min, True)
    for rule in wider:
        acc = rows[f"expert{source_px:g}"][rule]
        check(f"expert {source_px:g} under rule {rule}", acc, bounds.source_expert_max, False)
    pairs = [(p, bounds.far_pair_max) for p in [bounds.far_pair]]
    pairs += [(p, bounds.adjacent_pair_max) for p in bounds.adjacent_pairs]
    for (a, b), limit in pairs:
        a, b = f"{a:g}", f"{b:g}"
        if a in names and b in names:
            check(f"expert {a} under rule {b}", rows[f"expert{a}"][b], limit, False)
            check(f"expert {b} under rule {a}", rows[f"expert{b}"][a], limit, False)
    for rule, acc in rows["random"].items():
        check(f"random under rule {rule}", acc, bounds.random_max, False)
    if f"{FlagMode.PAPER}{rewired_px:g}" in rows:
        acc = rows[f"{FlagMode.PAPER}{rewired_px:g}"][widest]
        check(
            f"paper: go iff the {rewired_px:g}-px input, rule {widest}",
            acc,
            bounds.rewired_max,
            False,
        )
    for mode in (FlagMode.PAPER, FlagMode.NONE):
        for rule in names:
            acc = single[mode][rule]["accuracy"]
            check(
                f"{mode}: best single-input policy, rule {rule}",
                acc,
                bounds.single_input_max,
                False,
            )
    return out


def to_markdown(table: dict[str, object]) -> str:
    """The calibration as Markdown tables."""
    rules = [f"{r:g}" for r in table["rules_px"]]
    head = "| policy | " + " | ".join(f"rule {r} px" for r in rules) + " |\n"
    head += "|---|" + "---:|" * len(rules) + "\n"
    patience = table.get("patience_gaps", 0)
    judged = (
        f"with patience {patience} (an episode ends frozen once its ego has let {patience} "
        "acceptable gap(s) of the rule pass)"
        if patience
        else "without patience"
    )
    lines = [
        f"Calibration of scenario `{table['scenario']}`: {table['episodes']} held-out episodes "
        f"per cell (evaluation block {table['blocks']['held_out']}); single-input policies "
        f"chosen on {table['search_episodes']} episodes of block {table['blocks']['search']}; "
        f"judged {judged}.",
        "",
        head.rstrip("\n"),
    ]
    names = {"expert": "the rule's own expert"}
    for name, row in table["rows"].items():
        cells = " | ".join(f"{row[r]:.3f}" for r in rules)
        lines.append(f"| {names.get(name, name)} | {cells} |")
    for mode, by_rule in table["single_input"].items():
        cells = " | ".join(
            f"{c['accuracy']:.3f} ({c['input_name']} > {c['threshold']:g})"
            for c in (by_rule[r] for r in rules)
        )
        lines.append(f"| best single input, {mode} | {cells} |")
    if "outcomes" in table:
        lines += [
            "",
            "Frozen share / acceptable gaps let pass per episode / median delay behind the "
            "rule's own expert on the same traffic [s] (over the crossings):",
            "",
            head.rstrip("\n"),
        ]
        for name, by_rule in table["outcomes"].items():
            cells = " | ".join(_outcome_cell(by_rule[r]) for r in rules)
            lines.append(f"| {name} | {cells} |")
    lines += ["", "| check | value | bound | met |", "|---|---:|---|---|"]
    for c in table["checks"]:
        lines.append(
            f"| {c['check']} | {c['value']:.3f} | {c['bound']} | {'yes' if c['met'] else 'NO'} |"
        )
    return "\n".join(lines) + "\n"


def _outcome_cell(o: dict[str, float | None]) -> str:
    delay = "-" if o["median_delay_s"] is None else f"{o['median_delay_s']:.1f}"
    return f"{o['frozen_share']:.2f} / {o['rejected_gaps_mean']:.2f} / {delay}"
