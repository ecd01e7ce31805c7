"""Rerunning one task of a study from its record, alone, into another folder.

A study task's record names the study's command and the task (``Task.record_command``:
``python -m intersection_adapt.study ARGS (task NAME)``). ``parse_record_command`` takes them
apart; the command module rebuilds the study with its own parser, its ``--out`` set to where
the record lies now, finds the task by name, and ``rerun_task`` runs a copy of it into another
folder on the path the study ran it (an ensemble of one when the study's ensemble size is 2 or
more: a member's numbers do not depend on its ensemble), beside links to the study's other
finished tasks, which it may read (``lay_out``). ``host_note`` says in one line when
the record was made on another host or commit, where bit-for-bit equality is not promised
(``docs/reliability.md``).
"""

from __future__ import annotations

import dataclasses
import re
import shlex
from pathlib import Path

from intersection_adapt import provenance
from intersection_adapt.errors import UsageError
from intersection_adapt.studies.executors import run_group
from intersection_adapt.studies.plan import plan
from intersection_adapt.studies.study_run import StudyRun
from intersection_adapt.studies.tasks import Task

STUDY_COMMAND = re.compile(
    r"^python -m intersection_adapt\.study(?P<args>.*) \(task (?P<task>.+)\)$"
)


def parse_record_command(command: str) -> tuple[list[str], str]:
    """The study's arguments and the task's name from a record's ``command``.

    Raises:
        UsageError: not the record of a study task.
    """
    match = STUDY_COMMAND.match(str(command))
    if match is None:
        raise UsageError(
            "the record is not a study task's (its command is not "
            "'python -m intersection_adapt.study ... (task NAME)'); rerun a single run with "
            "its own command"
        )
    return shlex.split(match["args"]), match["task"]


def study_root(folder: Path, task: str) -> Path:
    """The study folder that holds the run ``folder`` of task ``task`` (``root / task``).

    Raises:
        UsageError: the folder's path does not end with the task's name.
    """
    parts = Path(task).parts
    if Path(folder).resolve().parts[-len(parts) :] != parts:
        raise UsageError(f"{folder} is not the folder of task {task} (its record says so)")
    return Path(folder).resolve().parents[len(parts) - 1]


def find_task(study: StudyRun, name: str) -> Task:
    """The task called ``name`` in ``study``'s plan.

    Raises:
        UsageError: no such task.
    """
    for phase in plan(study):
        for task in phase:
            if task.name == name:
                return task
    raise UsageError(f"the study its record names has no task {name}")


def lay_out(study: StudyRun, task: Task, root: Path) -> Path:
    """The rerun's study folder ``root``: ``root/NAME`` for the task (new, empty) and every
    other finished task of the study linked in at its own name (a symbolic link to its folder;
    for a folder that holds the task's own, links to its files), so that the task finds its
    inputs (a base beside it, a scratch reference) where the study had them. Nothing of the
    study is written to.

    Raises:
        UsageError: ``root/NAME`` exists (nothing is overwritten).
    """
    root = Path(root)
    target = root / task.name
    if target.exists():
        raise UsageError(f"{target} exists: remove it or choose another --out")
    for phase in plan(study):
        for other in phase:
            source, link = Path(other.out), root / other.name
            if other.name == task.name or not (source / "summary.json").is_file():
                continue
            if task.name.startswith(f"{other.name}/"):  # the task's folder lies inside it
                link.mkdir(parents=True, exist_ok=True)
                for f in source.iterdir():
                    if f.is_file() and not (link / f.name).exists():
                        (link / f.name).symlink_to(f.resolve())
            elif not link.exists():
                link.parent.mkdir(parents=True, exist_ok=True)
                link.symlink_to(source.resolve(), target_is_directory=True)
    target.parent.mkdir(parents=True, exist_ok=True)
    return target


def rerun_task(study: StudyRun, task: Task, root: Path) -> tuple[Path, dict[str, object]]:
    """Run a copy of ``task`` alone into ``lay_out``'s folder; (its folder, its status)."""
    target = lay_out(study, task, root)
    together = study.ensemble_size() > 1
    (result,) = run_group([dataclasses.replace(task, out=str(target))], together)
    return target, result


def host_note(record: dict) -> str | None:
    """One line when the record's host CPU or commit is not this checkout's (None: same)."""
    versions = record.get("versions") or {}
    notes = []
    here = provenance.cpu()
    if "cpu" not in versions:
        notes.append(f"the record names no host CPU (this one: {here})")
    elif versions["cpu"] != here:
        notes.append(f"the record was made on {versions['cpu']}, this host is {here}")
    commit = provenance.provenance().get("commit")
    if record.get("commit") and commit and record["commit"] != commit:
        notes.append(f"the record is of commit {record['commit'][:7]}, this checkout {commit[:7]}")
    if not notes:
        return None
    return "note: " + "; ".join(notes) + ": numbers need not repeat bit for bit"
