"""Behaviour regimes of the crossing, as data: a regime is a '+'-joined cycle of behaviours.

Episode ``e`` of each environment is collected by ``behaviours[e % len(behaviours)]``, the same
naming as the grid study: ``policy`` (the learner's epsilon-greedy policy), ``random`` (uniform
actions) and ``expert`` (the rule-based expert of the rule being trained); for example
``random+expert`` (the paper's DQN base) and ``policy+expert`` (retraining).
"""

from __future__ import annotations

BEHAVIOURS: tuple[str, ...] = ("policy", "random", "expert")


def parse_regime(name: str) -> tuple[str, ...]:
    """The behaviour cycle of a regime name.

    Raises:
        ValueError: an empty name or an unknown behaviour.
    """
    parts = tuple(p.strip() for p in name.split("+"))
    if not name or any(p not in BEHAVIOURS for p in parts):
        raise ValueError(
            f"unknown regime {name!r}: use behaviours {', '.join(BEHAVIOURS)} joined by '+'"
        )
    return parts
