"""The report's verdict rule and its generation from saved results."""

import pytest

from intersection_adapt.report import verdict_from_p


@pytest.mark.parametrize(
    ("p", "verdict"),
    [
        ((0.9, 0.7, 1.0), "holds"),
        ((0.1, 0.0, 0.3), "does not hold"),
        ((0.6, 0.3, 0.9), "partly (inconclusive at these seeds)"),
    ],
)
def test_verdict_rule(p, verdict) -> None:
    assert verdict_from_p(p) == verdict
