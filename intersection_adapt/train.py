"""Train a base model on a rule: ``python -m intersection_adapt.train --base dqn|bc --gap 80``.

    python -m intersection_adapt.train --base dqn|bc --gap 80 [--seed S] [--steps N]
        [--scenario gap80] [--out DIR] [--ship] [--force]

``dqn``: Q-learning with the scenario's ``[train]`` regime (default ``random+expert``, the
paper's); ``bc``: behaviour cloning (``[bc]``). Both write an SB3 DQN checkpoint (``model.zip``)
with ``curve.csv``, ``curve.png``, ``summary.json`` (final evaluation on
``evaluation.final_episodes`` episodes, steps, episodes, wall time, settings, versions, commit,
command) and ``scenario.json``. ``--ship`` also copies the model and its summary to
``checkpoints/BASE-gapG.zip`` / ``.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from dataclasses import asdict
from pathlib import Path

import torch

from intersection_adapt.agents import new_dqn
from intersection_adapt.bc import train_bc
from intersection_adapt.cli import (
    Parser,
    command_line,
    positive_float,
    positive_int,
    run_cli,
    run_record,
    seed_int,
    writable_dir,
)
from intersection_adapt.config import Scenario, as_dict, load_scenario
from intersection_adapt.curves import CurveCallback, CurvePoint, greedy, plot, summarise, to_csv
from intersection_adapt.env import make_env
from intersection_adapt.evaluate import evaluate
from intersection_adapt.expert import GapExpert
from intersection_adapt.runs import RunDir, copy_atomic, save_model
from intersection_adapt.seeds import eval_seeds, stream_seeds

CHECKPOINT_DIR = Path(__file__).resolve().parent.parent / "checkpoints"
BASES = ("dqn", "bc")


def shipped_checkpoint(base: str, gap_px: float) -> Path:
    """Where ``--ship`` puts a base: ``checkpoints/BASE-gapG.zip`` (its record beside it)."""
    return CHECKPOINT_DIR / f"{base}-gap{gap_px:g}.zip"


def final_evaluation(model, scenario: Scenario) -> dict[str, object]:
    ev = scenario.evaluation
    env = make_env(scenario)
    return asdict(evaluate(greedy(model), env, eval_seeds(ev.seed_offset, 0, ev.final_episodes)))


def run_dqn(scenario: Scenario, seed: int, steps: int, progress: bool):
    env = make_env(scenario)
    model = new_dqn(env, scenario, seed, stream="dqn_train")
    model.set_regime(scenario.train.regime, scenario.rule.gap_px, scenario)
    ev = scenario.evaluation
    cb = CurveCallback(
        make_env(scenario),
        eval_seeds(ev.seed_offset, ev.curve_block, ev.curve_episodes),
        scenario.train.eval_every_steps,
    )
    model.learn(steps, callback=cb, progress_bar=progress)
    if cb.points[-1].steps < model.num_timesteps:
        cb.evaluate_now()
    return model, cb.points


def run_bc(scenario: Scenario, seed: int):
    env = make_env(scenario)
    model = new_dqn(env, scenario, seed, stream="bc_rollout")
    model.regime = "bc"
    model.expert_gap_px = scenario.rule.gap_px
    ev = scenario.evaluation
    eval_env = make_env(scenario)
    seeds = eval_seeds(ev.seed_offset, ev.curve_block, ev.curve_episodes)
    points: list[CurvePoint] = []
    start = time.perf_counter()

    def after_round(n_states: int, episodes: int, loss: float) -> None:
        r = evaluate(greedy(model), eval_env, seeds)
        points.append(CurvePoint.of(n_states, episodes, time.perf_counter() - start, r))

    after_round(0, 0, float("nan"))
    cfg = scenario.bc
    train_bc(
        model,
        env,
        GapExpert(scenario.rule.gap_px),
        stream_seeds("bc_rollout", seed, cfg.episodes),
        cfg,
        seed,
        after_round,
    )
    return model, points


def main(argv: list[str] | None = None) -> int:
    p = Parser(
        prog="python -m intersection_adapt.train",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--base", choices=BASES, required=True)
    p.add_argument("--gap", type=positive_float, default=80.0, help="the rule [px] (default 80)")
    p.add_argument("--seed", type=seed_int, default=0)
    p.add_argument(
        "--steps", type=positive_int, default=None, help="DQN env steps (default: train.steps)"
    )
    p.add_argument(
        "--episodes", type=positive_int, default=None, help="BC roll-outs (default: bc.episodes)"
    )
    p.add_argument("--scenario", default="gap80", help="scenario name or path (default gap80)")
    p.add_argument("--out", type=Path, default=None, help="run folder")
    p.add_argument("--ship", action="store_true", help="also copy to checkpoints/")
    p.add_argument("--force", action="store_true", help="overwrite a finished run")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument(
        "--threads",
        type=positive_int,
        default=1,
        help="torch threads (default 1: two runs fit on two cores)",
    )
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    scenario = load_scenario(args.scenario).with_gap(args.gap)
    if args.episodes:
        scenario = dataclasses.replace(
            scenario, bc=dataclasses.replace(scenario.bc, episodes=args.episodes)
        )
    steps = args.steps or scenario.train.steps
    if args.ship:
        writable_dir(CHECKPOINT_DIR, "checkpoint folder")
    out = RunDir(args.out or Path("runs") / f"train-{args.base}-gap{args.gap:g}-seed{args.seed}")
    out.prepare(force=args.force)
    command = command_line("intersection_adapt.train", argv)
    out.write_json("scenario.json", as_dict(scenario))
    start = time.perf_counter()
    if args.base == "dqn":
        model, points = run_dqn(scenario, args.seed, steps, not args.no_progress)
    else:
        model, points = run_bc(scenario, args.seed)
    wall = time.perf_counter() - start
    save_model(model, out.file("model.zip"))
    out.write("curve.csv", to_csv(points))
    threshold = scenario.evaluation.target_accuracy
    plot(
        points,
        out.file("curve.png"),
        f"{args.base} base, gap {args.gap:g} px, seed {args.seed}",
        threshold,
    )
    final = final_evaluation(model, scenario)
    extra = {
        "base": args.base,
        "gap_px": args.gap,
        "seed": args.seed,
        "env_steps": points[-1].steps if args.base == "dqn" else None,
        "episodes": points[-1].episodes,
        "labelled_states": points[-1].steps if args.base == "bc" else None,
        "wall_s": wall,
        "steps_per_s": (points[-1].steps / wall) if args.base == "dqn" else None,
        "final_evaluation": final,
        "curve": summarise(points, threshold),
    }
    out.write("summary.json", run_record(command, as_dict(scenario), **extra))
    print(
        f"{args.base} base: accuracy {final['accuracy']:.3f} on {final['episodes']} "
        f"evaluation episodes; outputs in {out.path}/"
    )
    if args.ship:
        target = shipped_checkpoint(args.base, args.gap)
        copy_atomic(out.file("model.zip"), target)
        copy_atomic(out.file("summary.json"), target.with_suffix(".json"))
        print(f"shipped to {target}")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
