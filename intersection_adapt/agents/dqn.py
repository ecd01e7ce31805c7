"""The learner: stable-baselines3 DQN whose acting policy follows a behaviour regime.

``RegimeDQN`` changes two things in SB3's DQN and nothing else: which policy acts while
transitions are collected (per episode, from the regime; the regime applies from the first step,
so there is no uniformly random warm-up; the expert decides from the simulator's true state via
``VecEnv.env_method("expert_action", G)``), and an optional MSE loss in place of SB3's Huber loss.
All transitions go to the replay buffer and learning is SB3's off-policy Q-learning (target
network, replay, gradient clipping).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3 import DQN

from intersection_adapt.config import DQNConfig, Scenario
from intersection_adapt.errors import UsageError
from intersection_adapt.seeds import stream_seed
from intersection_adapt.vocab import Behaviour, Loss, parse_regime

END_OUTCOMES = ("safe", "unsafe", "collision", "frozen")  # how a training episode can end


class RegimeDQN(DQN):
    """SB3 DQN with a per-episode behaviour regime.

    Extra attributes (saved in the checkpoint; set with ``set_regime``):
        regime: the regime name, e.g. ``"random+expert"``.
        expert_gap_px: the threshold of the expert that demonstrates.
        loss: ``Loss.HUBER`` or ``Loss.MSE``.
        training_outcomes: ``{behaviour: {outcome: episodes}}`` of the episodes ended since
            ``set_regime`` (the safety cost of learning).
    """

    regime: str = Behaviour.POLICY
    expert_gap_px: float = 80.0
    loss: str = Loss.HUBER
    double: bool = False  # double DQN's target (``DQNConfig.double``)
    fused_adam: bool = False
    episodes_started: np.ndarray | None = None
    training_outcomes: dict[str, dict[str, int]] | None = None

    def set_regime(self, regime: str, expert_gap_px: float, scenario: Scenario) -> None:
        """Choose the behaviour cycle and the expert for the next ``learn`` call."""
        self._behaviours = parse_regime(regime)
        self.regime = regime
        self.expert_gap_px = float(expert_gap_px)
        self._scenario = scenario
        self.episodes_started = np.zeros(self.n_envs, dtype=np.int64)
        self.training_outcomes = {
            b: dict.fromkeys(END_OUTCOMES, 0) for b in dict.fromkeys(self._behaviours)
        }

    def behaviour(self, env_index: int) -> str:
        """The behaviour collecting the current episode of environment ``env_index``."""
        cycle = self._behaviours
        return cycle[int(self.episodes_started[env_index]) % len(cycle)]

    def _sample_action(self, learning_starts, action_noise=None, n_envs: int = 1):
        obs = self._last_obs
        behaviours = [self.behaviour(i) for i in range(n_envs)]
        if n_envs == 1:  # SB3's epsilon-greedy: the single-env path draws exactly as before
            policy_actions, _ = self.predict(obs, deterministic=False)
        elif Behaviour.POLICY in behaviours:
            policy_actions = self._epsilon_greedy(obs)
        else:  # no scene is in a policy episode: no forward pass
            policy_actions = None
        expert = None
        if Behaviour.EXPERT in behaviours:  # the simulator's true state, for any threshold
            expert = self.env.env_method("expert_action", self.expert_gap_px)
        actions = np.empty(n_envs, dtype=np.int64)
        for i, b in enumerate(behaviours):
            if b == Behaviour.POLICY:
                actions[i] = policy_actions[i]
            elif b == Behaviour.RANDOM:
                actions[i] = self.action_space.sample()
            else:
                actions[i] = expert[i]
        return actions, actions

    def _epsilon_greedy(self, obs: np.ndarray) -> np.ndarray:
        """Greedy actions, each replaced with probability epsilon by a uniform one: per env (SB3's
        ``predict`` explores with all envs at once), ``(n_envs,)``."""
        with th.no_grad():  # the policy's greedy action (QNetwork._predict), without its wrapping
            q = self.q_net(th.as_tensor(obs, dtype=th.float32))
        actions = q.argmax(dim=1).numpy().astype(np.int64)
        for i in np.flatnonzero(np.random.rand(len(actions)) < self.exploration_rate):
            actions[i] = self.action_space.sample()
        return actions

    def _store_transition(self, replay_buffer, buffer_action, new_obs, reward, dones, infos):
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
        if self.training_outcomes is not None:
            for i in np.flatnonzero(dones):
                counts = self.training_outcomes[self.behaviour(int(i))]
                counts[infos[i]["outcome"]] = counts.get(infos[i]["outcome"], 0) + 1
        self.episodes_started += np.asarray(dones, dtype=np.int64)

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """SB3's ``DQN.train``, step for step (sample, target network's max, 1-step target,
        gather, loss, zero_grad, backward, clip, Adam step), with three differences in cost,
        not in the update: the loss is Huber (SB3's) or MSE (the paper's, ``loss = "mse"``);
        the clipped parameters are the Q-network's, listed once (SB3 walks the whole policy,
        whose target network has no gradients); the mean loss is read once per call, not
        once per step. With ``fused_adam`` Adam runs torch's fused CPU kernel (the same update
        in one pass; SB3's default on CPU is the per-tensor loop).
        """
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        optimizer = self.policy.optimizer
        for group in optimizer.param_groups:
            group["fused"] = bool(self.fused_adam) or None
            group["foreach"] = False if self.fused_adam else None
        params = [p for p in self.q_net.parameters() if p.requires_grad]
        loss_fn = F.smooth_l1_loss if self.loss == Loss.HUBER else F.mse_loss
        losses = []
        for _ in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            discounts = data.discounts if data.discounts is not None else self.gamma
            with th.no_grad():
                if self.double:  # the online network picks, the target network values
                    pick = self.q_net(data.next_observations).argmax(dim=1, keepdim=True)
                    next_q = self.q_net_target(data.next_observations).gather(1, pick)[:, 0]
                else:
                    next_q = self.q_net_target(data.next_observations).max(dim=1).values
                target = data.rewards + (1 - data.dones) * discounts * next_q.reshape(-1, 1)
            current = th.gather(self.q_net(data.observations), dim=1, index=data.actions.long())
            loss = loss_fn(current, target)
            losses.append(loss.detach())
            optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(params, self.max_grad_norm)
            optimizer.step()
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", float(th.stack(losses).mean()) if losses else float("nan"))

    def learn(self, *args: Any, **kwargs: Any) -> RegimeDQN:
        """SB3's ``learn``; refuses the settings only the ensemble path trains
        (``DQNConfig.ensemble_only``) rather than silently training without them."""
        scenario = getattr(self, "_scenario", None)
        missing = [] if scenario is None else scenario.dqn.ensemble_only()
        if missing:
            raise UsageError(
                f"[dqn] {', '.join(missing)} train on the ensemble path only "
                "(a study with --ensemble 2 or more), not SB3's own loop"
            )
        return super().learn(*args, **kwargs)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_scenario", "_behaviours"]


def dqn_kwargs(cfg: DQNConfig, n_envs: int = 1) -> dict[str, Any]:
    """SB3 ``DQN`` keyword arguments from the scenario's ``[dqn]`` table.

    With ``n_envs`` > 1, one VecEnv step collects ``n_envs`` transitions: ``train_freq`` becomes
    1 and ``gradient_steps`` ``n_envs * gradient_steps / train_freq``, the same gradient steps
    per transition (SB3 already counts ``learning_starts``, the exploration schedule and the
    target update in transitions).
    """
    train_freq, gradient_steps = cfg.train_freq, cfg.gradient_steps
    if n_envs > 1:
        train_freq, gradient_steps = 1, n_envs * cfg.gradient_steps // cfg.train_freq
    return {
        "learning_rate": cfg.learning_rate,
        "buffer_size": cfg.buffer_size,
        "learning_starts": cfg.learning_starts,
        "batch_size": cfg.batch_size,
        "gamma": cfg.gamma,
        "train_freq": train_freq,
        "gradient_steps": gradient_steps,
        "target_update_interval": cfg.target_update_interval,
        "exploration_fraction": cfg.exploration_fraction,
        "exploration_initial_eps": cfg.exploration_initial_eps,
        "exploration_final_eps": cfg.exploration_final_eps,
        "max_grad_norm": cfg.max_grad_norm,
        "tau": cfg.tau,
        "n_steps": cfg.n_steps,
        "policy_kwargs": {"net_arch": list(cfg.net_arch)},
    }


def seed_run(model: DQN, seed: int, stream: str) -> None:
    """Seed torch, numpy, the action space with ``seed``, and the training env's traffic with
    the first seed of ``stream`` (``intersection_adapt.seeds``: disjoint from evaluation)."""
    model.set_random_seed(seed)
    model.get_env().seed(stream_seed(stream, seed))


def new_dqn(env, scenario: Scenario, seed: int, stream: str, **overrides: Any) -> RegimeDQN:
    """A freshly initialised ``RegimeDQN`` on ``env`` with the scenario's hyperparameters; the
    env's episodes come from ``stream`` (see ``seed_run``)."""
    n_envs = getattr(env, "num_envs", 1)
    kwargs = dqn_kwargs(scenario.dqn, n_envs) | overrides
    model = RegimeDQN("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **kwargs)
    model.loss = scenario.dqn.loss
    model.fused_adam = scenario.dqn.fused_adam
    model.double = scenario.dqn.double
    seed_run(model, seed, stream)
    return model
