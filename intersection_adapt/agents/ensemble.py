"""K DQN members trained at once: stacked weights, batched matrix products, one simulator.

An ``EnsembleDQN`` takes K ``RegimeDQN`` models of one configuration (the same scenario and
hyperparameters; different seeds, or different bases of the same architecture) and runs SB3's
DQN loop for all of them in lockstep:

- every member's ``n_envs`` scenes live in one ``BatchedCrossing`` of ``K * n_envs`` scenes,
  member ``k`` owning rows ``k * n_envs ... (k + 1) * n_envs - 1``, seeded from the member's
  own run seed exactly as ``BatchedVecEnv.seed`` seeds its scenes;
- per VecEnv step, in SB3's order (``OffPolicyAlgorithm.collect_rollouts``, ``DQN._on_step``):
  act, step, count ``n_envs`` transitions per member, call the callback, store, update the
  progress and the exploration rate, copy the target network every
  ``max(target_update_interval // n_envs, 1)`` steps, then ``gradient_steps`` updates once
  more than ``learning_starts`` transitions were collected;
- each member keeps its own replay buffer (uniform over its own transitions), its own
  regime cycle and episode counts, and its own generators for exploration, random actions and
  replay sampling (``member_rngs``: seeded by the member's stream and run seed, so a member's
  draws do not depend on which ensemble it runs in);
- one update (``update``) is SB3's ``DQN.train`` step for every member, in one compiled call
  that runs member after member (``agents/kernel.py``): the target network's max, the 1-step
  (or n-step) target, gather, Huber (or MSE) loss averaged per member, backward, the
  gradient-norm clip of each member over its own parameters only, and Adam on the member's
  own moments (the stacked ``torch.optim.Adam`` holds them and its settings).

``sync`` writes the stacked state back into the K models (weights, target, Adam moments,
counters, outcome tallies), so that each member saves as an ordinary SB3 DQN zip and is
evaluated by the same code as a single run. What differs from K separate ``RegimeDQN.learn``
calls is only where random numbers come from (SB3 draws exploration from numpy's global
generator and samples its buffer with ``np.random.randint``); the update itself is the same,
which ``tests/agents/test_ensemble.py`` checks to 1e-5.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch as th

from intersection_adapt.agents.dqn import END_OUTCOMES, RegimeDQN
from intersection_adapt.agents.kernel import MemberUpdate
from intersection_adapt.agents.replay import Batch, StackedReplay
from intersection_adapt.agents.stacked import StackedQ
from intersection_adapt.config import Scenario
from intersection_adapt.seeds import STREAMS, stream_seed
from intersection_adapt.vocab import Behaviour, Loss, parse_regime
from intersection_adapt.world.batched import OUTCOMES, BatchedCrossing

SHARED = (
    "n_envs",
    "batch_size",
    "gamma",
    "gradient_steps",
    "train_freq",
    "learning_starts",
    "target_update_interval",
    "max_grad_norm",
    "buffer_size",
    "loss",
    "double",
    "tau",
)


EXPLORE, REPLAY = 1, 2  # the two generators of a member (``member_rngs``)


ADAM_STEP_TOLERANCE = 1e-6  # members' bias corrections may differ by this much (``_adam_of``)


BEHAVIOURS = tuple(Behaviour)


class EnsembleMismatch(ValueError):
    """Models that cannot train as one ensemble (they differ in what members must share)."""


def member_rngs(stream: str, seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """A member's exploration generator (epsilon draws and random actions) and its replay
    sampling generator, from its stream and run seed (``intersection_adapt.seeds``)."""
    return tuple(np.random.default_rng([STREAMS[stream], seed, tag]) for tag in (EXPLORE, REPLAY))


def _adam_of(models: list[RegimeDQN], params: list[th.Tensor]) -> th.optim.Adam:
    """An Adam over the stacked ``params`` with the members' settings and moments (a loaded
    base brings its own). One step count serves the stack: members whose counts differ are
    accepted only while Adam's bias corrections ``1 - beta**t`` agree within
    ``ADAM_STEP_TOLERANCE`` (bases trained 14,750 updates and more all do), and take the
    first member's."""
    groups = [m.policy.optimizer.param_groups[0] for m in models]
    g = groups[0]
    for key in ("lr", "betas", "eps", "weight_decay", "amsgrad"):
        if len({repr(group[key]) for group in groups}) != 1:
            raise EnsembleMismatch(f"members' optimisers differ in {key}")
    adam = th.optim.Adam(
        params,
        lr=g["lr"],
        betas=g["betas"],
        eps=g["eps"],
        weight_decay=g["weight_decay"],
        amsgrad=g["amsgrad"],
        fused=True,
    )
    states = [[m.policy.optimizer.state.get(p) for p in _linear_params(m)] for m in models]
    if all(not any(s) for s in states):
        return adam
    if any(not all(s) for s in states):
        raise EnsembleMismatch("members must all have Adam state or none")
    steps = sorted({float(s[0]["step"]) for s in states})
    betas = g["betas"]
    spread = max(abs(b ** steps[0] - b ** steps[-1]) for b in betas)
    if spread > ADAM_STEP_TOLERANCE:
        raise EnsembleMismatch(
            f"members have taken different numbers of Adam steps ({steps[0]:.0f} to "
            f"{steps[-1]:.0f}): their bias corrections differ by {spread:.1e}"
        )
    step = float(states[0][0]["step"])
    for i, p in enumerate(params):  # stacked order: w0, b0, w1, b1, ... (SB3's order)
        is_bias = i % 2
        adam.state[p] = {
            "step": th.tensor(step),
            "exp_avg": _stack_state(states, i, "exp_avg", is_bias),
            "exp_avg_sq": _stack_state(states, i, "exp_avg_sq", is_bias),
        }
    return adam


