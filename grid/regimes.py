"""The eight training regimes of the paper, as data.

A regime is a per-episode cycle of behaviour policies plus the kind of learning target. Episode
``e`` (counting from 0) is collected by ``behaviours[e % len(behaviours)]``.
"""

from __future__ import annotations

from dataclasses import dataclass

#: Behaviour policy codes, shared by the learners.
BEHAVIOURS: tuple[str, ...] = ("policy", "random", "expert")
#: Learning targets: deep Q-learning, or supervised one-hot labels of the expert's action.
TARGETS: tuple[str, ...] = ("q", "supervised")


@dataclass(frozen=True)
class Regime:
    """How one network is trained.

    Attributes:
        number: the paper's row number in Table 1.
        name: short name used in files and on the command line.
        label: the paper's wording.
        behaviours: behaviour policies cycled per episode (names from ``BEHAVIOURS``).
        target: ``"q"`` (deep Q-learning) or ``"supervised"`` (one-hot of the expert action).
    """

    number: int
    name: str
    label: str
    behaviours: tuple[str, ...]
    target: str = "q"

    def __post_init__(self) -> None:
        unknown = [b for b in self.behaviours if b not in BEHAVIOURS]
        if unknown or not self.behaviours:
            raise ValueError(f"regime {self.name}: behaviours must be from {BEHAVIOURS}")
        if self.target not in TARGETS:
            raise ValueError(f"regime {self.name}: target must be one of {TARGETS}")

    def behaviour_codes(self) -> tuple[int, ...]:
        """Behaviours as indices into ``BEHAVIOURS``."""
        return tuple(BEHAVIOURS.index(b) for b in self.behaviours)


REGIMES: tuple[Regime, ...] = (
    Regime(1, "policy", "On-Policy", ("policy",)),
    Regime(2, "random", "Random Explore", ("random",)),
    Regime(3, "expert", "Expert Demos", ("expert",)),
    Regime(4, "random+policy", "Alternate (Random Explore + On-Policy)", ("random", "policy")),
    Regime(5, "random+expert", "Alternate (Random Explore + Expert Demos)", ("random", "expert")),
    Regime(6, "policy+expert", "Alternate (On-Policy + Expert Demos)", ("policy", "expert")),
    Regime(
        7,
        "random+policy+expert",
        "Alternate (Random Explore + On-Policy + Expert Demos)",
        ("random", "policy", "expert"),
    ),
    Regime(8, "supervised", "Supervised Learning", ("expert",), target="supervised"),
)
BY_NAME: dict[str, Regime] = {r.name: r for r in REGIMES}
