"""One video per kind and cell of a study's adapted policies, at the end of their budget.

``record_study`` reads every finished adaptation under a study folder (its ``summary.json``
and ``model.zip``), groups the runs of one regime by cell (observation mode, source and
target rule) and kind, and records, for each group, the run whose final accuracy is the
group's median (the lower median of an even count; ties by folder): its greedy policy on the
first episode of the final evaluation's block (block 0, one of the episodes its final
accuracy counted), on the highway-env scene, with the HUD. The scenario is rebuilt from the
run's own record, so a later edit of the scenario file cannot change the video. Files:
``OUT/FLAGS/SOURCE-TARGET/KIND.mp4`` and ``KIND.png`` (the frame at which the ego enters the
ado lane), and ``OUT/videos.json``, the manifest the report links from; a chosen run that
did not keep its model is listed there as ``missing`` (another run is never filmed in its
place).

A study's models are not in git, so a clone of its records cannot be filmed. ``rerun`` names a
folder in the study's layout holding reruns of chosen runs, made by the same study command from
the same commit (``prepare_rerun`` lays it out; docs/results.md): a chosen run without its
model is filmed from its rerun's, once the rerun's record is shown to be the same task (commit,
settings, rule, regime, seed, base checkpoint). The manifest says so, how many members the
rerun's ensemble had, and whether its curve and final evaluation equal the study's bit for bit
(another host's rounding or another ensemble size makes a redraw: docs/reliability.md).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

from intersection_adapt.agents.policies import make_policy
from intersection_adapt.atomic import write_atomic
from intersection_adapt.config import Scenario
from intersection_adapt.config.loader import build
from intersection_adapt.errors import UsageError, writable_dir
from intersection_adapt.provenance import run_record
from intersection_adapt.records.summaries import (
    VIDEO_MANIFEST,
    RunKey,
    file_sha256,
    read_record,
    relative_path,
)
from intersection_adapt.run.recorder import HudState, record_episode
from intersection_adapt.seeds import eval_seeds
from intersection_adapt.world.env import make_env


@dataclass(frozen=True)
class Choice:
    """The run a group's video shows.

    Attributes:
        flags, source_px, target_px, kind: its cell and kind.
        run: its folder; final_accuracy: its final evaluation's accuracy.
        rank, runs: its place in the group by final accuracy (1 = lowest) and the group size.
    """

    flags: str
    source_px: float
    target_px: float
    kind: str
    run: Path
    final_accuracy: float
    rank: int
    runs: int

    @property
    def stem(self) -> str:
        """``FLAGS/SOURCE-TARGET/KIND``, the video's path below the output folder."""
        return f"{self.flags}/{self.source_px:g}-{self.target_px:g}/{self.kind}"


def choose(root: Path, regime: str) -> list[Choice]:
    """Per cell and kind of the adaptations under ``root`` run with ``regime``: the run of
    median final accuracy, by cell then kind.

    Raises:
        UsageError: ``root`` is not a folder, no such runs, or a record that is not an
            adaptation record.
    """
    if not Path(root).is_dir():
        raise UsageError(f"--study {relative_path(root)} is not a folder")
    found: dict[tuple, list[tuple[float, Path]]] = {}
    for summary in sorted(Path(root).rglob("summary.json")):
        data = read_record(summary)
        try:
            key = RunKey.of(data)
            cell = (key.flags, float(data["transfer"]["source_gap_px"]), key.gap_px, key.base)
            accuracy = float(data["transfer"]["final_accuracy"])
        except (KeyError, ValueError) as err:
            raise UsageError(
                f"{relative_path(summary)}: not an adaptation record ({err})"
            ) from None
        if key.regime == regime:
            found.setdefault(cell, []).append((accuracy, summary.parent))
    if not found:
        raise UsageError(f"no finished {regime} adaptation under {relative_path(root)}")
    out = []
    for (flags, source, target, kind), runs in sorted(found.items()):
        ranked = sorted(runs)
        i = (len(ranked) - 1) // 2
        accuracy, folder = ranked[i]
        out.append(Choice(flags, source, target, str(kind), folder, accuracy, i + 1, len(ranked)))
    return out


def run_scenario(run: Path) -> Scenario:
    """The scenario a run ran, rebuilt from its record's resolved settings."""
    settings = read_record(run / "summary.json")["settings"]
    return build(Scenario, settings, relative_path(run / "summary.json"))


#: what a rerun's record must share with the study's record of the same run
SAME_TASK = ("commit", "settings", "gap_px", "regime", "seed", "base", "base_sha256")


def model_of(c: Choice, root: Path, rerun: Path | None) -> tuple[Path, dict] | None:
    """The model that films ``c`` and the manifest's fields saying where it came from: the
    run's own ``model.zip``, else its rerun's (``rerun`` / its folder below ``root``), else
    None.

    Raises:
        UsageError: the rerun's record is not of the same task as the study's.
    """
    if (c.run / "model.zip").is_file():
        return c.run / "model.zip", {"model_from": "study"}
    if rerun is None:
        return None
    folder = rerun / c.run.relative_to(root)
    if not (folder / "model.zip").is_file():
        return None
    ours, theirs = (read_record(f / "summary.json") for f in (c.run, folder))
    differs = [k for k in SAME_TASK if ours.get(k) != theirs.get(k)]
    if differs:
        raise UsageError(
            f"{relative_path(folder)} is not a rerun of {relative_path(c.run)}: "
            f"its {differs[0]} differs"
        )
    same = all(ours.get(k) == theirs.get(k) for k in ("curve", "final_evaluation"))
    return folder / "model.zip", {
        "model_from": "rerun",
        "rerun": relative_path(folder),
        "rerun_final_accuracy": float(theirs["transfer"]["final_accuracy"]),
        "rerun_identical": same,
        "rerun_members": int((theirs.get("ensemble") or {}).get("members", 1)),
    }


