"""The compiled update against its rivals (issue 42): ``bench --rivals``.

Each rival takes the same DQN step of every member of K stacked 16-H-2 networks on the same
replay batches, from the same start: the target network's values (SB3's target, no double
DQN), the Huber loss, the backward pass, each member's own gradient-norm clip and Adam (torch's
formula). ``kernel`` is the study's path (``agents/kernel.py``). The rivals:

- ``stacked``: batched products over all K members at once (``bmm``), activations kept from
  the forward for the backward: the structure of the path the kernel replaced.
- ``tiled T``: the same with the hidden dimension cut into tiles of ``T`` units; a tile's
  forward, backward and weight gradients run before the next tile's, its ``(K, T, B)``
  activations recomputed in the backward (a second forward pass), so that they stay in cache.
- ``torch.compile``: ``stacked``'s whole step (forwards, loss, backward, clip, Adam) compiled by
  TorchInductor.
- ``jax``: one member's step, differentiated by ``jax.grad``, mapped over the members by
  ``vmap`` and compiled by ``jit`` (only where ``jax`` imports; it is not a dependency).

The rivals serve one hidden layer, the paper's ``net_arch``: enough to rank them. Where each
agrees with the kernel and how fast each is, measured side by side: ``bench_rivals``.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch as th

#: tile sizes of the ``tiled`` rival [hidden units]: 64 keeps a K = 16 tile's activations at
#: 256 KiB (half the L2), 256 at 1 MiB
TILES = (64, 256)
#: members per stack for ``bench --rivals``
RIVAL_SIZES = (4, 16)
#: updates per timed block
RIVAL_STEPS = 50
#: steps compared against the kernel's for the agreement
AGREEMENT_STEPS = 3

Arrays = list[np.ndarray]


@dataclass(frozen=True)
class Problem:
    """A start shared by every rival: ``params`` and ``target`` ``[W1 (K, H, D), b1 (K, H, 1),
    W2 (K, A, H), b2 (K, A, 1)]`` float32, ``batches`` of ``(obs (K, B, D), actions (K, B, 1)
    int64, next_obs, rewards (K, B, 1), dones (K, B, 1))``, and the learner's settings."""

    params: Arrays
    target: Arrays
    batches: list[tuple[np.ndarray, ...]]
    gamma: float
    lr: float
    betas: tuple[float, float]
    eps: float
    max_norm: float

    @property
    def k(self) -> int:
        return self.params[0].shape[0]


def problem(scenario, k: int, n_batches: int = 8, seed: int = 0) -> Problem:
    """``k`` fresh members of ``scenario`` (``bench.members_together``) after a few thousand
    env steps, and ``n_batches`` replay batches drawn by their own generators."""
    from intersection_adapt.studies.bench import bench_scenario, members_together
    from intersection_adapt.vocab import Backend

    b = scenario.dqn.batch_size
    sc = bench_scenario(scenario, Backend.BATCHED, b * 4)
    ens = members_together(sc, "base", k, seed)
    if len(ens.q.weights) != 2 or ens.q.head is not None:
        raise ValueError("the rivals serve one hidden layer and no dueling head")
    ens.learn(b * 4)  # fills the buffers, no update yet
    rngs = [r for _, r in ens.rngs]
    batches = []
    for _ in range(n_batches):
        s = ens.replay.sample(b, rngs)
        batches.append(tuple(t.numpy().copy() for t in (s.obs, s.actions, s.next_obs)))
        batches[-1] += (s.rewards.numpy().copy(), s.dones.numpy().copy())
    group = ens.adam.param_groups[0]
    first = ens.models[0]
    return Problem(
        params=[p.numpy().copy() for p in ens.q.parameters()],
        target=[p.numpy().copy() for p in ens.target.parameters()],
        batches=batches,
        gamma=float(first.gamma),
        lr=float(group["lr"]),
        betas=tuple(float(x) for x in group["betas"]),
        eps=float(group["eps"]),
        max_norm=float(first.max_grad_norm),
    )


