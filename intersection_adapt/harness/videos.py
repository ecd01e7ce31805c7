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
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

from intersection_adapt.agents.policies import make_policy
from intersection_adapt.atomic import write_atomic
from intersection_adapt.config import Scenario
from intersection_adapt.config.loader import build
from intersection_adapt.errors import UsageError, writable_dir
from intersection_adapt.harness.record import HudState, record_episode
from intersection_adapt.harness.records import (
    VIDEO_MANIFEST,
    RunKey,
    file_sha256,
    relative_path,
)
from intersection_adapt.provenance import run_record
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
        data = json.loads(summary.read_text())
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
    settings = json.loads((run / "summary.json").read_text())["settings"]
    return build(Scenario, settings, relative_path(run / "summary.json"))


def with_models(choices: list[Choice]) -> tuple[list[Choice], list[Choice]]:
    """The chosen runs that kept their ``model.zip``, and those that did not.

    Raises:
        UsageError: none kept it (a copy of a study's records, not its run folders).
    """
    kept = [c for c in choices if (c.run / "model.zip").is_file()]
    if not kept:
        raise UsageError(
            f"{relative_path(choices[0].run)} has no model.zip (videos need the study's own "
            "run folders, not a copy of their records)"
        )
    return kept, [c for c in choices if c not in kept]


def _where(c: Choice, root: Path) -> dict:
    """A choice as the manifest names it (its run relative to the study folder)."""
    fields = {k: v for k, v in asdict(c).items() if k != "run"}
    return fields | {"run": c.run.relative_to(root).as_posix()}


def record_study(root: Path, out: Path, regime: str, command: str) -> list[dict]:
    """Record the video of every group (``choose``) whose chosen run kept its model into
    ``out`` and write the manifest, which lists the others as ``missing``; returns the
    manifest's entries (videos relative to ``out``, runs to ``root``).

    Raises:
        UsageError: no runs, no chosen run with its model, an ``out`` that cannot be a
            folder or that holds a manifest already (nothing is overwritten); all found before
            anything is written.
    """
    choices, missing = with_models(choose(root, regime))
    if (out / VIDEO_MANIFEST).exists():
        raise UsageError(f"{relative_path(out / VIDEO_MANIFEST)} exists: remove it to record again")
    writable_dir(out, "--out")
    entries = []
    for c in choices:
        scenario = run_scenario(c.run)
        env = make_env(scenario, render_mode="rgb_array")
        model = c.run / "model.zip"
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
                "model_sha256": file_sha256(model),
                "video": f"{c.stem}.mp4",
                "still": f"{c.stem}.png",
                **{k: v for k, v in episode.items() if k != "video"},
            }
        )
    settings = {"study": relative_path(root), "regime": regime, "episode_block": 0}
    gone = [_where(c, root) | {"reason": "its run's model.zip was not kept"} for c in missing]
    write_atomic(out / VIDEO_MANIFEST, run_record(command, settings, videos=entries, missing=gone))
    return entries