def with_models(
    choices: list[Choice], root: Path, rerun: Path | None = None
) -> tuple[list[tuple[Choice, Path, dict]], list[Choice]]:
    """The chosen runs that have a model (``model_of``), each with it and its source fields,
    and those that have none.

    Raises:
        UsageError: none has a model (a copy of a study's records, not its run folders), or a
            rerun that is not of the same task.
    """
    found = [(c, model_of(c, root, rerun)) for c in choices]
    kept = [(c, *m) for c, m in found if m is not None]
    if not kept:
        raise UsageError(
            f"{relative_path(choices[0].run)} has no model.zip (videos need the study's own "
            "run folders, not a copy of their records)"
        )
    return kept, [c for c, m in found if m is None]


def prepare_rerun(root: Path, regime: str, out: Path) -> list[Choice]:
    """Lay out ``out`` so that the study's command, run from the study's commit with
    ``--out out``, reruns only the chosen runs (``choose``) that did not keep their model: every
    other finished run's ``summary.json`` is copied to its folder under ``out`` (the study
    skips a task whose record exists). Returns the choices left to rerun.

    Raises:
        UsageError: no runs, every chosen run kept its model, or an ``out`` that exists.
    """
    choices = choose(root, regime)
    todo = [c for c in choices if not (c.run / "model.zip").is_file()]
    if not todo:
        raise UsageError(f"every chosen run under {relative_path(root)} kept its model")
    if Path(out).exists():
        raise UsageError(f"{relative_path(out)} exists: a rerun needs a fresh folder")
    left_out = {c.run for c in todo}
    for summary in sorted(Path(root).rglob("summary.json")):
        if summary.parent not in left_out:
            target = out / summary.relative_to(root)
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(summary.read_bytes())
    return todo


def _where(c: Choice, root: Path) -> dict:
    """A choice as the manifest names it (its run relative to the study folder)."""
    fields = {k: v for k, v in asdict(c).items() if k != "run"}
    return fields | {"run": c.run.relative_to(root).as_posix()}


def record_study(
    root: Path, out: Path, regime: str, command: str, rerun: Path | None = None
) -> list[dict]:
    """Record the video of every group (``choose``) whose chosen run kept its model, or has a
    rerun under ``rerun`` that did, into ``out`` and write the manifest, which lists the
    others as ``missing``; returns the manifest's entries (videos relative to ``out``, runs to
    ``root``).

    Raises:
        UsageError: no runs, no chosen run with a model, a rerun of another task, an ``out``
            that cannot be a folder or that holds a manifest already (nothing is
            overwritten); all found before anything is written.
    """
    if rerun is not None and not Path(rerun).is_dir():
        raise UsageError(f"--rerun {relative_path(rerun)} is not a folder")
    choices, missing = with_models(choose(root, regime), root, rerun)
    if (out / VIDEO_MANIFEST).exists():
        raise UsageError(f"{relative_path(out / VIDEO_MANIFEST)} exists: remove it to record again")
    writable_dir(out, "--out")
    entries = []
    for c, model, source in choices:
        scenario = run_scenario(c.run)
        env = make_env(scenario, render_mode="rgb_array")
        policy = make_policy(str(model), env, scenario.rule.gap_px)
        (seed,) = eval_seeds(scenario.evaluation.seed_offset, 0, 1)
        hud = HudState.of(scenario, f"{c.kind} adapted")
        video, still = out / f"{c.stem}.mp4", out / f"{c.stem}.png"
        video.parent.mkdir(parents=True, exist_ok=True)
        fps = scenario.scene.simulation_hz
        episode = record_episode(env, policy, seed, video, fps, hud, still)
        env.close()
        entries.append(
            {
                **_where(c, root),
                **source,
                "model_sha256": file_sha256(model),
                "video": f"{c.stem}.mp4",
                "still": f"{c.stem}.png",
                **{k: v for k, v in episode.items() if k != "video"},
            }
        )
    settings = {"study": relative_path(root), "regime": regime, "episode_block": 0}
    settings |= {"rerun": None if rerun is None else relative_path(rerun)}
    gone = [_where(c, root) | {"reason": "its run's model.zip was not kept"} for c in missing]
    write_atomic(out / VIDEO_MANIFEST, run_record(command, settings, videos=entries, missing=gone))
    return entries


def study_videos(
    root: Path, out: Path, rerun: Path | None, prepare: Path | None, regime: str, command: str
) -> list[str]:
    """``record --study``: with ``prepare``, lay out that rerun folder (``prepare_rerun``),
    else record into ``out`` (``record_study``); returns the lines to print."""
    if prepare is not None:
        todo = prepare_rerun(root, regime, prepare)
        return [f"to rerun: {c.run.relative_to(root).as_posix()} ({c.stem})" for c in todo]
    return [
        f"{out / e['video']}: {e['outcome']} ({e['run']}, {e['rank']}/{e['runs']})"
        for e in record_study(root, out, regime, command, rerun)
    ]