class Rival:
    """One way to update: ``step(i)`` takes every member's step on batch ``i`` (modulo the
    batches) in place; ``params()`` reads the members' parameters back as numpy."""

    def __init__(self, prob: Problem) -> None:
        self.prob = prob
        self.p = [th.from_numpy(a.copy()) for a in prob.params]
        self.t = [th.from_numpy(a.copy()) for a in prob.target]
        self.m = [th.zeros_like(a) for a in self.p]
        self.v = [th.zeros_like(a) for a in self.p]
        self.batches = [tuple(th.from_numpy(a) for a in batch) for batch in prob.batches]
        self.count = 0

    def step(self, i: int) -> None:
        raise NotImplementedError

    def params(self) -> Arrays:
        return [p.numpy().copy() for p in self.p]


class KernelRival(Rival):
    """The study's path: ``MemberUpdate`` on ``StackedQ`` stacks of the start."""

    def __init__(self, prob: Problem) -> None:
        from intersection_adapt.agents.kernel import MemberUpdate
        from intersection_adapt.agents.replay import Batch
        from intersection_adapt.agents.stacked import StackedQ

        super().__init__(prob)
        q = StackedQ(self.p[0::2], self.p[1::2])
        target = StackedQ(self.t[0::2], self.t[1::2])
        self.p = q.parameters()
        adam = th.optim.Adam(self.p, lr=prob.lr, betas=prob.betas, eps=prob.eps)
        self.update = MemberUpdate(q, target, adam)
        self.batches = [Batch(*batch) for batch in self.batches]  # made once, not per step

    def step(self, i: int) -> None:
        prob = self.prob
        batch = self.batches[i % len(self.batches)]
        self.update(batch, prob.gamma, True, False, 0.0, 0.0, prob.max_norm)


def _forward(p: list[th.Tensor], x: th.Tensor, tile: int | None):
    """``(q (K, A, B), h (K, H, B) or None)`` of feature-major ``x`` ``(K, D, B)``; tiled,
    ``q`` is summed tile by tile and no ``h`` is kept."""
    w1, b1, w2, b2 = p
    if tile is None:
        h = th.baddbmm(b1, w1, x).relu_()
        return th.baddbmm(b2, w2, h), h
    q = b2.expand(-1, -1, x.shape[2]).clone()
    for s in range(0, w1.shape[1], tile):
        h = th.baddbmm(b1[:, s : s + tile], w1[:, s : s + tile], x).relu_()
        q.baddbmm_(w2[:, :, s : s + tile], h)
    return q, None


def _backward(p, x: th.Tensor, h, grad_q: th.Tensor, tile: int | None) -> list[th.Tensor]:
    """The gradients ``[gW1, gb1, gW2, gb2]`` from ``grad_q`` ``(K, A, B)``; tiled, each tile's
    activations are recomputed and its gradients written before the next tile's."""
    w1, b1, w2, _ = p
    xt = x.transpose(1, 2)
    gb2 = grad_q.sum(2, keepdim=True)
    if tile is None:
        gw2 = th.bmm(grad_q, h.transpose(1, 2))
        gh = th.bmm(w2.transpose(1, 2), grad_q).mul_(h > 0)
        return [th.bmm(gh, xt), gh.sum(2, keepdim=True), gw2, gb2]
    gw1, gb1, gw2 = th.empty_like(w1), th.empty_like(b1), th.empty_like(w2)
    for s in range(0, w1.shape[1], tile):
        u = slice(s, s + tile)
        h = th.baddbmm(b1[:, u], w1[:, u], x).relu_()
        gw2[:, :, u] = th.bmm(grad_q, h.transpose(1, 2))
        gh = th.bmm(w2[:, :, u].transpose(1, 2), grad_q).mul_(h > 0)
        gb1[:, u] = gh.sum(2, keepdim=True)
        gw1[:, u] = th.bmm(gh, xt)
    return [gw1, gb1, gw2, gb2]


