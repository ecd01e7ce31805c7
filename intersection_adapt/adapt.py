"""The adaptation harness: retrain a base model on a changed rule with deep Q-learning.

    python -m intersection_adapt.adapt --base dqn|bc|scratch --gap 120 [--regime policy+expert]
        [--steps N] [--seed S] [--base-checkpoint PATH] [--scenario gap120] [--out DIR]
        [--video N] [--force] [--resume]

``dqn`` and ``bc`` load the shipped gap-80 checkpoints (``checkpoints/dqn-gap80.zip``,
``checkpoints/bc-gap80.zip``) unless ``--base-checkpoint`` names another; ``scratch`` starts
from a freshly initialised network (the control the paper lacks). Every base is retrained with
the same settings (the scenario's ``[dqn]`` and ``[adapt]`` tables): the exploration schedule
is replaced at load time by a constant ``adapt.exploration_eps`` (SB3 would otherwise restart
epsilon at 1.0), the regime acts from the first step (no uniformly random warm-up), the replay
buffer starts empty (it is not in the checkpoint), and a changed learning rate reaches the
optimiser at the first gradient step. Any target gap up to the scenario's largest spawned gap
works: the expert decides from the simulator's state, not from an observation flag.

Outputs in ``--out`` (default ``runs/adapt-BASE-gapG-seedS``): ``curve.csv``, ``curve.png``,
``summary.json``, ``model.zip``, ``scenario.json``, ``command.txt``. While it runs,
``checkpoint/`` and ``state.json`` hold a snapshot taken after every evaluation
(``intersection_adapt.snapshots``); ``--resume`` continues from it and gives exactly the run an
uninterrupted one gives. Bad input exits with status 2 and one line, leaving files untouched.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import torch
from stable_baselines3.common.callbacks import BaseCallback

from intersection_adapt import snapshots
from intersection_adapt.agents import RegimeDQN, dqn_kwargs, new_dqn, seed_run
from intersection_adapt.checkpoints import check_checkpoint_file, load_dqn
from intersection_adapt.cli import (
    Parser,
    UsageError,
    command_line,
    positive_float,
    positive_int,
    run_cli,
    run_record,
    seed_int,
    writable_dir,
)
from intersection_adapt.config import Scenario, as_dict, load_scenario
from intersection_adapt.curves import CurveCallback, from_csv, plot, summarise, to_csv
from intersection_adapt.env import make_env
from intersection_adapt.regimes import parse_regime
from intersection_adapt.runs import RunDir, save_model
from intersection_adapt.seeds import eval_seeds
from intersection_adapt.train import final_evaluation, shipped_checkpoint

BASES = ("dqn", "bc", "scratch")
BASE_GAP_PX = 80.0  # the shipped bases were trained on the original rule


@dataclass(frozen=True)
class AdaptRun:
    """One adaptation run, resolved: what ``run_adaptation`` needs.

    Attributes:
        base: ``dqn``, ``bc`` or ``scratch``.
        base_path: the checkpoint retrained (None for scratch).
        scenario: the target scenario, its rule set to the target gap.
        regime: the retraining regime.
        steps: env steps of retraining.
        seed: the run seed (``intersection_adapt.seeds``).
        out: the run folder, prepared.
        resume: continue the snapshot in ``out``.
        progress: show SB3's progress bar.
        command: the command as typed (for the record).
        videos: evaluation episodes of the final model to record.
        video_dir: where the videos go.
    """

    base: str
    base_path: Path | None
    scenario: Scenario
    regime: str
    steps: int
    seed: int
    out: RunDir
    resume: bool = False
    progress: bool = False
    command: str = ""
    videos: int = 0
    video_dir: Path = Path("videos")


def retrain_overrides(scenario: Scenario) -> dict[str, object]:
    """Settings every base is retrained with (applied at load time, before set-up)."""
    kwargs = dqn_kwargs(scenario.dqn)
    kwargs.pop("policy_kwargs")  # the network comes from the checkpoint
    eps = scenario.adapt.exploration_eps
    kwargs |= {
        "exploration_initial_eps": eps,
        "exploration_final_eps": eps,
        "learning_starts": scenario.adapt.learning_starts,
    }
    return kwargs


def load_base(base: str, path: Path | None, env, scenario: Scenario, seed: int) -> RegimeDQN:
    """The starting network: the checkpoint at ``path``, or a fresh one for ``scratch``."""
    overrides = retrain_overrides(scenario)
    if base == "scratch":
        model = new_dqn(env, scenario, seed, "adapt", **overrides)
    else:
        model = load_dqn(path, env, cls=RegimeDQN, **overrides)
        model.loss = scenario.dqn.loss
        seed_run(model, seed, "adapt")
    return model


class _SnapshotAfterEvaluation(BaseCallback):
    """Takes a snapshot at the first rollout start after each new evaluation point."""

    def __init__(self, curve: CurveCallback, run: AdaptRun, wall_before: float):
        super().__init__()
        self.curve, self.run, self.wall_before = curve, run, wall_before
        self.saved = len(curve.points)
        self.start = time.perf_counter()

    def _on_rollout_start(self) -> None:
        if len(self.curve.points) > self.saved:
            out = self.run.out
            out.write("checkpoint-curve.csv", to_csv(self.curve.points))
            snapshots.save_snapshot(
                self.model,
                out,
                {
                    "steps": self.run.steps,
                    "regime": self.run.regime,
                    "wall_s": self.wall_before + time.perf_counter() - self.start,
                },
            )
            self.saved = len(self.curve.points)

    def _on_step(self) -> bool:
        return True


def run_adaptation(run: AdaptRun, callbacks: list[BaseCallback] | None = None) -> dict:
    """Retrain ``run.base`` on ``run.scenario``'s rule; write the run folder; return the summary.

    Args:
        run: the resolved run.
        callbacks: extra SB3 callbacks (after the evaluation and snapshot ones), e.g. a test's.
    """
    scenario, out = run.scenario, run.out
    gap = scenario.rule.gap_px
    env = make_env(scenario)
    wall_before, points = 0.0, []
    if run.resume:
        model, state = snapshots.load_snapshot(out, RegimeDQN, **retrain_overrides(scenario))
        model.loss = scenario.dqn.loss
        points = from_csv(out.file("checkpoint-curve.csv").read_text())
        wall_before = float(state["wall_s"])
        regime, steps = state["regime"], int(state["steps"])
    else:
        model = load_base(run.base, run.base_path, env, scenario, run.seed)
        regime, steps = run.regime, run.steps
    model.set_regime(regime, gap, scenario)
    if run.resume:
        snapshots.restore_rng(model)
    out.write_json("scenario.json", as_dict(scenario))
    out.write("command.txt", run.command + "\n")

    ev = scenario.evaluation
    seeds = eval_seeds(ev.seed_offset, ev.curve_block, ev.curve_episodes)
    curve = CurveCallback(
        make_env(scenario), seeds, scenario.adapt.eval_every_steps, points, wall_before
    )
    snap = _SnapshotAfterEvaluation(curve, run, wall_before)
    start = time.perf_counter()
    remaining = steps - model.num_timesteps if run.resume else steps  # a base has its own count
    if remaining > 0:
        model.learn(
            remaining,
            callback=[curve, snap, *(callbacks or [])],
            reset_num_timesteps=not run.resume,
            progress_bar=run.progress,
        )
    if curve.points[-1].steps < model.num_timesteps:
        curve.evaluate_now()
    wall = wall_before + time.perf_counter() - start

    save_model(model, out.file("model.zip"))
    out.write("curve.csv", to_csv(curve.points))
    threshold = ev.target_accuracy
    title = f"adapt from {run.base} to gap {gap:g} px ({regime}), seed {run.seed}"
    plot(curve.points, out.file("curve.png"), title, threshold)
    videos = []
    if run.videos:
        from intersection_adapt.record import record

        videos = record(scenario, str(out.file("model.zip")), gap, run.videos, 0, run.video_dir)
    summary = {
        "base": run.base,
        "base_checkpoint": None if run.base_path is None else str(run.base_path),
        "gap_px": gap,
        "regime": regime,
        "seed": run.seed,
        "env_steps": model.num_timesteps,
        "episodes": curve.points[-1].episodes,
        "wall_s": wall,
        "steps_per_s": model.num_timesteps / wall if wall > 0 else None,
        "resumed": run.resume,
        "curve": summarise(curve.points, threshold),
        "final_evaluation": final_evaluation(model, scenario),
        "videos": videos,
    }
    out.write("summary.json", run_record(run.command, as_dict(scenario), **summary))
    snapshots.clear(out)
    out.file("checkpoint-curve.csv").unlink(missing_ok=True)
    return summary


def resolve(args: argparse.Namespace, command: str) -> AdaptRun:
    """Check every flag and the scenario, prepare the run folder: all before any work.

    Raises:
        UsageError, ScenarioError: bad input (exit 2, nothing written).
    """
    scenario = load_scenario(args.scenario).with_gap(args.gap)
    regime = args.regime or scenario.adapt.regime
    try:
        parse_regime(regime)
    except ValueError as err:
        raise UsageError(str(err)) from None
    base_path = args.base_checkpoint
    if args.base == "scratch" and base_path is not None:
        raise UsageError("--base scratch takes no --base-checkpoint")
    if base_path is None and args.base != "scratch":
        base_path = shipped_checkpoint(args.base, BASE_GAP_PX)
    if base_path is not None and not args.resume:
        check_checkpoint_file(base_path)
    if args.resume and args.force:
        raise UsageError("--resume and --force exclude each other")
    if args.video:
        writable_dir(args.video_dir, "--video-dir")
    out = RunDir(args.out or Path("runs") / f"adapt-{args.base}-gap{args.gap:g}-seed{args.seed}")
    out.prepare(force=args.force, resume=args.resume)
    return AdaptRun(
        args.base,
        base_path,
        scenario,
        regime,
        args.steps or scenario.adapt.steps,
        args.seed,
        out,
        args.resume,
        not args.no_progress,
        command,
        args.video,
        args.video_dir,
    )


def parser() -> Parser:
    p = Parser(
        prog="python -m intersection_adapt.adapt",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--base", choices=BASES, required=True)
    p.add_argument("--gap", type=positive_float, required=True, help="the target rule [px]")
    p.add_argument("--regime", default=None, help="retraining regime (default adapt.regime)")
    p.add_argument("--steps", type=positive_int, default=None, help="env steps (adapt.steps)")
    p.add_argument("--seed", type=seed_int, default=0)
    p.add_argument("--base-checkpoint", type=Path, default=None)
    p.add_argument("--scenario", default="gap120", help="scenario name or path (default gap120)")
    p.add_argument("--out", type=Path, default=None, help="run folder")
    p.add_argument(
        "--video",
        type=positive_int,
        default=0,
        metavar="N",
        help="record N evaluation episodes of the final model to --video-dir",
    )
    p.add_argument("--video-dir", type=Path, default=Path("videos"))
    p.add_argument("--force", action="store_true", help="overwrite a finished run")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument(
        "--threads",
        type=positive_int,
        default=1,
        help="torch threads (default 1: two runs fit on two cores)",
    )
    return p


def main(argv: list[str] | None = None, callbacks: list[BaseCallback] | None = None) -> int:
    args = parser().parse_args(argv)
    run = resolve(args, command_line("intersection_adapt.adapt", argv))
    torch.set_num_threads(args.threads)
    summary = run_adaptation(run, callbacks)
    c, final = summary["curve"], summary["final_evaluation"]
    print(
        f"adapted {run.base} -> gap {args.gap:g}: final accuracy {final['accuracy']:.3f} "
        f"({final['episodes']} episodes); first >= {c['threshold']:.0%} at "
        f"{c['steps_to_reach']} steps; outputs in {run.out.path}/"
    )
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
