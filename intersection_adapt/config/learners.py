"""The learners' settings: evaluation, DQN, base training, behaviour cloning and adaptation,
each a frozen table of the scenario."""

from __future__ import annotations

from dataclasses import dataclass

from intersection_adapt.config.fields import (
    Checked,
    block_size,
    valid_offset,
    valid_regime,
    valid_seed,
)
from intersection_adapt.config.loader import (
    at_least,
    checked,
    fraction,
    positive,
)
from intersection_adapt.vocab import BCTarget, Loss


@dataclass(frozen=True)
class EvalConfig(Checked):
    """Evaluation episodes use seeds from ``seed_offset`` on: disjoint from training seeds.

    Test-while-train uses block ``curve_block`` (``curve_episodes`` fixed episodes); final
    figures use block 0 (the layout of every stream: ``intersection_adapt.seeds``).
    """

    seed_offset: int = checked(1_000_000, valid_offset)
    curve_block: int = checked(1, valid_seed)
    curve_episodes: int = checked(50, block_size)
    final_episodes: int = checked(500, block_size)
    # "steps to reach" and "settle at or above" this accuracy
    target_accuracy: float = checked(0.9, positive, fraction)
    # The transfer metrics' robust criterion: an evaluation counts as at the target accuracy
    # when its Wilson 95% lower bound is at least this (0.85 over 200 episodes: >= 90% safe).
    settle_lower_bound: float = checked(0.85, positive, fraction)


@dataclass(frozen=True)
class DQNConfig(Checked):
    """Stable-baselines3 DQN keyword arguments (the paper gives only the network)."""

    net_arch: tuple[int, ...] = (1024,)  # 16-1024-2, ReLU (SB3's default activation)
    learning_rate: float = checked(1e-4, positive)
    buffer_size: int = checked(100_000, positive)
    learning_starts: int = checked(1_000, at_least(0))  # transitions before the first step
    batch_size: int = checked(64, positive)
    gamma: float = checked(0.99, fraction)
    train_freq: int = checked(4, positive)
    gradient_steps: int = checked(1, positive)
    target_update_interval: int = checked(1_000, positive)
    exploration_fraction: float = checked(0.1, positive, fraction)
    exploration_initial_eps: float = checked(1.0, fraction)
    exploration_final_eps: float = checked(0.05, fraction)
    max_grad_norm: float = checked(10.0, positive)
    loss: Loss = Loss.HUBER  # SB3's, or the paper's
    # learner variants (issue 43; off: SB3's DQN): double DQN's target (the online network
    # chooses the next action, the target network values it), and SB3's Polyak target update
    # (each copy moves the target by ``tau`` towards the online network; 1: a hard copy)
    double: bool = False
    tau: float = checked(1.0, positive, fraction)
    # n-step returns (SB3's ``n_steps``: up to n rewards, cut at an episode's end, then the
    # target network's value discounted by gamma**steps; 1: the 1-step target)
    n_steps: int = checked(1, positive)
    # on the ensemble path only (the SB3 loop refuses them): a dueling head (value plus
    # centred advantages, linear in the last features, so a member saves as a plain
    # ``Linear``), and the target network for evaluation (the curve, ``keep_best`` and the
    # saved Q-network: with ``tau`` < 1, an exponential average of the online network)
    dueling: bool = False
    evaluate_target: bool = False
    # DQfD's large-margin loss on demonstrations (Hester et al., AAAI 2018; ensemble path
    # only): on every replayed transition an expert episode collected, ``margin_weight``
    # times ``max_a [Q(s, a) + margin * (a != a_E)] - Q(s, a_E)`` is added to the TD loss
    # (0: off), so the expert's action is pushed ``margin`` above the other one
    margin_weight: float = checked(0.0, at_least(0))
    margin: float = checked(0.8, positive)
    fused_adam: bool = True  # torch's fused CPU Adam kernel (the same update, one pass)

    def check(self) -> None:
        if not self.net_arch or any(n < 1 for n in self.net_arch):
            raise ValueError(f"'net_arch' must list positive layer sizes, not {self.net_arch}")

    def ensemble_only(self) -> list[str]:
        """The settings on that SB3's own loop cannot train (``dueling``, ``evaluate_target``,
        ``margin_weight``)."""
        names = ("dueling", "evaluate_target", "margin_weight")
        return [name for name in names if getattr(self, name)]


@dataclass(frozen=True)
class TrainConfig(Checked):
    """Base DQN training by Q-learning."""

    # the paper's: random and expert actions in alternate episodes
    regime: str = checked("random+expert", valid_regime)
    steps: int = checked(60_000, positive)
    eval_every_steps: int = checked(5_000, positive)
    # the base is the network of the curve point with the highest accuracy (the latest among
    # ties), not the last one: the curve block chooses, the final evaluation's block judges
    keep_best: bool = False


@dataclass(frozen=True)
class BCConfig(Checked):
    """Behaviour cloning into the same network, saved as a DQN checkpoint."""

    episodes: int = checked(400, positive)  # roll-outs for the dataset, in ``rounds`` parts
    rounds: int = checked(8, positive)  # after each part: train, then evaluate (the curve)
    epochs_per_round: int = checked(5, positive)  # passes over the dataset so far, per round
    perturb_prob: float = checked(0.3, fraction)  # per step, a perturbed roll-out acts at random
    perturbed_fraction: float = checked(0.5, fraction)  # of the roll-outs; the rest are expert
    batch_size: int = checked(256, positive)
    learning_rate: float = checked(1e-3, positive)
    target: BCTarget = BCTarget.ONEHOT  # the paper's one-hot MSE, or cross-entropy
    # DAgger (Ross et al., AISTATS 2011): after the first round, the roll-outs follow the
    # network trained so far (greedy, perturbed as above), every state still labelled by the
    # expert; false: every round follows the expert
    dagger: bool = False
    # weigh each state by n / (2 n_label), so that the rare "go" labels count as much as "stop"
    class_balanced: bool = False

    def check(self) -> None:
        if self.rounds > self.episodes:
            raise ValueError(
                f"'rounds' ({self.rounds}) must not exceed 'episodes' ({self.episodes})"
            )


@dataclass(frozen=True)
class AdaptConfig(Checked):
    """Retraining a base on the target rule with deep Q-learning."""

    # on-policy and expert-demonstration episodes alternate
    regime: str = checked("policy+expert", valid_regime)
    steps: int = checked(50_000, positive)
    # constant epsilon of on-policy episodes (no restart at 1.0)
    exploration_eps: float = checked(0.05, fraction)
    learning_starts: int = checked(1_000, at_least(0))
    eval_every_steps: int = checked(2_500, positive)
