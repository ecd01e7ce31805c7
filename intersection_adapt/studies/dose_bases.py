"""The crossing dose-response study's bases, ground truth and Q errors (``--design dose``).

Every base is an SB3 DQN checkpoint in ``bases/LABEL/model.zip`` with a ``summary.json`` beside
it (its kind, seed, env steps or labelled states, and its greedy accuracy on the source rule):

- ``dqn-budget/seedS/stepsK``: a snapshot after ``K`` env steps of one DQN run (the scenario's
  ``[train]`` regime and exploration schedule for the ladder's largest budget);
- ``dqn-regime/REGIME/seedS``: a DQN run of ``regime_steps`` under another behaviour regime;
- ``bc-q/seedS/nN``: a fresh network regressed (MSE, both actions) onto Monte-Carlo Q-values of
  the source expert at the first ``N`` of a seed's labelled states (half from expert
  episodes, half from episodes where a random action replaces the expert's with probability
  ``bc.perturb_prob``), ``bcq_epochs`` passes: a network that never did RL.

The ground truth (``studies/ground_truth.py``) is built after the bases exist, since some of
its states come from the bases' own episodes.
"""

from __future__ import annotations

import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from intersection_adapt.agents.bc import fit
from intersection_adapt.agents.checkpoints import load_dqn
from intersection_adapt.agents.dqn import new_dqn
from intersection_adapt.atomic import atomic_path
from intersection_adapt.config import Scenario, as_dict
from intersection_adapt.provenance import run_record
from intersection_adapt.records.curves import to_csv
from intersection_adapt.run.folder import RunDir, save_model
from intersection_adapt.run.train import final_evaluation, run_dqn
from intersection_adapt.run.vecenv import make_vec_env
from intersection_adapt.seeds import eval_seeds, stream_seed, stream_seeds
from intersection_adapt.studies import ground_truth as gt
from intersection_adapt.world.batched import BatchedCrossing

#: Monte-Carlo run seeds (stream ``monte_carlo``): the ground truth's rule j uses GT_SEED + j;
#: a bc-q seed s labels its states with BCQ_SEED + s.
GT_SEED, BCQ_SEED = 100, 200
POLICY_SOURCES = ("expert", "target-expert", "random")  # ground-truth sources besides bases


def budget_label(seed: int, steps: int) -> str:
    return f"dqn-budget/seed{seed}/steps{steps}"


def regime_label(regime: str, seed: int) -> str:
    return f"dqn-regime/{regime}/seed{seed}"


def bcq_label(seed: int, states: int) -> str:
    return f"bc-q/seed{seed}/n{states}"


def base_labels(scenario: Scenario) -> list[str]:
    """Every base of the study, by kind."""
    cfg = scenario.dose_study
    return (
        [budget_label(s, k) for s in cfg.ladder_seeds for k in cfg.ladder_steps]
        + [regime_label(r, s) for r in cfg.regimes for s in cfg.regime_seeds]
        + [bcq_label(s, n) for s in cfg.bcq_seeds for n in cfg.bcq_states]
    )


def kind_of(label: str) -> str:
    return label.split("/", 1)[0]


class _Rungs(BaseCallback):
    """Saves the model at the first step at or after each budget in ``marks``."""

    def __init__(self, marks: tuple[int, ...], path_of):
        super().__init__()
        self.marks, self.path_of, self.saved = list(marks), path_of, []

    def _on_step(self) -> bool:
        while self.marks and self.num_timesteps >= self.marks[0]:
            mark = self.marks.pop(0)
            save_model(self.model, self.path_of(mark))
            self.saved.append((mark, int(self.num_timesteps)))
        return True


def _write_base(
    folder: Path, scenario: Scenario, command: str, kind: str, seed: int, steps: int, **extra
) -> None:
    """A base's ``summary.json`` beside its ``model.zip``: its kind, seed, env steps (a DQN's)
    or labelled states (a bc-q's, as ``labelled_states``), its greedy accuracy on the source
    rule and ``extra``."""

    model = load_dqn(folder / "model.zip")
    key = "labelled_states" if kind == "bc-q" else "env_steps"
    record = run_record(
        command,
        {"dose_study": asdict(scenario.dose_study)},
        kind=kind,
        seed=seed,
        **{key: steps},
        final_evaluation=final_evaluation(model, scenario),
        **extra,
    )
    RunDir(folder).write("summary.json", record)


