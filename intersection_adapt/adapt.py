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
optimiser at the first gradient step.

Outputs in ``--out`` (default ``runs/adapt-BASE-gapG-seedS``): ``curve.csv``, ``curve.png``,
``summary.json``, ``model.zip``, ``scenario.json``, ``command.txt``; ``checkpoint/`` holds the
last resumable state (model, replay buffer, curve so far), written atomically after every
evaluation. Bad input exits with status 2 and one line, leaving existing files untouched.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

import torch

from intersection_adapt.agents import RegimeDQN, dqn_kwargs, new_dqn
from intersection_adapt.checkpoints import load_dqn
from intersection_adapt.cli import (
    Parser,
    UsageError,
    positive_float,
    positive_int,
    run_cli,
    run_record,
)
from intersection_adapt.config import Scenario, as_dict, load_scenario
from intersection_adapt.curves import CurveCallback, CurvePoint, from_csv, plot, summarise, to_csv
from intersection_adapt.env import make_env
from intersection_adapt.evaluate import eval_seeds
from intersection_adapt.regimes import parse_regime
from intersection_adapt.runs import RunDir, save_model
from intersection_adapt.train import final_evaluation, shipped_checkpoint

BASES = ("dqn", "bc", "scratch")
BASE_GAP_PX = 80.0  # the shipped bases were trained on the original rule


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
        if path is not None:
            raise UsageError("--base scratch takes no --base-checkpoint")
        model = new_dqn(env, scenario, seed, **overrides)
    else:
        model = load_dqn(path, env, cls=RegimeDQN, **overrides)
        model.loss = scenario.dqn.loss
        model.set_random_seed(seed)
    return model


def main(argv: list[str] | None = None) -> int:
    p = Parser(prog="python -m intersection_adapt.adapt", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--base", choices=BASES, required=True)
    p.add_argument("--gap", type=positive_float, required=True, help="the target rule [px]")
    p.add_argument("--regime", default=None, help="retraining regime (default adapt.regime)")
    p.add_argument("--steps", type=positive_int, default=None, help="env steps (adapt.steps)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--base-checkpoint", type=Path, default=None)
    p.add_argument("--scenario", default="gap120", help="scenario name or path (default gap120)")
    p.add_argument("--out", type=Path, default=None, help="run folder")
    p.add_argument("--video", type=int, default=0, metavar="N",
                   help="record N evaluation episodes of the final model to videos/")  # fmt: skip
    p.add_argument("--video-dir", type=Path, default=Path("videos"))
    p.add_argument("--force", action="store_true", help="overwrite a finished run")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--threads", type=positive_int, default=1,
                   help="torch threads (default 1: two runs fit on two cores)")  # fmt: skip
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.video < 0:
        raise UsageError(f"--video must not be negative, got {args.video}")
    scenario = load_scenario(args.scenario).with_gap(args.gap)
    regime = args.regime or scenario.adapt.regime
    try:
        parse_regime(regime)
    except ValueError as err:
        raise UsageError(str(err)) from None
    steps = args.steps or scenario.adapt.steps
    base_path = args.base_checkpoint
    if base_path is None and args.base != "scratch":
        base_path = shipped_checkpoint(args.base, BASE_GAP_PX)
    out = RunDir(args.out or Path("runs") / f"adapt-{args.base}-gap{args.gap:g}-seed{args.seed}")
    if args.resume and args.force:
        raise UsageError("--resume and --force exclude each other")
    out.prepare(force=args.force, resume=args.resume)

    env = make_env(scenario)
    ckpt = out.file("checkpoint")
    points: list[CurvePoint] = []
    wall_before = 0.0
    if args.resume:
        state = out.read_json("state.json")
        model = load_dqn(ckpt / "model.zip", env, cls=RegimeDQN, **retrain_overrides(scenario))
        model.loss = scenario.dqn.loss
        model.load_replay_buffer(ckpt / "replay.pkl")
        points = from_csv((ckpt / "curve.csv").read_text())
        wall_before = float(state["wall_s"])
        regime, steps = state["regime"], int(state["steps"])
    else:
        model = load_base(args.base, base_path, env, scenario, args.seed)
    model.set_regime(regime, args.gap, scenario)
    command = [sys.executable, "-m", "intersection_adapt.adapt", *(argv or sys.argv[1:])]
    out.write_json("scenario.json", as_dict(scenario))
    out.write("command.txt", shlex.join(command) + "\n")
    ckpt.mkdir(exist_ok=True)

    def checkpoint(point: CurvePoint) -> None:
        save_model(model, ckpt / "model.zip")
        tmp = ckpt / ".replay.tmp.pkl"
        model.save_replay_buffer(tmp)
        tmp.replace(ckpt / "replay.pkl")
        out.write("checkpoint/curve.csv", to_csv(cb.points))
        out.write_json("state.json", {"steps": steps, "regime": regime, "wall_s": point.wall_s,
                                      "num_timesteps": model.num_timesteps})  # fmt: skip

    ev = scenario.evaluation
    seeds = eval_seeds(ev.seed_offset, ev.curve_block, ev.curve_episodes)
    cb = CurveCallback(make_env(scenario), seeds, scenario.adapt.eval_every_steps, points,
                       wall_before, checkpoint)  # fmt: skip
    start = time.perf_counter()
    remaining = steps - model.num_timesteps if args.resume else steps
    if remaining > 0:
        model.learn(remaining, callback=cb, reset_num_timesteps=not args.resume,
                    progress_bar=not args.no_progress)  # fmt: skip
    if cb.points[-1].steps < model.num_timesteps:
        cb.evaluate_now()
    wall = wall_before + time.perf_counter() - start

    save_model(model, out.file("model.zip"))
    out.write("curve.csv", to_csv(cb.points))
    threshold = ev.target_accuracy
    title = f"adapt from {args.base} to gap {args.gap:g} px ({regime}), seed {args.seed}"
    plot(cb.points, out.file("curve.png"), title, threshold)
    final = final_evaluation(model, scenario)
    videos = []
    if args.video:
        from intersection_adapt.record import record

        videos = record(scenario, str(out.file("model.zip")), args.gap, args.video, 0,
                        args.video_dir)  # fmt: skip
    summary = {
        "base": args.base,
        "base_checkpoint": None if base_path is None else str(base_path),
        "gap_px": args.gap,
        "regime": regime,
        "seed": args.seed,
        "env_steps": model.num_timesteps,
        "episodes": cb.points[-1].episodes,
        "wall_s": wall,
        "steps_per_s": model.num_timesteps / wall if wall > 0 else None,
        "resumed": args.resume,
        "curve": summarise(cb.points, threshold),
        "final_evaluation": final,
        "videos": videos,
    }  # fmt: skip
    out.write("summary.json", run_record(command, as_dict(scenario), **summary))
    c = summary["curve"]
    print(f"adapted {args.base} -> gap {args.gap:g}: final accuracy {final['accuracy']:.3f} "
          f"({final['episodes']} episodes); first >= {threshold:.0%} at {c['steps_to_reach']} "
          f"steps; outputs in {out.path}/")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