def torch_step(p, t, m, v, step: th.Tensor, batch, hyper: tuple, tile: int | None = None) -> None:
    """Every member's DQN step in place on the stacked lists ``p`` (parameters), ``t``
    (target), ``m``, ``v`` (Adam's moments); ``hyper`` is ``(gamma, lr, beta1, beta2, eps,
    max_norm)``, ``step`` Adam's count after this step (a 0-d tensor, so that a compiled
    step is compiled once, not once per count)."""
    gamma, lr, beta1, beta2, eps, max_norm = hyper
    obs, actions, next_obs, rewards, dones = batch
    x, xn = obs.transpose(1, 2), next_obs.transpose(1, 2)
    with th.no_grad():
        next_q = _forward(t, xn, tile)[0].amax(1, keepdim=True)
        y = rewards.transpose(1, 2) + (1 - dones.transpose(1, 2)) * gamma * next_q
        q, h = _forward(p, x, tile)
        index = actions.transpose(1, 2)
        slope = (q.gather(1, index) - y).clamp(-1.0, 1.0)
        grad_q = th.zeros_like(q).scatter_(1, index, slope / x.shape[2])
        grads = _backward(p, x, h, grad_q, tile)
        norm = th.stack([g.square().sum((1, 2)) for g in grads]).sum(0).sqrt()
        scale = (max_norm / (norm + 1e-6)).clamp(max=1.0)[:, None, None]
        size, root2 = lr / (1 - beta1**step), (1 - beta2**step).sqrt()
        for pi, mi, vi, g in zip(p, m, v, grads, strict=True):
            g = g * scale
            mi.lerp_(g, 1 - beta1)
            vi.mul_(beta2).addcmul_(g, g, value=1 - beta2)
            pi.sub_(mi.div(vi.sqrt().div_(root2).add_(eps)).mul_(size))


class TorchRival(Rival):
    """``torch_step``: ``stacked`` (no tile), ``tiled`` (``tile`` units) or, with
    ``compiled``, the untiled step compiled whole by ``torch.compile``."""

    def __init__(self, prob: Problem, tile: int | None = None, compiled: bool = False) -> None:
        super().__init__(prob)
        self.tile = tile
        self.hyper = (prob.gamma, prob.lr, *prob.betas, prob.eps, prob.max_norm)
        self.fn = th.compile(torch_step, dynamic=False) if compiled else torch_step

    def step(self, i: int) -> None:
        self.count += 1
        batch = self.batches[i % len(self.batches)]
        step = th.tensor(float(self.count))
        self.fn(self.p, self.t, self.m, self.v, step, batch, self.hyper, self.tile)


def jax_ready() -> bool:
    """Whether ``jax`` imports here (it is not a dependency); one thread, as every path."""
    os.environ.setdefault(
        "XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
    )
    try:
        import jax  # noqa: F401
    except ImportError:
        return False
    return True


def _jax_member_step(jnp, jax):
    """One member's step as a pure function of its arrays (the ``vmap``-ed body)."""

    def forward(p, x):  # x (B, D) -> q (A, B)
        w1, b1, w2, b2 = p
        return w2 @ jnp.maximum(w1 @ x.T + b1, 0.0) + b2

    def loss(p, x, a, y):
        q = jnp.take_along_axis(forward(p, x), a.T, axis=0)[0]
        e = jnp.abs(q - y)
        return jnp.mean(jnp.where(e < 1, 0.5 * e * e, e - 0.5))

    def member(p, t, m, v, step, obs, actions, next_obs, rewards, dones, hyper):
        gamma, lr, beta1, beta2, eps, max_norm = hyper
        y = rewards[:, 0] + (1 - dones[:, 0]) * gamma * forward(t, next_obs).max(axis=0)
        grads = jax.grad(loss)(p, obs, actions, y)
        norm = jnp.sqrt(sum(jnp.sum(g * g) for g in grads))
        scale = jnp.minimum(1.0, max_norm / (norm + 1e-6))
        m = [beta1 * mi + (1 - beta1) * g * scale for mi, g in zip(m, grads, strict=True)]
        v = [beta2 * vi + (1 - beta2) * (g * scale) ** 2 for vi, g in zip(v, grads, strict=True)]
        size, root2 = lr / (1 - beta1**step), jnp.sqrt(1 - beta2**step)
        p = [
            pi - size * mi / (jnp.sqrt(vi) / root2 + eps)
            for pi, mi, vi in zip(p, m, v, strict=True)
        ]
        return p, m, v

    return member


