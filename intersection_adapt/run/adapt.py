"""Adaptation: retrain a base on a changed rule with deep Q-learning, resumable exactly.

Every base is retrained with the same settings (the scenario's ``[dqn]`` and ``[adapt]``
tables): the exploration schedule is replaced at load time by a constant
``adapt.exploration_eps`` (SB3 would otherwise restart epsilon at 1.0), the regime acts from the
first step (no uniformly random warm-up), the replay buffer starts empty (it is not in the
checkpoint), and a changed learning rate reaches the optimiser at the first gradient step. Any
target gap up to the scenario's largest spawned gap works: the expert decides from the
simulator's state, not from an observation flag.

The run folder gets ``curve.csv``, ``summary.json``, ``model.zip``, ``scenario.json`` and
``command.txt`` (the ``adapt`` command also draws ``curve.png``; a study's runs keep none).
While it runs, ``checkpoint/`` and ``state.json`` hold a snapshot taken after every evaluation
(``intersection_adapt.run.snapshots``); resuming from it gives exactly the run an
uninterrupted one gives.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from stable_baselines3.common.callbacks import BaseCallback

from intersection_adapt.agents.checkpoints import check_spaces, checkpoint_weights_sha256, load_dqn
from intersection_adapt.agents.dqn import RegimeDQN, dqn_kwargs, new_dqn, seed_run
from intersection_adapt.config import Scenario, as_dict, check_gap, load_scenario
from intersection_adapt.errors import UsageError, tensorboard_dir, writable_dir
from intersection_adapt.provenance import provenance, versions
from intersection_adapt.records.curves import from_csv, summarise, to_csv
from intersection_adapt.records.summaries import (
    RunSummary,
    TransferMetrics,
    relative_path,
)
from intersection_adapt.run import snapshots
from intersection_adapt.run.callbacks import CurveCallback
from intersection_adapt.run.evaluate import model_evaluator
from intersection_adapt.run.folder import RunDir, save_model
from intersection_adapt.run.recorder import record
from intersection_adapt.run.train import (
    curve_callback,
    final_evaluation,
    shipped_checkpoint,
    unshipped_base,
)
from intersection_adapt.run.transfer import base_env_steps, transfer_metrics
from intersection_adapt.run.vecenv import BatchedVecEnv, make_vec_env, n_envs
from intersection_adapt.seeds import eval_seeds
from intersection_adapt.vocab import BaseKind

BASES = tuple(BaseKind)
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
        hud: draw the overlay on the videos.
        tensorboard: SB3's TensorBoard log folder (None: no log).
        scratch_reference: the scratch run of the same seed (for ``transfer_ratio``).
        source_gap_px: the rule the base was trained on [px]: where the shipped base is found,
            and the rule forgetting is measured on.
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
    video_dir: Path = field(default_factory=lambda: Path("videos"))
    hud: bool = True
    tensorboard: Path | None = None
    scratch_reference: RunSummary | None = None
    source_gap_px: float = BASE_GAP_PX


@dataclass(frozen=True)
class AdaptRequest:
    """An adaptation as asked for (the command's flags); ``prepare`` checks and resolves it."""

    base: str
    gap: float
    regime: str | None = None
    steps: int | None = None
    seed: int = 0
    base_checkpoint: Path | None = None
    scenario: str = "gap120"
    out: Path | None = None
    video: int = 0
    video_dir: Path = field(default_factory=lambda: Path("videos"))
    no_hud: bool = False
    force: bool = False
    resume: bool = False
    no_progress: bool = False
    tensorboard: Path | None = None
    sim: str | None = None
    flags: str | None = None
    scratch_reference: Path | None = None
    source_gap: float = BASE_GAP_PX


def prepare(request: AdaptRequest, command: str, create_folder: bool = True) -> AdaptRun:
    """Check the request and the scenario and prepare the run folder (``claim``; with
    ``create_folder`` off the caller claims it once it holds the folder), before any work.

    Raises:
        UsageError, ScenarioError: bad input (nothing is written).
    """
    r = request
    scenario = load_scenario(r.scenario).with_gap(r.gap).with_sim(r.sim).with_flags(r.flags)
    check_gap(scenario, r.source_gap, "--source-gap")
    path = r.base_checkpoint
    if r.base == BaseKind.SCRATCH and path is not None:
        raise UsageError("--base scratch takes no --base-checkpoint")
    if path is None and r.base != BaseKind.SCRATCH:
        if (why := unshipped_base(r.base, r.source_gap, scenario)) is not None:
            raise UsageError(why)
        path = shipped_checkpoint(r.base, r.source_gap, scenario)
    if path is not None and not r.resume:
        check_spaces(path, *BatchedVecEnv.spaces_of(scenario))
    if r.video:
        writable_dir(r.video_dir, "--video-dir")
    tensorboard = tensorboard_dir(r.tensorboard)
    steps = r.steps or scenario.adapt.steps
    reference = None
    if r.scratch_reference is not None:
        reference = scratch_reference(r.scratch_reference, r.seed, scenario.rule.gap_px, steps)
    out = RunDir(r.out or Path("runs") / f"adapt-{r.base}-gap{r.gap:g}-seed{r.seed}")
    if r.resume and not out.finished:  # a finished run is refused by prepare
        state, folder = snapshots.current(out)
        snapshots.verify(state, folder)
        check_resume(state, path, scenario, r.regime)
    run = AdaptRun(
        base=r.base,
        base_path=path,
        scenario=scenario,
        regime=r.regime or scenario.adapt.regime,
        steps=steps,
        seed=r.seed,
        out=out,
        resume=r.resume,
        progress=not r.no_progress,
        command=command,
        videos=r.video,
        video_dir=r.video_dir,
        hud=not r.no_hud,
        tensorboard=tensorboard,
        scratch_reference=reference,
        source_gap_px=float(r.source_gap),
    )
    if create_folder:
        claim(run, r.force)
    return run


def claim(run: AdaptRun, force: bool) -> None:
    """Create the run folder, refusing a finished run unless ``force``; call it while holding
    the folder (``locks.folder_lock``), so that a second command cannot pass it meanwhile.

    Raises:
        UsageError: the folder holds a finished run and ``force`` is off, or cannot be written.
    """
    run.out.prepare(force=force)


def base_sha256(path: Path | None) -> str | None:
    """The base's identity in a record: the sha256 of its weights (None: scratch)."""
    return None if path is None else checkpoint_weights_sha256(path)


def resume_key(run: AdaptRun) -> dict[str, object]:
    """What a snapshot records so that a resume can be checked against it: the base's sha256
    and the target rule (its regime and budget are in the state already)."""
    return {"base_sha256": base_sha256(run.base_path), "gap_px": run.scenario.rule.gap_px}


def check_resume(state: dict, base_path: Path | None, scenario: Scenario, regime: str | None):
    """Refuse a ``--resume`` whose base, target rule or regime differs from the snapshot's
    (a snapshot written before these were recorded is resumed as it says).

    Raises:
        UsageError: a changed base checkpoint (by sha256), ``--gap`` or ``--regime``.
    """
    if "base_sha256" in state and state["base_sha256"] != base_sha256(base_path):
        raise UsageError(
            "--resume: the base checkpoint is not the one this run started from (sha256 differs)"
        )
    if "gap_px" in state and float(state["gap_px"]) != scenario.rule.gap_px:
        raise UsageError(
            f"--resume: this run adapts to gap {float(state['gap_px']):g} px, "
            f"not {scenario.rule.gap_px:g}; drop --gap or start a new --out"
        )
    if regime is not None and regime != state.get("regime", regime):
        raise UsageError(
            f"--resume: this run retrains with regime {state['regime']}, not {regime}; "
            "drop --regime or start a new --out"
        )


def scratch_reference(path: Path, seed: int, gap_px: float, steps: int) -> RunSummary:
    """The record of a finished scratch run with this seed, target and budget (for
    ``transfer_ratio``).

    Raises:
        UsageError: no such run, or one of another base, seed, target or budget.
    """
    try:
        summary = RunSummary.load(Path(path) / "summary.json")
    except (OSError, ValueError, KeyError, TypeError):
        raise UsageError(f"--scratch-reference {path}: no finished adaptation run there") from None
    found = (summary.base, summary.seed, summary.gap_px, summary.env_steps)
    if found[:3] != (BaseKind.SCRATCH, seed, gap_px) or found[3] < steps:
        raise UsageError(
            f"--scratch-reference {path} is base {found[0]}, seed {found[1]}, gap {found[2]:g}, "
            f"{found[3]} steps; need scratch, seed {seed}, gap {gap_px:g}, {steps} steps"
        )
    return summary


def retrain_overrides(scenario: Scenario) -> dict[str, object]:
    """Settings every base is retrained with (applied at load time, before set-up)."""
    kwargs = dqn_kwargs(scenario.dqn, n_envs(scenario))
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
    if base == BaseKind.SCRATCH:
        model = new_dqn(env, scenario, seed, "adapt", **overrides)
    else:
        model = load_dqn(path, env, cls=RegimeDQN, **overrides)
        model.loss, model.fused_adam = scenario.dqn.loss, scenario.dqn.fused_adam
        model.double = scenario.dqn.double
        seed_run(model, seed, "adapt")
    return model


class _SnapshotAfterEvaluation(BaseCallback):
    """Takes a snapshot at the first rollout start after each new evaluation point."""

    def __init__(self, curve: CurveCallback, run: AdaptRun, wall_before: float):
        super().__init__()
        self.curve, self.run, self.wall_before = curve, run, wall_before
        self.saved = len(curve.points)
        self.start = time.perf_counter()
        self.key = resume_key(run)  # the base's weights hashed once, not at every snapshot

    def _on_rollout_start(self) -> None:
        if len(self.curve.points) > self.saved:
            state = {
                "steps": self.run.steps,
                "regime": self.run.regime,
                "wall_s": self.wall_before + time.perf_counter() - self.start,
                **self.key,
            }
            snapshots.save_snapshot(self.model, self.run.out, state, to_csv(self.curve.points))
            self.saved = len(self.curve.points)

    def _on_step(self) -> bool:
        return True


def run_adaptation(run: AdaptRun, callbacks: list[BaseCallback] | None = None) -> RunSummary:
    """Retrain ``run.base`` on ``run.scenario``'s rule; write the run folder; return the summary.

    Args:
        run: the resolved run.
        callbacks: extra SB3 callbacks (after the evaluation and snapshot ones), e.g. a test's.
    """
    scenario, out = run.scenario, run.out
    gap = scenario.rule.gap_px
    wall_before, points = 0.0, []
    if run.resume:  # the snapshot brings its own training env, mid-episode
        model, state, curve_csv, rng = snapshots.load_snapshot(
            out, scenario, RegimeDQN, **retrain_overrides(scenario)
        )
        model.loss, model.fused_adam = scenario.dqn.loss, scenario.dqn.fused_adam
        model.double = scenario.dqn.double
        points = from_csv(curve_csv)
        wall_before = float(state["wall_s"])
        regime, steps = state["regime"], int(state["steps"])
    else:
        model = load_base(run.base, run.base_path, make_vec_env(scenario), scenario, run.seed)
        regime, steps = run.regime, run.steps
    model.set_regime(regime, gap, scenario)
    model.tensorboard_log = None if run.tensorboard is None else str(run.tensorboard)
    if run.resume:
        snapshots.restore_rng(model, rng)
    out.write_json("scenario.json", as_dict(scenario))
    out.write("command.txt", run.command + "\n")

    curve = curve_callback(scenario, scenario.adapt.eval_every_steps, points, wall_before)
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
    return finish_adaptation(run, model, curve.points, regime, wall)


def finish_adaptation(
    run: AdaptRun,
    model: RegimeDQN,
    points: list,
    regime: str,
    wall: float,
    ensemble: dict[str, object] | None = None,
) -> RunSummary:
    """Everything after learning, for a single run or one ensemble member: the model, its
    curve and figure, the videos, the transfer metrics and the record (with ``ensemble``,
    the member's place in its ensemble); clears the snapshot. Returns the record."""
    scenario, out = run.scenario, run.out
    gap = scenario.rule.gap_px
    save_model(model, out.file("model.zip"))
    out.write("curve.csv", to_csv(points))
    videos = []
    if run.videos:
        model_path = str(out.file("model.zip"))
        videos = record(scenario, model_path, gap, run.videos, 0, run.video_dir, run.hud)
    transfer, final = _transfer(run, model, points)
    summary = RunSummary(
        command=run.command,
        settings=as_dict(scenario),
        versions=versions(),
        **provenance(),
        base=run.base,
        base_checkpoint=relative_path(run.base_path),
        base_sha256=base_sha256(run.base_path),
        gap_px=gap,
        regime=regime,
        seed=run.seed,
        env_steps=model.num_timesteps,
        episodes=points[-1].episodes,
        wall_s=wall,
        steps_per_s=model.num_timesteps / wall if wall > 0 else None,
        resumed=run.resume,
        curve=summarise(points, scenario.evaluation.target_accuracy),
        final_evaluation=final,
        transfer=transfer,
        videos=videos,
        ensemble=ensemble,
    )
    out.write("summary.json", summary.to_json())
    snapshots.clear(out)
    return summary


def _transfer(run: AdaptRun, model: RegimeDQN, points: list) -> tuple[TransferMetrics, dict]:
    """The transfer metrics (``run.transfer``), computed after training so that nothing
    here draws from the run's generators before it ends (an exact resume stays exact)."""
    scenario = run.scenario
    ev = scenario.evaluation
    final = final_evaluation(model, scenario)
    source = scenario.with_gap(run.source_gap_px)
    after = final_evaluation(model, source)["accuracy"]
    if run.base == BaseKind.SCRATCH:
        scratch_initial, before = points[0].accuracy, None
    else:
        fresh = new_dqn(make_vec_env(scenario), scenario, run.seed, "adapt")
        seeds = eval_seeds(ev.seed_offset, ev.curve_block, ev.curve_episodes)
        scratch_initial = model_evaluator(scenario, seeds)(fresh).accuracy
        base = load_dqn(run.base_path, make_vec_env(scenario), cls=RegimeDQN)
        before = final_evaluation(base, source)["accuracy"]
    metrics = transfer_metrics(
        points=points,
        curve_episodes=ev.curve_episodes,
        bound=ev.settle_lower_bound,
        final=final,
        scratch_initial_accuracy=scratch_initial,
        scratch=run.scratch_reference,
        base_steps=base_env_steps(run.base_path),
        safety=model.training_outcomes or {},
        source={"gap_px": run.source_gap_px, "before": before, "after": after},
    )
    if run.base == BaseKind.SCRATCH:
        metrics = replace(metrics, scratch_auc=metrics.auc, transfer_ratio=1.0)
    return metrics, final
