"""The supervised ceiling: how well the network can fit a rule when it is told the answer.

For one scenario (its rule and observation mode), a labelled data set is rolled out on the
batched simulator from the ``ceiling`` seed stream: ``episodes`` episodes, every other one
perturbed (at each step, with probability ``perturb_prob``, a uniform action replaces the
expert's), every visited state labelled with the true-state expert's action for the rule, and
every fifth episode held out. Classifiers (``CLASSIFIERS``: the paper's 16-1024-2 trained by
cross-entropy on the inputs as they are, the same on z-scored inputs, a deeper network, and the
same with a class-balanced loss) are trained with Adam for ``epochs`` passes, one per seed, and
judged three ways:

- ``go_recall``: of the held-out decision states (the ego waits at the line) whose label is go,
  the share the classifier sends;
- ``near_accuracy``: accuracy on the held-out decision states whose gap at the path is within
  ``near_px`` of the rule;
- ``episodes``: the classifier played as a greedy policy on the scenario's final evaluation
  episodes (block 0, ``evaluation.final_episodes``: the episodes a learner's final accuracy is
  measured on), beside the true-state expert's own score there.

Every number is the learners' reference: a learner within a few points of the ceiling has
learnt what the network and the observation allow.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np
import torch as th
import torch.nn.functional as F

from intersection_adapt import provenance
from intersection_adapt.agents.bc import balanced_weights
from intersection_adapt.config import Scenario
from intersection_adapt.run.evaluate import (
    EvalResult,
    evaluate_batched,
    expert_batch,
    play_batched,
    step_batched,
    tally,
)
from intersection_adapt.seeds import eval_seeds, stream_seeds
from intersection_adapt.world import observation
from intersection_adapt.world.env import GO


@dataclass(frozen=True)
class Classifier:
    """One classifier of the ceiling: hidden layers, input z-scoring, loss weighting."""

    name: str
    net_arch: tuple[int, ...] = (1024,)
    zscore: bool = False
    balanced: bool = False


#: the classifiers of the probe (issue 43): the paper's network as it is, then one change each
CLASSIFIERS = (
    Classifier("paper 16-1024-2"),
    Classifier("z-scored inputs", zscore=True),
    Classifier("16-256-256-2", net_arch=(256, 256)),
    Classifier("z-scored 16-256-256-2", net_arch=(256, 256), zscore=True),
    Classifier("class-balanced loss", balanced=True),
)


@dataclass(frozen=True)
class CeilingDesign:
    """The ceiling's sizes: the data set, the fit and the judging."""

    episodes: int = 2000  # labelled roll-outs (every fifth held out)
    held_out_every: int = 5
    perturb_prob: float = 0.3  # in every other roll-out
    data_seed: int = 0  # the ``ceiling`` stream's run seed of the roll-outs
    epochs: int = 20
    batch_size: int = 256
    learning_rate: float = 1e-3
    near_px: float = 30.0
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    classifiers: tuple[Classifier, ...] = CLASSIFIERS


@dataclass
class LabelledStates:
    """Roll-out states ``x`` ``(n, D)`` float32, expert labels ``y`` ``(n,)``, each state's
    episode index, whether the ego waits at the line, and the gap at its path [px]."""

    x: np.ndarray
    y: np.ndarray
    episode: np.ndarray
    waiting: np.ndarray
    gap_px: np.ndarray

    def part(self, mask: np.ndarray) -> LabelledStates:
        return LabelledStates(*(a[mask] for a in asdict_arrays(self)))


def asdict_arrays(states: LabelledStates) -> tuple[np.ndarray, ...]:
    """Every array of ``states``, in field order."""
    return tuple(getattr(states, f.name) for f in fields(states))


def roll_out(scenario: Scenario, design: CeilingDesign) -> LabelledStates:
    """The labelled data set: ``design.episodes`` roll-outs, the odd ones perturbed."""
    seeds = stream_seeds("ceiling", design.data_seed, design.episodes)
    rng = np.random.default_rng([len(seeds), design.data_seed])
    gap, px = scenario.rule.gap_px, scenario.scene.px_per_m
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("x", "y", "ep", "wait", "gap")}

    def act(obs, sim, active, rows):
        label = sim.expert_actions(gap)
        ahead, _ = sim.predict_go()
        parts["x"].append(obs[active].astype(np.float32))
        parts["y"].append(label[active])
        parts["ep"].append(rows[active])
        parts["wait"].append(sim.waiting()[active])
        parts["gap"].append(ahead[active] * px)
        flip = (rows % 2 == 1) & (rng.random(len(rows)) < design.perturb_prob)
        return np.where(flip, rng.integers(0, 2, len(rows)), label)

    for _ in step_batched(scenario, seeds, act):
        pass
    return LabelledStates(
        np.concatenate(parts["x"]),
        np.concatenate(parts["y"]).astype(np.int64),
        np.concatenate(parts["ep"]),
        np.concatenate(parts["wait"]),
        np.concatenate(parts["gap"]),
    )