class JaxRival(Rival):
    """``jit(vmap(member step))`` over the members, the state kept on JAX's side."""

    def __init__(self, prob: Problem) -> None:
        import jax
        import jax.numpy as jnp

        super().__init__(prob)
        axes = (0, 0, 0, 0, None, 0, 0, 0, 0, 0, None)
        self.fn = jax.jit(jax.vmap(_jax_member_step(jnp, jax), in_axes=axes))
        self.state = [[jnp.asarray(a.numpy()) for a in xs] for xs in (self.p, self.t)]
        self.state += [[jnp.zeros_like(a) for a in self.state[0]] for _ in range(2)]
        self.jbatches = [tuple(jnp.asarray(a) for a in batch) for batch in prob.batches]
        self.hyper = (prob.gamma, prob.lr, *prob.betas, prob.eps, prob.max_norm)

    def step(self, i: int) -> None:
        self.count += 1
        p, t, m, v = self.state
        batch = self.jbatches[i % len(self.jbatches)]
        p, m, v = self.fn(p, t, m, v, float(self.count), *batch, self.hyper)
        p[0].block_until_ready()
        self.state = [p, t, m, v]

    def params(self) -> Arrays:
        return [np.asarray(a).copy() for a in self.state[0]]


def rivals(prob: Problem) -> dict[str, Callable[[], Rival]]:
    """Every rival's maker, by name (``jax`` only where it imports)."""
    out: dict[str, Callable[[], Rival]] = {
        "kernel": lambda: KernelRival(prob),
        "stacked": lambda: TorchRival(prob),
    }
    for tile in TILES:
        out[f"tiled {tile}"] = lambda tile=tile: TorchRival(prob, tile)
    out["torch.compile"] = lambda: TorchRival(prob, compiled=True)
    if jax_ready():
        out["jax"] = lambda: JaxRival(prob)
    return out


def disagreement(prob: Problem, make: Callable[[], Rival], steps: int = AGREEMENT_STEPS) -> float:
    """The largest absolute difference between a rival's parameters and the kernel's after
    ``steps`` steps from the start."""
    ours, theirs = KernelRival(prob), make()
    for i in range(steps):
        ours.step(i)
        theirs.step(i)
    pairs = zip(ours.params(), theirs.params(), strict=True)
    return max(float(np.abs(a - b).max()) for a, b in pairs)


def member_update_ms(rival: Rival, steps: int) -> float:
    """Milliseconds per member-update over ``steps`` steps of every member."""
    start = time.perf_counter()
    for i in range(steps):
        rival.step(i)
    return (time.perf_counter() - start) / (steps * rival.prob.k) * 1e3


def bench_rivals(scenario, repeats: int, ks: tuple[int, ...] = RIVAL_SIZES) -> dict:
    """Per K of ``ks``: each rival's ms per member-update (median of ``repeats`` alternating
    timed blocks, after two warm-up steps that also compile), its ratio to the kernel's, its
    share of the FLOP floor and its disagreement with the kernel."""
    from intersection_adapt.studies.bench import gemm_gflops, update_mflop

    gflops = gemm_gflops()
    floor_ms = update_mflop(scenario) / gflops
    out: dict = {"gemm_gflops": gflops, "flop_floor_ms": floor_ms, "repeats": repeats, "by_k": {}}
    for k in ks:
        prob = problem(scenario, k)
        makers = rivals(prob)
        made = {name: make() for name, make in makers.items()}
        for rival in made.values():
            rival.step(0)
            rival.step(1)
        times: dict[str, list[float]] = {name: [] for name in made}
        for _ in range(repeats):
            for name, rival in made.items():
                times[name].append(member_update_ms(rival, RIVAL_STEPS))
        ms = {name: statistics.median(v) for name, v in times.items()}
        out["by_k"][str(k)] = {
            name: {
                "ms_per_member_update": ms[name],
                "times_kernel": ms[name] / ms["kernel"],
                "fraction_of_floor": floor_ms / ms[name],
                "max_abs_difference": disagreement(prob, makers[name]),
            }
            for name in made
        }
    return out


def rows(result: dict) -> dict[str, str]:
    """``bench --rivals``'s table: one row per K and rival."""
    out = {"flop floor [ms]": f"{result['flop_floor_ms']:.3f}"}
    for k, by_name in result["by_k"].items():
        for name, r in by_name.items():
            out[f"K = {k}, {name}"] = (
                f"{r['ms_per_member_update']:.3f} ms ({r['times_kernel']:.2f}x kernel, "
                f"{r['fraction_of_floor']:.2f} of floor, differs {r['max_abs_difference']:.1e})"
            )
    return out
