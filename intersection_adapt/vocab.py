"""The study's vocabularies, defined once: every spelling of a mode, a simulator, a base, a
behaviour or a verdict comes from here (``tests/test_layout.py`` looks for stray literals).

Each is a ``StrEnum``, so a member is equal to its spelling in a TOML file or a JSON record
(``FlagMode("paper") == "paper"``) and is written as it.
"""

from __future__ import annotations

from enum import StrEnum


class FlagMode(StrEnum):
    """What the observation's threshold inputs say (``world/observation.py``)."""

    ORACLE = "oracle"  # "going now enters a gap of at least G and the crossing fits"
    PAPER = "paper"  # the paper's literal feature: the two cars around the ego's path are G apart
    NONE = "none"  # no threshold inputs at all
    GAPS = "gaps"  # the gap sizes (headways, the gap at the path, the cars either side), no rule


class Backend(StrEnum):
    """Which simulator trains and evaluates."""

    BATCHED = "batched"  # N scenes in numpy (world/batched.py)
    HIGHWAY = "highway"  # one highway-env env, the reference


class BaseKind(StrEnum):
    """The network an adaptation starts from."""

    DQN = "dqn"  # trained by deep Q-learning on the source rule
    BC = "bc"  # behaviour-cloned from the source rule's expert
    SCRATCH = "scratch"  # a fresh network (the control)

    @classmethod
    def trained(cls) -> tuple[BaseKind, ...]:
        """The kinds that are trained as bases (all but scratch)."""
        return (cls.DQN, cls.BC)


class Behaviour(StrEnum):
    """Who acts in an episode of a regime."""

    POLICY = "policy"  # the learner's epsilon-greedy policy
    RANDOM = "random"  # uniform actions
    EXPERT = "expert"  # the rule's true-state expert


class Ladder(StrEnum):
    """An intervention on a base's Q error (issue 23; ``grid/interventions.py``)."""

    BASE = "base"  # the untouched base, every ladder's first level
    VALUE = "value"  # a constant added to every output: the value error moves
    ADVANTAGE = "advantage"  # a zero-mean-over-actions last-layer direction: the advantage error
    HEAD = "head"  # the last layer re-initialised
    SHRINK = "shrink"  # shrink-and-perturb


class Loss(StrEnum):
    """The DQN's TD loss (``[dqn] loss``)."""

    HUBER = "huber"  # SB3's smooth L1
    MSE = "mse"  # the paper's


class BCTarget(StrEnum):
    """What behaviour cloning regresses the network on (``[bc] target``)."""

    ONEHOT = "onehot"  # MSE on the one-hot expert action, the paper's
    CE = "ce"  # cross-entropy on the expert's action


class Verdict(StrEnum):
    """A verdict, one vocabulary for every claim and study. The interventions' reading of the
    central claim (docs/dose.md) may also hold for one part of the Q error only."""

    HOLDS = "holds"
    PARTLY = "partly"
    FAILS = "does not hold"
    INCONCLUSIVE = "inconclusive"
    ACTION_GAP = "holds only for the action-gap part"
    VALUE_PART = "holds only for the value part"

    @property
    def phrase(self) -> str:
        """The claims table's wording: ``inconclusive`` reads "partly (inconclusive at these
        seeds)" there, as it always has."""
        if self is Verdict.INCONCLUSIVE:
            return "partly (inconclusive at these seeds)"
        return self.value


def parse_regime(name: str) -> tuple[Behaviour, ...]:
    """The behaviour cycle of a regime name: episode ``e`` of an env is collected by
    ``behaviours[e % len(behaviours)]`` (``random+expert``: the paper's DQN base).

    Raises:
        ValueError: an empty name or an unknown behaviour.
    """
    parts = tuple(p.strip() for p in name.split("+"))
    if not name or any(p not in set(Behaviour) for p in parts):
        raise ValueError(
            f"unknown regime {name!r}: use behaviours {', '.join(Behaviour)} joined by '+'"
        )
    return tuple(Behaviour(p) for p in parts)


def choices(enum: type[StrEnum]) -> tuple[str, ...]:
    """The spellings of an enum, in order (for argparse ``choices`` and error messages)."""
    return tuple(m.value for m in enum)