def train_ladder(scenario: Scenario, seed: int, root: Path, command: str) -> dict:
    """One DQN run of the ladder's largest budget, snapshotted at every budget."""
    cfg = scenario.dose_study
    run = RunDir(root / f"dqn-budget/seed{seed}")
    run.prepare(force=True)

    def path_of(mark: int) -> Path:
        folder = root / budget_label(seed, mark)
        folder.mkdir(parents=True, exist_ok=True)
        return folder / "model.zip"

    rungs = _Rungs(cfg.ladder_steps, path_of)
    start = time.perf_counter()
    _, points, _ = run_dqn(scenario, seed, max(cfg.ladder_steps), False, [rungs])
    wall = time.perf_counter() - start
    for mark, steps in rungs.saved:
        folder = root / budget_label(seed, mark)
        extra = {"regime": scenario.train.regime, "ladder_run_steps": max(cfg.ladder_steps)}
        _write_base(folder, scenario, command, "dqn-budget", seed, steps, **extra)
    run.write("curve.csv", to_csv(points))
    summary = {"rungs": rungs.saved, "wall_s": wall}
    run.write("summary.json", run_record(command, as_dict(scenario), **summary))
    return summary


def train_regime(scenario: Scenario, regime: str, seed: int, root: Path, command: str) -> dict:
    """A DQN base of ``regime_steps`` under ``regime``."""
    cfg = scenario.dose_study
    folder = root / regime_label(regime, seed)
    RunDir(folder).prepare(force=True)
    scenario = replace(scenario, train=replace(scenario.train, regime=regime))
    start = time.perf_counter()
    model, points, _ = run_dqn(scenario, seed, cfg.regime_steps, False)
    wall = time.perf_counter() - start
    save_model(model, folder / "model.zip")
    RunDir(folder).write("curve.csv", to_csv(points))
    steps = int(model.num_timesteps)
    _write_base(folder, scenario, command, "dqn-regime", seed, steps, regime=regime, wall_s=wall)
    return {"env_steps": steps, "wall_s": wall}


