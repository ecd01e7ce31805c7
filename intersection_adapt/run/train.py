"""Base training on one rule: Q-learning (``dqn``) or behaviour cloning (``bc``).

Both write the same artifact, an SB3 DQN checkpoint (``model.zip``), into a run folder with
``curve.csv`` (the ``train`` command also draws ``curve.png``), ``summary.json`` (final
evaluation on ``evaluation.final_episodes`` episodes, steps, episodes, wall time, settings,
versions, provenance, command) and ``scenario.json``. ``ship`` copies the model and its summary to
``checkpoints/BASE-gapG.zip`` / ``.json``.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

from stable_baselines3.common.callbacks import BaseCallback

from intersection_adapt.agents.bc import train_bc
from intersection_adapt.agents.checkpoints import weights_sha256
from intersection_adapt.agents.dqn import new_dqn
from intersection_adapt.atomic import copy_atomic
from intersection_adapt.config import Scenario, as_dict
from intersection_adapt.provenance import provenance, versions
from intersection_adapt.records.curves import CurvePoint, summarise, to_csv
from intersection_adapt.records.summaries import BaseRecord, relative_path
from intersection_adapt.run.callbacks import BestNetwork, CurveCallback
from intersection_adapt.run.evaluate import model_evaluator
from intersection_adapt.run.folder import RunDir, save_model
from intersection_adapt.run.vecenv import make_vec_env
from intersection_adapt.seeds import eval_seeds, stream_seeds
from intersection_adapt.vocab import BaseKind, FlagMode
from intersection_adapt.world.env import make_env
from intersection_adapt.world.expert import GapExpert

CHECKPOINT_DIR = Path(__file__).resolve().parent.parent.parent / "checkpoints"
BASES = BaseKind.trained()


@dataclass(frozen=True)
class TrainRun:
    """One base training run, resolved.

    Attributes:
        base: ``dqn`` or ``bc``.
        scenario: the scenario, its rule the one trained on (its ``[bc]`` table as resolved).
        seed: the run seed.
        steps: DQN env steps (ignored by BC, which uses ``bc.episodes`` roll-outs).
        out: the run folder, prepared.
        progress: show SB3's progress bar.
        command: the command as typed.
        ship: also copy the checkpoint to ``checkpoints/``.
        tensorboard: SB3's TensorBoard log folder for DQN learning (None: no log).
    """

    base: str
    scenario: Scenario
    seed: int
    steps: int
    out: RunDir
    progress: bool = False
    command: str = ""
    ship: bool = False
    tensorboard: Path | None = None


def shipped_checkpoint(base: str, gap_px: float, scenario: Scenario | None = None) -> Path:
    """Where ``ship`` puts a base, and where ``adapt --base dqn|bc`` finds it (its record
    beside it as ``.json``): ``checkpoints/[BASES_FOLDER/]BASE-gapG[-FLAGS].zip``, the folder
    the scenario's ``bases_folder`` and the suffix its observation mode (none for ``oracle``,
    so that the reproduction's two bases keep their names)."""
    folder, suffix = CHECKPOINT_DIR, ""
    if scenario is not None:
        folder = folder / scenario.bases_folder if scenario.bases_folder else folder
        flags = scenario.observation.flags
        suffix = "" if flags == FlagMode.ORACLE else f"-{flags}"
    return folder / f"{base}-gap{gap_px:g}{suffix}.zip"


def base_label(flags: str, gap: float, base: str, seed: int) -> str:
    """A family base's name and folder: ``FLAGS/gapG/BASE/seedS``."""
    return f"{flags}/gap{gap:g}/{base}/seed{seed}"


def shipped_bases_dir(scenario: Scenario) -> Path:
    """Where ``ship`` keeps every base of a bases study, learnt or not, as the study wrote it
    (``BASES_DIR/FLAGS/gapG/KIND/seedS/model.zip`` and ``summary.json``, and ``bases.csv``):
    ``checkpoints/BASES_FOLDER/bases``, the folder a fresh clone's power study retrains."""
    folder = CHECKPOINT_DIR / scenario.bases_folder if scenario.bases_folder else CHECKPOINT_DIR
    return folder / "bases"


def unshipped_base(base: str, gap_px: float, scenario: Scenario) -> str | None:
    """Why ``adapt`` finds no shipped base of this kind and rule, when the scenario's bases
    study kept some that did not learn it: the one-line refusal naming the kept seed-0 base to
    pass as ``--base-checkpoint``. None: a shipped base exists, or no base was kept."""
    if shipped_checkpoint(base, gap_px, scenario).is_file():
        return None
    flags = scenario.observation.flags
    cell = (shipped_bases_dir(scenario) / base_label(flags, gap_px, base, 0)).parent
    kept = sorted(cell.glob("seed*/model.zip"), key=lambda p: int(p.parent.name[4:]))
    if not kept:
        return None
    return (
        f"no {base} base of the {gap_px:g} px rule ships for {flags} flags: none of the "
        f"{len(kept)} kept in {relative_path(cell)} learnt it "
        f"({relative_path(shipped_bases_dir(scenario) / 'bases.csv')}); to adapt from one anyway, "
        f"pass --base-checkpoint {relative_path(kept[0])}"
    )


def final_evaluation(model, scenario: Scenario) -> dict[str, object]:
    """The greedy policy on evaluation block 0 (``evaluation.final_episodes`` episodes), on the
    scenario's simulator, with its delay behind the rule's expert."""
    ev = scenario.evaluation
    seeds = eval_seeds(ev.seed_offset, 0, ev.final_episodes)
    return asdict(model_evaluator(scenario, seeds, delay=True)(model))


