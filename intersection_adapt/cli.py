"""Command-line plumbing only: argument types, shared flags, one-line errors, a progress bar.

The error types live in ``intersection_adapt.errors`` and run records in
``intersection_adapt.provenance``; they are re-exported here for the commands. No module below
the commands imports this one (``tests/test_layout.py``).

Exit statuses: 0 done; 2 bad input (a flag, a scenario value, a checkpoint, an output path),
found before any work starts; 1 an OS error while working (disk full, a folder removed under
the run), after which nothing is left half-written; 130 interrupted (resumable where the
command says so). Every error is one line on stderr.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from intersection_adapt import provenance
from intersection_adapt.argtypes import (
    Parser,
    checkout_dir,
    non_negative_int,
    positive_float,
    positive_int,
    seed_below,
)
from intersection_adapt.errors import (
    ScenarioError,
    UsageError,
    replaced,
    require_module,
    tensorboard_dir,
    writable_dir,
)
from intersection_adapt.provenance import command_line, run_record, versions
from intersection_adapt.seeds import MAX_SEED, SEEDS_PER_BLOCK
from intersection_adapt.vocab import Backend, FlagMode, choices, parse_regime

__all__ = [
    "Parser",
    "ScenarioError",
    "UsageError",
    "checkout_dir",
    "command_line",
    "non_negative_int",
    "positive_float",
    "positive_int",
    "replaced",
    "require_module",
    "run_record",
    "tensorboard_dir",
    "versions",
    "writable_dir",
]


#: A run seed: a whole number in ``[0, MAX_SEED)`` (``intersection_adapt.seeds``).
seed_int = seed_below(MAX_SEED)


def block_episodes(text: str) -> int:
    """A number of evaluation episodes: ``1..10_000`` (one evaluation block)."""
    value = positive_int(text)
    if value > SEEDS_PER_BLOCK:
        raise argparse.ArgumentTypeError(
            f"expected at most {SEEDS_PER_BLOCK} episodes (one evaluation block), got {value}"
        )
    return value


def run_cli(main: Callable[[list[str] | None], int], argv: list[str] | None = None) -> int:
    """Run a ``main`` so that bad input is one line on stderr and exit status 2."""
    prog = Path(sys.argv[0]).stem if argv is None else "command"
    provenance.remember_start()
    try:
        return main(argv)
    except (UsageError, ScenarioError) as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except OSError as err:  # at write time: disk full, permissions, a path that went away
        where = f" ({err.filename})" if err.filename else ""
        print(f"{prog}: error: {err.strerror or err}{where}", file=sys.stderr)
        return 1


def request(cls: type, args: argparse.Namespace) -> Any:
    """A request dataclass from parsed flags (the fields it has; the rest stay in ``args``)."""
    names = {f.name for f in dataclasses.fields(cls)}
    return cls(**{k: v for k, v in vars(args).items() if k in names and v is not None})


def regime(text: str) -> str:
    """A behaviour regime name (``policy+expert``), checked."""
    try:
        parse_regime(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    return text


def shown(value: Any) -> str:
    """A value as a command prints it: no Python ``None`` or ``nan`` (``-``), floats to 4
    significant digits, enums by their value."""
    if value is None or (isinstance(value, float) and value != value):
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(getattr(value, "value", value))


def add_wait_argument(p: argparse.ArgumentParser) -> None:
    """``--wait``: wait for another command writing the same output folder (``locks``)."""
    p.add_argument(
        "--wait", action="store_true", help="wait while another command writes the output folder"
    )


def holding(folder: Path, command: str, wait: bool, what: str = "output folder"):
    """A zero-argument factory of the lock on ``folder`` (``locks.folder_lock``), for a library
    function that takes it once its inputs are checked."""
    from intersection_adapt.locks import folder_lock

    return lambda: folder_lock(folder, command, wait, what)


def add_run_arguments(p: argparse.ArgumentParser, resumable: bool = False) -> None:
    """The flags every training command shares: progress bar, threads, TensorBoard, and
    ``--force`` (or, for a ``resumable`` command, ``--force`` or ``--resume``)."""
    group = p.add_mutually_exclusive_group()
    group.add_argument("--force", action="store_true", help="overwrite a finished run")
    if resumable:
        group.add_argument("--resume", action="store_true", help="continue an interrupted run")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_wait_argument(p)
    add_flags_argument(p)
    p.add_argument(
        "--sim",
        choices=choices(Backend),
        default=None,
        help="simulator: batched numpy scenes or the highway-env env (default: the scenario's)",
    )
    p.add_argument(
        "--threads",
        type=positive_int,
        default=1,
        help="torch threads (default 1: two runs fit on two cores)",
    )
    p.add_argument(
        "--tensorboard",
        type=Path,
        default=None,
        metavar="DIR",
        help="log SB3's DQN training to DIR for TensorBoard (the [tensorboard] extra)",
    )


def add_flags_argument(p: argparse.ArgumentParser) -> None:
    """``--flags oracle|paper|none``: the observation mode (default: the scenario's)."""
    p.add_argument(
        "--flags",
        choices=choices(FlagMode),
        default=None,
        help="observation threshold inputs: oracle, paper or none (default: the scenario's)",
    )


def add_video_arguments(p: argparse.ArgumentParser) -> None:
    """``--video N``, ``--video-dir`` and ``--no-hud`` for commands that record the final model."""
    p.add_argument(
        "--video",
        type=positive_int,
        default=0,
        metavar="N",
        help="record N evaluation episodes of the final model to --video-dir",
    )
    p.add_argument("--video-dir", type=Path, default=Path("videos"))
    p.add_argument("--no-hud", action="store_true", help="videos without the overlay")


def add_policy_arguments(p: argparse.ArgumentParser, episodes: int, required: bool = True) -> None:
    """The flags that choose a policy, its rule and its evaluation episodes (``required``
    False: the command checks ``--policy`` and ``--gap`` itself)."""
    p.add_argument("--policy", required=required, help="expert, random, or an SB3 .zip")
    p.add_argument("--gap", type=positive_float, required=required, help="the rule judged [px]")
    p.add_argument(
        "--expert-gap",
        type=positive_float,
        default=None,
        help="the expert's own threshold [px] (default: --gap)",
    )
    p.add_argument("--episodes", type=block_episodes, default=episodes)
    p.add_argument("--seed", type=seed_int, default=0, help="evaluation block (default 0)")
    p.add_argument("--scenario", default="gap80", help="scenario name or path (default gap80)")
    add_flags_argument(p)


class TaskProgress:
    """A progress bar over a study's tasks, counting done, skipped and failed ones."""

    def __init__(self, total: int):
        from tqdm import tqdm

        self._tqdm = tqdm
        self.bar = tqdm(total=total, desc="study tasks", unit="task")
        self.counts = {"done": 0, "skipped": 0, "failed": 0}

    def __call__(self, result: dict) -> None:
        failed = str(result["status"]).startswith("failed")
        self.counts["failed" if failed else result["status"]] += 1
        self.bar.update(1)
        self.bar.set_postfix(self.counts)
        if failed:
            self._tqdm.write(f"task {result['task']} {result['status']}")

    def close(self) -> str:
        self.bar.close()
        c = self.counts
        return f"{c['done']} done, {c['skipped']} skipped, {c['failed']} failed"