def split(states: LabelledStates, every: int) -> tuple[LabelledStates, LabelledStates]:
    """(training, held out): every ``every``-th episode is held out, whole."""
    held = states.episode % every == every - 1
    return states.part(~held), states.part(held)


class Net(th.nn.Module):
    """An MLP classifier with a fixed input scale and offset (identity unless z-scored)."""

    def __init__(self, d: int, arch: tuple[int, ...], mean: np.ndarray, scale: np.ndarray):
        super().__init__()
        layers: list[th.nn.Module] = []
        for width in arch:
            layers += [th.nn.Linear(d, width), th.nn.ReLU()]
            d = width
        self.mlp = th.nn.Sequential(*layers, th.nn.Linear(d, 2))
        self.register_buffer("mean", th.as_tensor(mean, dtype=th.float32))
        self.register_buffer("scale", th.as_tensor(scale, dtype=th.float32))

    def forward(self, x: th.Tensor) -> th.Tensor:
        return self.mlp((x - self.mean) / self.scale)

    def act(self, obs: np.ndarray) -> np.ndarray:
        with th.no_grad():
            return self(th.from_numpy(np.asarray(obs, np.float32))).argmax(dim=1).numpy()


def fit(train: LabelledStates, c: Classifier, design: CeilingDesign, seed: int) -> Net:
    """Adam on cross-entropy (class-balanced if ``c.balanced``), ``design.epochs`` passes."""
    th.manual_seed(seed)
    d = train.x.shape[1]
    mean, scale = np.zeros(d), np.ones(d)
    if c.zscore:
        mean, scale = train.x.mean(axis=0), np.maximum(train.x.std(axis=0), 1e-6)
    net = Net(d, c.net_arch, mean, scale)
    opt = th.optim.Adam(net.parameters(), lr=design.learning_rate)
    x, y = th.from_numpy(train.x), th.from_numpy(train.y)
    w = th.from_numpy(balanced_weights(train.y)) if c.balanced else None
    rng = np.random.default_rng(seed)
    for _ in range(design.epochs):
        order = th.from_numpy(rng.permutation(len(x)))
        for start in range(0, len(x), design.batch_size):
            idx = order[start : start + design.batch_size]
            logits = net(x[idx])
            if w is None:
                loss = F.cross_entropy(logits, y[idx])
            else:  # the weighted mean of each state's cross-entropy
                loss = (-F.log_softmax(logits, dim=1).gather(1, y[idx, None])[:, 0] * w[idx]).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    return net


def decision_scores(net, held: LabelledStates, scenario: Scenario, near_px: float):
    """``net``'s held-out go recall and accuracy near the rule (NaN: no such states)."""
    pred = net.act(held.x)
    go = held.waiting & (held.y == GO)
    near = held.waiting & (np.abs(held.gap_px - scenario.rule.gap_px) <= near_px)
    recall = float((pred[go] == GO).mean()) if go.any() else float("nan")
    return recall, float((pred[near] == held.y[near]).mean()) if near.any() else float("nan")


def play_all(nets: list, scenario: Scenario, episodes: list[int]) -> list[EvalResult]:
    """Each of ``nets`` played greedily on ``episodes``: one batched roll-out of all of them
    (net ``k`` drives rows ``k * e ... (k + 1) * e - 1``; each scene is its own episode, so a
    net's episodes are those it would play alone)."""
    e = len(episodes)

    def act(obs, sim, active, rows):
        actions = np.zeros(len(obs), np.int64)
        owner = rows // e
        for k, net in enumerate(nets):
            mine = active & (owner == k)
            if mine.any():
                actions[mine] = net.act(obs[mine])
        return actions

    played = play_batched(scenario, list(episodes) * len(nets), act)
    return [tally(played[k * e : (k + 1) * e]) for k in range(len(nets))]