def _stack_state(states, j: int, key: str, is_bias: int) -> th.Tensor:
    parts = [s[j][key] for s in states]
    return th.stack([p[:, None] for p in parts]) if is_bias else th.stack(parts)


def _linear_params(model: RegimeDQN) -> list[th.Tensor]:
    """The Q-network's parameters in the stacked order (weight, bias per layer)."""
    return [p for m in StackedQ.linears(model.q_net) for p in (m.weight, m.bias)]


class EnsembleDQN:
    """K ``RegimeDQN`` members of one configuration, trained together.

    Raises:
        EnsembleMismatch: the models differ in what members share (``SHARED``, Adam's step).

    Args:
        models: the members, each set up as for a single run (``new_dqn`` or ``load_base``
            and ``set_regime``); their envs only give the spaces and the scene count.
        scenario: the scenario all members train on.
        seeds: each member's run seed.
        stream: the seeds' stream (``dqn_train`` or ``adapt``).
    """

    def __init__(self, models: list[RegimeDQN], scenario: Scenario, seeds: list[int], stream: str):
        if not models or len(models) != len(seeds):
            raise EnsembleMismatch("an ensemble needs one seed per member and at least one member")
        for name in SHARED:
            values = {repr(getattr(m, name)) for m in models}
            if len(values) != 1:
                raise EnsembleMismatch(f"members differ in {name}: {sorted(values)}")
        self.models, self.scenario, self.seeds = models, scenario, list(seeds)
        first = models[0]
        self.k, self.n = len(models), first.n_envs
        dqn = scenario.dqn
        self.q = StackedQ.of([m.q_net for m in models], dqn.dueling)
        self.target = StackedQ.of([m.q_net_target for m in models], dqn.dueling)
        # the network evaluated and saved (``DQNConfig.evaluate_target``)
        self.evaluated = self.target if dqn.evaluate_target else self.q
        self.n_steps = dqn.n_steps
        self.margin_weight, self.margin = float(dqn.margin_weight), float(dqn.margin)
        if dqn.dueling and any(m.policy.optimizer.state for m in models):
            raise EnsembleMismatch("a dueling head trains from a fresh network (no Adam state)")
        self.adam = _adam_of(models, self.q.parameters())
        self.rngs = [member_rngs(stream, s) for s in seeds]
        self.sim = BatchedCrossing(scenario, self.k * self.n)
        for k, s in enumerate(seeds):
            for j in range(self.n):
                self.sim.reset_scene(k * self.n + j, stream_seed(stream, s) + j)
        self.obs = self.sim.observe()
        obs_size = self.obs.shape[1]
        self.replay = StackedReplay(self.k, max(first.buffer_size, self.n), obs_size)
        self.cycles = [[BEHAVIOURS.index(b) for b in parse_regime(m.regime)] for m in models]
        self.episodes = np.zeros((self.k, self.n), np.int64)
        self.outcomes = [
            {b: dict.fromkeys(END_OUTCOMES, 0) for b in dict.fromkeys(parse_regime(m.regime))}
            for m in models
        ]
        self.exploration_rate = np.array([m.exploration_rate for m in models])
        self.num_timesteps = 0
        self.total_steps = float("inf")  # the current learn() call's budget (none yet: progress 1)
        self.n_calls = 0
        self.n_updates = np.array([m._n_updates for m in models])
        self.huber = first.loss == Loss.HUBER  # else the mean squared error
        self.double, self.tau = bool(first.double), float(first.tau)
        self.kernel = MemberUpdate(self.q, self.target, self.adam)
        self.grad_norms = np.zeros(self.k)  # each member's before the last update's clip
        self.last_loss = float("nan")  # the members' mean loss over the last train() call

    # --- acting ---------------------------------------------------------------------------
    def behaviours(self) -> np.ndarray:
        """The behaviour index (into ``BEHAVIOURS``) of every scene's episode, ``(K, n)``."""
        out = np.empty((self.k, self.n), np.int64)
        for k, cycle in enumerate(self.cycles):
            out[k] = np.asarray(cycle)[self.episodes[k] % len(cycle)]
        return out

    def greedy(self, obs: np.ndarray) -> np.ndarray:
        """Each member's greedy actions on its own observations ``(K, m, D)`` -> ``(K, m)``."""
        with th.no_grad():
            return self.q(th.from_numpy(obs)).argmax(dim=2).numpy()

    def act(self) -> np.ndarray:
        """Every scene's action, ``(K * n,)``: the member's epsilon-greedy policy, a uniform
        action or the expert's, per its episode's behaviour."""
        kinds = self.behaviours()
        actions = np.zeros((self.k, self.n), np.int64)
        policy = kinds == BEHAVIOURS.index(Behaviour.POLICY)
        if policy.any():
            greedy = self.greedy(self.obs.reshape(self.k, self.n, -1))
            for k, (explore, _) in enumerate(self.rngs):
                if not policy[k].any():
                    continue
                draw = explore.random(self.n) < self.exploration_rate[k]
                uniform = explore.integers(0, 2, self.n)
                actions[k] = np.where(draw, uniform, greedy[k])
        random = kinds == BEHAVIOURS.index(Behaviour.RANDOM)
        for k in np.flatnonzero(random.any(axis=1)):
            actions[k, random[k]] = self.rngs[k][0].integers(0, 2, int(random[k].sum()))
        expert = kinds == BEHAVIOURS.index(Behaviour.EXPERT)
        if expert.any():
            gap = self.models[0].expert_gap_px
            actions[expert] = self.sim.expert_actions(gap).reshape(self.k, self.n)[expert]
        return actions.reshape(-1)

    # --- learning ---------------------------------------------------------------------------
    def update(self, batch: Batch) -> th.Tensor:
        """One gradient step of every member on its own batch; returns the members' mean loss.

        SB3's ``DQN.train`` step per member, compiled (``agents/kernel.py``): the target, the
        loss (each member's mean over its batch, plus DQfD's margin on demonstrations), the
        backward pass, the clip of the member's own gradient norm and Adam, member by member."""
        b = batch.obs.shape[1]
        first = self.models[0]
        losses, self.grad_norms = self.kernel(
            batch,
            first.gamma,
            self.huber,
            self.double,
            self.margin,
            self.margin_weight,
            float(first.max_grad_norm),
        )
        return th.tensor(losses.sum() / (b * self.k))

    def train(self, gradient_steps: int) -> None:
        """``gradient_steps`` updates of every member, each on a fresh sample of its buffer."""
        progress = 1.0 - self.num_timesteps / self.total_steps
        for group in self.adam.param_groups:
            group["lr"] = self.models[0].lr_schedule(progress)
        losses = []
        replay_rngs = [r for _, r in self.rngs]
        batch_size = self.models[0].batch_size
        gamma = self.models[0].gamma
        for _ in range(gradient_steps):
            batch = self.replay.sample(batch_size, replay_rngs, self.n_steps, gamma)
            losses.append(self.update(batch))
        self.n_updates += gradient_steps
        if losses:
            self.last_loss = float(th.stack(losses).mean())

    def learn(
        self, total_steps: int, callback: Callable[[EnsembleDQN], bool] | None = None
    ) -> None:
        """Collect ``total_steps`` transitions per member (in VecEnv steps of ``n``), training
        as SB3's DQN does. ``callback(self)`` runs after each VecEnv step, before the
        transitions are stored (SB3's ``on_step``); returning False stops."""
        first = self.models[0]
        self.total_steps = float(total_steps)
        every = max(first.target_update_interval // self.n, 1)
        scale = self.scenario.rewards.scale
        k, n = self.k, self.n
        expert = BEHAVIOURS.index(Behaviour.EXPERT)
        while self.num_timesteps < total_steps:
            # which scenes an expert episode collects (K, n), read only by the margin loss
            demo = (self.behaviours() == expert).astype(np.float32) if self.margin_weight else None
            actions = self.act()
            out = self.sim.step(actions)
            self.num_timesteps += n
            if callback is not None and callback(self) is False:
                break
            dones = out["terminated"]
            rewards = (out["reward"] * scale).astype(np.float32)
            self.replay.add(
                self.obs.reshape(k, n, -1),
                out["obs"].reshape(k, n, -1),
                actions.reshape(k, n),
                rewards.reshape(k, n),
                dones.reshape(k, n).astype(np.float32),
                demo,
            )
            if dones.any():
                self._episodes_ended(np.flatnonzero(dones), out["outcome"])
                self.obs = self.sim.observe()
            else:
                self.obs = out["obs"]
            self.n_calls += 1
            if self.n_calls % every == 0:
                self.target.copy_from(self.q, self.tau)
            progress = 1.0 - self.num_timesteps / self.total_steps
            self.exploration_rate[:] = [m.exploration_schedule(progress) for m in self.models]
            if self.num_timesteps > first.learning_starts:
                self.train(first.gradient_steps)

    def _episodes_ended(self, rows: np.ndarray, outcome: np.ndarray) -> None:
        kinds = self.behaviours().reshape(-1)
        for i in rows:
            k = int(i) // self.n
            tally = self.outcomes[k][BEHAVIOURS[kinds[i]].value]
            name = OUTCOMES[outcome[i]]
            tally[name] = tally.get(name, 0) + 1
            self.sim.reset_scene(int(i))
        np.add.at(self.episodes.reshape(-1), rows, 1)

    # --- members as SB3 models ---------------------------------------------------------------
    def sync(self) -> list[RegimeDQN]:
        """Write the stacked state into the K models and return them: weights, target, Adam
        moments and step, ``num_timesteps``, ``_n_updates``, the exploration rate, the episode
        counts and the training outcomes. Each then saves as an ordinary SB3 checkpoint."""
        stacked_params = self.q.parameters()
        plain = len(stacked_params) - (4 if self.q.head is not None else 0)
        for k, m in enumerate(self.models):
            self.evaluated.write(k, m.q_net)
            self.target.write(k, m.q_net_target)
            opt = m.policy.optimizer
            for j, p in enumerate(_linear_params(m)):
                state = self.adam.state.get(stacked_params[min(j, plain - 1)])
                if not state:
                    continue
                if j >= plain:  # a folded dueling head has no moments of its own: zeros
                    zeros = th.zeros_like(p)
                    step = state["step"].clone()
                    opt.state[p] = {"step": step, "exp_avg": zeros, "exp_avg_sq": zeros.clone()}
                    continue
                is_bias = j % 2
                avg, sq = state["exp_avg"][k], state["exp_avg_sq"][k]
                opt.state[p] = {
                    "step": state["step"].clone(),
                    "exp_avg": (avg[:, 0] if is_bias else avg).clone(),
                    "exp_avg_sq": (sq[:, 0] if is_bias else sq).clone(),
                }
            m.num_timesteps = self.num_timesteps
            m._n_updates = int(self.n_updates[k])
            m.exploration_rate = float(self.exploration_rate[k])
            m.episodes_started = self.episodes[k].copy()
            m.training_outcomes = {b: dict(c) for b, c in self.outcomes[k].items()}
        return self.models