def curve_seeds(scenario: Scenario) -> list[int]:
    """The curve block's fixed evaluation episodes (``evaluation.curve_block``)."""
    ev = scenario.evaluation
    return eval_seeds(ev.seed_offset, ev.curve_block, ev.curve_episodes)


def curve_callback(
    scenario: Scenario, every_steps: int, points=None, wall_offset_s: float = 0.0, best=None
):
    """Test-while-train on the curve block's fixed episodes (``curve_seeds``)."""
    seeds = curve_seeds(scenario)
    evaluator = model_evaluator(scenario, seeds)
    return CurveCallback(evaluator, every_steps, points, wall_offset_s, best)


def run_dqn(
    scenario: Scenario,
    seed: int,
    steps: int,
    progress: bool,
    callbacks: list[BaseCallback] | None = None,
    tensorboard: Path | None = None,
):
    """Q-learning with the scenario's ``[train]`` regime; returns (model, curve points, the
    steps of the point whose networks the model has: the last, or with ``keep_best`` the
    best, restored)."""
    model = new_dqn(make_vec_env(scenario), scenario, seed, stream="dqn_train")
    model.tensorboard_log = None if tensorboard is None else str(tensorboard)
    model.set_regime(scenario.train.regime, scenario.rule.gap_px, scenario)
    best = BestNetwork() if scenario.train.keep_best else None
    cb = curve_callback(scenario, scenario.train.eval_every_steps, best=best)
    model.learn(steps, callback=[cb, *(callbacks or [])], progress_bar=progress)
    if cb.points[-1].steps < model.num_timesteps:
        cb.evaluate_now()
    if best is None:
        return model, cb.points, cb.points[-1].steps
    best.restore(model)
    return model, cb.points, best.steps


def run_bc(scenario: Scenario, seed: int):
    """Behaviour cloning (``[bc]``) into a fresh DQN network; returns (model, curve points)."""
    env = make_env(scenario)
    model = new_dqn(env, scenario, seed, stream="bc_rollout")
    model.regime = BaseKind.BC
    model.expert_gap_px = scenario.rule.gap_px
    ev = scenario.evaluation
    evaluator = model_evaluator(
        scenario, eval_seeds(ev.seed_offset, ev.curve_block, ev.curve_episodes)
    )
    points: list[CurvePoint] = []
    start = time.perf_counter()

    def after_round(n_states: int, episodes: int, loss: float) -> None:
        r = evaluator(model)
        points.append(CurvePoint.of(n_states, episodes, time.perf_counter() - start, r))

    after_round(0, 0, float("nan"))
    cfg = scenario.bc
    rollouts = stream_seeds("bc_rollout", seed, cfg.episodes)
    train_bc(model, env, GapExpert(scenario.rule.gap_px), rollouts, cfg, seed, after_round)
    return model, points


def train_base(run: TrainRun) -> BaseRecord:
    """Train ``run.base``, write its run folder (and ship it); return the summary."""
    scenario, out = run.scenario, run.out
    out.write_json("scenario.json", as_dict(scenario))
    start = time.perf_counter()
    if run.base == BaseKind.DQN:
        model, points, selected = run_dqn(
            scenario, run.seed, run.steps, run.progress, None, run.tensorboard
        )
    else:
        (model, points), selected = run_bc(scenario, run.seed), None
    wall = time.perf_counter() - start
    return finish_base(run, model, points, wall, selected_steps=selected)


def finish_base(
    run: TrainRun,
    model,
    points: list[CurvePoint],
    wall: float,
    ensemble: dict | None = None,
    selected_steps: int | None = None,
) -> BaseRecord:
    """Everything after training, for a single run or one ensemble member: the model, its
    curve and figure, the final evaluation and the record (with ``ensemble``, the member's
    place in its ensemble, and ``selected_steps``, the curve point whose networks the model
    has), and the shipped copy. Returns the record."""
    scenario, out = run.scenario, run.out
    gap = scenario.rule.gap_px
    save_model(model, out.file("model.zip"))
    out.write("curve.csv", to_csv(points))
    threshold = scenario.evaluation.target_accuracy
    dqn = run.base == BaseKind.DQN
    summary = BaseRecord(
        command=run.command,
        settings=as_dict(scenario),
        versions=versions(),
        **provenance(),
        base=run.base,
        gap_px=gap,
        seed=run.seed,
        env_steps=points[-1].steps if dqn else None,
        episodes=points[-1].episodes,
        labelled_states=None if dqn else points[-1].steps,
        wall_s=wall,
        steps_per_s=points[-1].steps / wall if dqn else None,
        final_evaluation=final_evaluation(model, scenario),
        curve=summarise(points, threshold),
        shipped_to=relative_path(shipped_checkpoint(run.base, gap, scenario)) if run.ship else None,
        ensemble=ensemble,
        selected_steps=selected_steps,
        weights_sha256=weights_sha256(model.q_net),
    )
    out.write("summary.json", summary.to_json())
    if run.ship:
        target = shipped_checkpoint(run.base, gap, scenario)
        target.parent.mkdir(parents=True, exist_ok=True)
        copy_atomic(out.file("model.zip"), target)
        copy_atomic(out.file("summary.json"), target.with_suffix(".json"))
    return summary
