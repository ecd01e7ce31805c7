"""Regime names of the crossing learner."""

import pytest

from intersection_adapt.vocab import parse_regime


@pytest.mark.parametrize(
    ("name", "cycle"),
    [
        ("policy", ("policy",)),
        ("random+expert", ("random", "expert")),
        ("policy+expert", ("policy", "expert")),
        ("random+policy+expert", ("random", "policy", "expert")),
    ],
)
def test_parse(name, cycle) -> None:
    assert parse_regime(name) == cycle


@pytest.mark.parametrize("name", ["", "greedy", "policy+", "random+demo"])
def test_unknown_regimes_are_rejected(name) -> None:
    with pytest.raises(ValueError, match="unknown regime"):
        parse_regime(name)