def final_episodes(scenario: Scenario) -> list[int]:
    """The scenario's final evaluation episodes (block 0): a learner's test episodes."""
    ev = scenario.evaluation
    return eval_seeds(ev.seed_offset, 0, ev.final_episodes)


def ceiling(scenario: Scenario, design: CeilingDesign = CeilingDesign()) -> dict:
    """The ceiling of one scenario (its rule and mode): the data set's sizes, the expert's
    own score on the test episodes, and every classifier and seed judged, on the inputs as
    the observation builds them (a ``standardise`` file is set aside: the z-scored classifier
    is the ceiling's own standardisation)."""
    scenario = scenario.with_raw_inputs()
    states = roll_out(scenario, design)
    train, held = split(states, design.held_out_every)
    episodes = final_episodes(scenario)
    gap = scenario.rule.gap_px
    expert = evaluate_batched(expert_batch(gap), scenario, episodes)
    rows = []
    for c in design.classifiers:
        nets = [fit(train, c, design, seed) for seed in design.seeds]
        played = play_all(nets, scenario, episodes)
        for seed, net, result in zip(design.seeds, nets, played, strict=True):
            recall, near = decision_scores(net, held, scenario, design.near_px)
            rows.append(_row(c, seed, recall, near, result))
    decisions = held.waiting
    return {
        "gap_px": gap,
        "flags": scenario.observation.flags,
        "design": asdict(design),
        "states": {"train": len(train.y), "held_out": len(held.y)},
        "go_share_of_decisions": float((states.y[states.waiting] == GO).mean()),
        "held_out_decisions": int(decisions.sum()),
        "expert": _scores(expert),
        "classifiers": rows,
    }


def _scores(r: EvalResult) -> dict[str, float]:
    return {
        "accuracy": r.accuracy,
        "collision": r.collision,
        "unsafe": r.unsafe,
        "frozen": r.frozen,
    }


def _row(c: Classifier, seed: int, recall: float, near: float, r: EvalResult) -> dict:
    return {"classifier": c.name, "seed": seed, "go_recall": recall, "near_accuracy": near} | {
        f"episodes_{k}": v for k, v in _scores(r).items()
    }


def markdown(cells: list[dict]) -> str:
    """The ceiling table: per rule, mode and classifier, the median over seeds [min, max] of
    go recall, near-rule accuracy, episode accuracy and collisions, beside the expert's."""
    lines = [
        "| rule | mode | classifier | seeds | go recall (held out) | within ±near px | "
        "episodes | collisions |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for cell in sorted(cells, key=lambda c: (c["gap_px"], c["flags"])):
        rule, mode = f"{cell['gap_px']:g}", cell["flags"]
        expert = cell["expert"]
        lines.append(
            f"| {rule} | {mode} | true-state expert | – | – | – | {expert['accuracy']:.3f} | "
            f"{expert['collision']:.3f} |"
        )
        names = dict.fromkeys(r["classifier"] for r in cell["classifiers"])
        for name in names:
            rows = [r for r in cell["classifiers"] if r["classifier"] == name]
            cols = ("go_recall", "near_accuracy", "episodes_accuracy", "episodes_collision")
            text = " | ".join(_spread([r[k] for r in rows]) for k in cols)
            lines.append(f"| {rule} | {mode} | {name} | {len(rows)} | {text} |")
    return "\n".join(lines) + "\n"


def _spread(values: list[float]) -> str:
    v = np.asarray(values, dtype=float)
    if np.isnan(v).all():
        return "no such states"
    return f"{np.nanmedian(v):.3f} [{np.nanmin(v):.3f}, {np.nanmax(v):.3f}]"


def input_stats(cells: list[Scenario], design: CeilingDesign, command: str) -> dict:
    """A ``standardise`` file's content: per mode of ``cells`` (the first cell of each mode),
    the offset and scale of every input over its training roll-outs
    (``world/observation.stats_of``), with what made them."""
    out: dict = {"command": command, **provenance.provenance(), "episodes": design.episodes}
    out["data_seed"] = design.data_seed
    for scenario in cells:
        mode = str(scenario.observation.flags)
        if mode not in out:
            train, _ = split(roll_out(scenario, design), design.held_out_every)
            out[mode] = observation.stats_of(train.x) | {"rule_px": scenario.rule.gap_px}
    return out
