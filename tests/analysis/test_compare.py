"""Comparing two studies: the same study lands inside its own CIs; a shifted one does not."""

from __future__ import annotations

from intersection_adapt.analysis.claims import ReportConfig
from intersection_adapt.analysis.compare import compare, markdown
from tests.analysis.test_claims import crossing

CFG = ReportConfig(resamples=300)


def _study(shift: int):
    settle = {
        "dqn": [1000 + shift + 100 * s for s in range(5)],
        "bc": [4000 + shift] * 5,
        "scratch": [None] * 5,
    }
    return crossing(settle)


def test_a_study_lies_inside_its_own_cis_and_a_shifted_one_does_not() -> None:
    same = compare(_study(0), _study(0), CFG)
    assert same and all(r.within for r in same)
    shifted = compare(_study(0), _study(3000), CFG)
    moved = {(r.run, r.metric): r.within for r in shifted}
    assert moved[("adapt-dqn", "steps_to_settle")] is False
    assert moved[("adapt-scratch", "steps_to_settle")] is True  # never settled in both: budget
    text = markdown(shifted, "a", "b")
    assert "**no**" in text and f"of {len(shifted)} IQMs" in text