def label_states(scenario: Scenario, seed: int) -> tuple[BatchedCrossing, np.ndarray]:
    """A bc-q seed's labelled states (``max(bcq_states)``, half expert, half perturbed, then
    shuffled so that every prefix mixes both) and their source names."""
    cfg, gap = scenario.dose_study, scenario.rule.gap_px
    n = max(cfg.bcq_states)
    rng = np.random.default_rng(stream_seed("bc_rollout", seed))
    episodes = stream_seeds("bc_rollout", seed, 4 * n)
    expert = gt.sample_states(
        scenario, gt.expert_policy(gap), episodes[::2], n // 2, cfg.gt_keep_prob, rng
    )
    perturbed = gt.perturbed_expert(gap, scenario.bc.perturb_prob, rng)
    noisy = gt.sample_states(scenario, perturbed, episodes[1::2], n - n // 2, cfg.gt_keep_prob, rng)
    order = rng.permutation(n)
    source = np.array(["expert"] * expert.n + ["perturbed"] * noisy.n)[order]
    return BatchedCrossing.concat([expert, noisy]).take(order), source


def train_bcq(scenario: Scenario, seed: int, root: Path, command: str) -> dict:
    """A bc-q seed: label its states with Monte-Carlo Q of the source expert, then regress a
    fresh network onto the first ``N`` labels for every ``N`` of ``bcq_states``."""
    import torch as th

    cfg, gap = scenario.dose_study, scenario.rule.gap_px
    run = RunDir(root / f"bc-q/seed{seed}")
    run.prepare(force=True)
    start = time.perf_counter()
    states, source = label_states(scenario, seed)
    est = gt.estimate(
        states,
        gap,
        scenario.dqn.gamma,
        gt.rollout_seeds(BCQ_SEED + seed),
        cfg.bcq_rollouts,
        cfg.bcq_rollouts,
        1.0,
    )
    obs, labels = states.observe(), est.q.astype(np.float32)
    label_s = time.perf_counter() - start
    fits = []
    for n in cfg.bcq_states:
        model = new_dqn(make_vec_env(scenario), scenario, seed, stream="bc_rollout")
        th.manual_seed(seed)
        rng = np.random.default_rng(seed)
        optimizer = th.optim.Adam(model.q_net.parameters(), lr=scenario.bc.learning_rate)
        batch = scenario.bc.batch_size
        loss = fit(model.q_net, optimizer, obs[:n], labels[:n], "q", batch, rng, cfg.bcq_epochs)
        model.q_net_target.load_state_dict(model.q_net.state_dict())
        model.regime = "bc-q"
        folder = root / bcq_label(seed, n)
        RunDir(folder).prepare(force=True)
        save_model(model, folder / "model.zip")
        extra = {"fit_loss": loss, "epochs": cfg.bcq_epochs, "label_rollouts": cfg.bcq_rollouts}
        _write_base(folder, scenario, command, "bc-q", seed, n, **extra)
        fits.append({"states": n, "loss": loss})
    summary = {
        "labelled_states": int(states.n),
        "states_per_source": {s: int((source == s).sum()) for s in ("expert", "perturbed")},
        "label_rollouts": cfg.bcq_rollouts,
        "label_mean_se": float(est.se.mean()),
        "label_wall_s": label_s,
        "fits": fits,
        "wall_s": time.perf_counter() - start,
    }
    run.write("summary.json", run_record(command, as_dict(scenario), **summary))
    return summary


def source_policy(name: str, scenario: Scenario, root: Path, rng: np.random.Generator):
    """The policy of a ground-truth source: ``expert``, ``target-expert``, ``random`` or a
    base's label (its greedy policy)."""

    if name == "expert":
        return gt.expert_policy(scenario.rule.gap_px)
    if name == "target-expert":
        return gt.expert_policy(scenario.dose_study.target_px)
    if name == "random":
        return gt.random_policy(rng)
    return gt.model_policy(load_dqn(root / name / "model.zip"))


def build_ground_truth(scenario: Scenario, root: Path, out: RunDir, command: str) -> dict:
    """States from every source, both rules' Monte-Carlo Q with standard errors; writes
    ``ground_truth.npz`` and the record ``summary.json`` into ``out``."""
    cfg, ev = scenario.dose_study, scenario.evaluation
    start = time.perf_counter()
    parts, names = [], []
    for j, name in enumerate(cfg.gt_sources):
        rng = np.random.default_rng(stream_seed("monte_carlo", GT_SEED - 1, j))
        seeds = eval_seeds(ev.seed_offset, cfg.gt_block, 10_000)[j :: len(cfg.gt_sources)]
        policy = source_policy(name, scenario, root, rng)
        part = gt.sample_states(
            scenario, policy, seeds, cfg.gt_states_per_source, cfg.gt_keep_prob, rng
        )
        parts.append(part)
        names += [name] * part.n
    states = BatchedCrossing.concat(parts)
    rules = (scenario.rule.gap_px, cfg.target_px)
    gamma = scenario.dqn.gamma
    budget = (cfg.gt_rollouts, cfg.gt_max_rollouts, cfg.gt_se_share)
    estimates = [
        gt.estimate(states, gap, gamma, gt.rollout_seeds(GT_SEED + j), *budget)
        for j, gap in enumerate(rules)
    ]
    table = gt.GroundTruth(
        obs=states.observe(),
        source=np.array(names),
        rules_px=np.array(rules),
        q=np.stack([e.q for e in estimates]),
        se=np.stack([e.se for e in estimates]),
        rollouts=np.stack([e.rollouts for e in estimates]),
        expert_action=np.stack([states.expert_actions(gap) for gap in rules]),
        spread=np.array([e.spread for e in estimates]),
    )
    with atomic_path(out.file("ground_truth.npz")) as tmp:
        table.save(tmp)
    determinism = {f"{g:g}": gt.determinism_check(states, g, gamma, 100) for g in rules}
    summary = {
        **table.describe(cfg.gt_se_share),
        "se_share_bar": cfg.gt_se_share,
        "futures": "re-seeded traffic per roll-out (stream monte_carlo)",
        "determinism_given_generator": determinism,
        "value": "discounted scaled return of the action, then the rule's expert",
        "gamma": gamma,
        "reward_scale": scenario.rewards.scale,
        "wall_s": time.perf_counter() - start,
    }
    out.write("summary.json", run_record(command, {"dose_study": asdict(cfg)}, **summary))
    return summary


def measure_q_errors(scenario: Scenario, root: Path, table_path: Path) -> list[dict]:
    """Every base's ``ground_truth.q_errors``, with its kind and label."""

    table = gt.GroundTruth.load(table_path)
    rows = []
    for label in base_labels(scenario):
        errors = gt.q_errors(load_dqn(root / label / "model.zip"), table)
        rows.append({"base": label, "kind": kind_of(label), **errors})
    return rows
