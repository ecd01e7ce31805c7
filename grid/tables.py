"""Tables 1 and 2 of the grid study as rows, Markdown and CSV, beside the paper's values."""

from __future__ import annotations

import csv
import io

import numpy as np

from grid import paper
from grid.study import Group, StudyResult, ci, epi_summary


def _fmt(x: float, integer: bool = False) -> str:
    if np.isnan(x):
        return "–"
    if integer:
        return f"{x:.0f}"
    if abs(x) < 0.1 and x != 0:
        return f"{x:.4f}"
    return f"{x:.2f}"


def _cell(m: tuple[float, float, float], integer: bool = False) -> str:
    mean, lo, hi = m
    if np.isnan(mean):
        return "–"
    return f"{_fmt(mean, integer)} [{_fmt(lo, integer)}, {_fmt(hi, integer)}]"


def _ci_columns(name: str, t: tuple[float, float, float]) -> dict[str, float]:
    """A (mean, low, high) triple as the CSV columns ``NAME_mean``, ``NAME_lo``, ``NAME_hi``."""
    return dict(zip((f"{name}_mean", f"{name}_lo", f"{name}_hi"), t, strict=True))


def table1_rows(result: StudyResult) -> list[dict[str, object]]:
    """One row per regime: ACC, MSE*, MSEq as mean and 95% CI over seeds, and the paper's."""
    rows = []
    for g in result.table1:
        n = g.regime.number
        acc = ci(g.curves[:, -1], result.config, 1, n, 0)
        ms = ci(g.mse_star, result.config, 1, n, 1)
        mq = ci(g.mse_q, result.config, 1, n, 2)
        p_acc, p_ms, p_mq = paper.TABLE1[g.regime.name]
        rows.append(
            {
                "number": n,
                "regime": g.regime.name,
                "label": g.regime.label,
                "seeds": len(g.mse_q),
                **_ci_columns("acc", acc),
                **_ci_columns("mse_star", ms),
                **_ci_columns("mse_q", mq),
                "paper_acc": p_acc,
                "paper_mse_star": p_ms,
                "paper_mse_q": p_mq,
            }
        )
    return rows


def _epi(g: Group, result: StudyResult, key: tuple[int, ...]) -> tuple[float, float, float]:
    settled = np.array([s.episodes for s in g.settling if s.episodes is not None], dtype=float)
    return ci(settled, result.config, *key)


def table2_rows(result: StudyResult) -> list[dict[str, object]]:
    """One row per (base, regime): EPI over the seeds that settled at 100%, how the others
    ended, final accuracy, MSE*, MSEq, and the paper's values."""
    rows = []
    for g in result.table2:
        b = result.config.bases.index(g.base)
        n = g.regime.number
        epi = _epi(g, result, (2, b, n, 0))
        acc = ci(g.curves[:, -1], result.config, 2, b, n, 1)
        ms = ci(g.mse_star, result.config, 2, b, n, 2)
        mq = ci(g.mse_q, result.config, 2, b, n, 3)
        p_epi, p_ms, p_mq = paper.TABLE2.get(g.base, {}).get(g.regime.name, ("–", np.nan, np.nan))
        rows.append(
            {
                "base": g.base,
                "number": n,
                "regime": g.regime.name,
                "label": g.regime.label,
                "seeds": len(g.mse_q),
                **_ci_columns("epi", epi),
                "outcomes": epi_summary(g.settling),
                **_ci_columns("final_acc", acc),
                **_ci_columns("mse_star", ms),
                **_ci_columns("mse_q", mq),
                "paper_epi": p_epi,
                "paper_mse_star": p_ms,
                "paper_mse_q": p_mq,
            }
        )
    return rows


def to_csv(rows: list[dict[str, object]]) -> str:
    """Rows as CSV text (header from the first row)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def _ci3(row: dict[str, object], key: str) -> str:
    values = (row[f"{key}_mean"], row[f"{key}_lo"], row[f"{key}_hi"])
    return _cell(values, integer=key == "epi")  # type: ignore[arg-type]


def table1_markdown(rows: list[dict[str, object]], n_seeds: int, episodes: int) -> str:
    """Table 1 as Markdown: ours (mean [95% CI] over seeds) beside the paper's single run."""
    head = (
        f"Table 1: original task, {episodes} episodes, mean [95% bootstrap CI] over "
        f"{n_seeds} seeds; the paper's single run in parentheses.\n\n"
        "| # | Algorithm | ACC | (paper) | MSE* | (paper) | MSEq | (paper) |\n"
        "|---|---|---|---|---|---|---|---|\n"
    )
    lines = [
        f"| {r['number']} | {r['label']} | {_ci3(r, 'acc')} | {_fmt(r['paper_acc'])} | "
        f"{_ci3(r, 'mse_star')} | {_fmt(r['paper_mse_star'])} | {_ci3(r, 'mse_q')} | "
        f"{_fmt(r['paper_mse_q'])} |"
        for r in rows
    ]
    return head + "\n".join(lines) + "\n"


BASE_TITLES = {"supervised": "one-hot encoded (supervised)", "policy+expert": "optimal DQN"}


def table2_markdown(rows: list[dict[str, object]], n_seeds: int, episodes: int) -> str:
    """Table 2 as Markdown, one block per base model."""
    out = [
        f"Table 2: retraining on the swapped task, {episodes} episodes. EPI is the number of "
        "episodes after which accuracy stays at 100%, mean [95% bootstrap CI] over the seeds "
        f"that settled there; *outcomes* says how all {n_seeds} seeds ended. "
        "The paper's single run in parentheses.\n"
    ]
    for base in dict.fromkeys(r["base"] for r in rows):
        title = BASE_TITLES.get(str(base), str(base))
        out.append(
            f"\n**Pre-trained model: {title}** (base regime `{base}`)\n\n"
            "| Retraining | EPI | outcomes | (paper EPI) | final ACC | MSE* | (paper) | MSEq | "
            "(paper) |\n|---|---|---|---|---|---|---|---|---|"
        )
        for r in rows:
            if r["base"] != base:
                continue
            out.append(
                f"| {r['label']} | {_ci3(r, 'epi')} | {r['outcomes']} | {r['paper_epi']} | "
                f"{_ci3(r, 'final_acc')} | {_ci3(r, 'mse_star')} | {_fmt(r['paper_mse_star'])} |"
                f" {_ci3(r, 'mse_q')} | {_fmt(r['paper_mse_q'])} |"
            )
    return "\n".join(out) + "\n"
