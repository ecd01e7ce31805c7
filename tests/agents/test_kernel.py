"""The compiled update: autograd's loss gradient and torch's Adam for any depth, head and
target, member by member (a member's numbers do not depend on its ensemble), BLAS on one
thread, and a NaN that shows."""

from itertools import pairwise

import numpy as np
import pytest
import torch as th
from threadpoolctl import threadpool_info

from intersection_adapt.agents import kernel
from intersection_adapt.agents.replay import Batch
from intersection_adapt.agents.stacked import StackedQ

SIZES = (5, 8, 6, 3)  # two hidden layers and three actions: nothing assumes 1024 or 2
#: and the crossing's shape, one hidden layer and two actions (the kernels' fast path)
STOP_GO = (5, 8, 2)
LR, MAX_NORM = 1e-2, 10.0


def _nets(k: int, seed: int = 0, sizes=SIZES, dueling=False) -> tuple[StackedQ, StackedQ]:
    g = th.Generator().manual_seed(seed)
    pairs = list(pairwise(sizes))
    weights = [th.randn(k, o, i, generator=g) * 0.5 for i, o in pairs]
    biases = [th.randn(k, o, 1, generator=g) * 0.1 for _, o in pairs]
    q = StackedQ(weights, biases, dueling)
    # a target that ranks the actions the other way round: double DQN's pick is not its max
    target_w = [w + 0.05 for w in weights[:-1]] + [-weights[-1]]
    target = StackedQ(target_w, [b - 0.05 for b in biases[:-1]] + [-biases[-1]], dueling)
    return q, target


def _batch(k: int, b: int = 7, seed: int = 1, n_step=False, demo=False, sizes=SIZES) -> Batch:
    g = th.Generator().manual_seed(seed)
    d, a = sizes[0], sizes[-1]
    return Batch(
        obs=th.randn(k, b, d, generator=g),
        actions=th.randint(0, a, (k, b, 1), generator=g),
        next_obs=th.randn(k, b, d, generator=g),
        rewards=th.randn(k, b, 1, generator=g) * 3,
        dones=(th.rand(k, b, 1, generator=g) < 0.3).float(),
        discounts=th.rand(k, b, 1, generator=g) if n_step else None,
        demo=(th.rand(k, b, 1, generator=g) < 0.5).float() if demo else None,
    )


def _update(k: int, seed: int = 0, sizes=SIZES, dueling=False) -> tuple:
    """A ``MemberUpdate`` of ``k`` members, its online and target networks."""
    q, target = _nets(k, seed, sizes, dueling)
    adam = th.optim.Adam(q.parameters(), lr=LR, fused=True)
    return kernel.MemberUpdate(q, target, adam), q, target


def _mlp(params: list[th.Tensor], x: th.Tensor) -> th.Tensor:
    """One member's network, ``x`` ``(B, D)`` -> ``(B, A)`` (SB3's layout)."""
    for i in range(0, len(params), 2):
        x = x @ params[i].T + params[i + 1][:, 0]
        if i < len(params) - 2:
            x = th.relu(x)
    return x


def _autograd(q, target, batch, k, *, huber=True, double=False, margin=0.0, weight=0.0):
    """Member ``k``'s loss and its clipped gradient by autograd, and Adam's first step."""
    params = [p[k].detach().clone().requires_grad_() for p in q.parameters()]
    tparams = [p[k].detach() for p in target.parameters()]
    with th.no_grad():
        values = _mlp(tparams, batch.next_obs[k])
        if double:
            pick = _mlp(params, batch.next_obs[k]).argmax(dim=1, keepdim=True)
            next_q = values.gather(1, pick)
        else:
            next_q = values.max(dim=1, keepdim=True).values
        gamma = 0.9 if batch.discounts is None else batch.discounts[k]
        y = batch.rewards[k] + (1 - batch.dones[k]) * (gamma * next_q)
    q_all = _mlp(params, batch.obs[k])
    chosen = q_all.gather(1, batch.actions[k])
    loss_fn = th.nn.functional.smooth_l1_loss if huber else th.nn.functional.mse_loss
    loss = loss_fn(chosen, y)
    if batch.demo is not None:
        off = 1 - th.nn.functional.one_hot(batch.actions[k][:, 0], q_all.shape[1]).float()
        raised = (q_all + margin * off).max(dim=1, keepdim=True).values
        loss = loss + weight * ((raised - chosen) * batch.demo[k]).mean()
    loss.backward()
    th.nn.utils.clip_grad_norm_(params, MAX_NORM)
    grads = [p.grad.clone() for p in params]
    th.optim.Adam(params, lr=LR, fused=True).step()
    return float(loss.detach()) * batch.obs.shape[1], grads, [p.detach() for p in params]


#: Huber with SB3's target; squared error; double DQN with n-step discounts; DQfD's margin
CASES = [(True, False, False, False), (False, False, False, False), (True, True, True, False)]
CASES.append((True, False, False, True))


@pytest.mark.parametrize("sizes", [SIZES, STOP_GO], ids=["5-8-6-3", "5-8-2"])
@pytest.mark.parametrize(("huber", "double", "n_step", "demo"), CASES)
def test_one_step_is_autograds_gradient_clipped_and_torchs_adam(huber, double, n_step, demo, sizes):
    """Huber or squared error, SB3's target or double DQN's, 1-step or n-step discounts, DQfD's
    margin on demonstrations, two hidden layers and three actions or one and two: the kernel's
    loss, clipped gradient and Adam step are torch's."""
    update, q, target = _update(2, sizes=sizes)
    batch = _batch(2, n_step=n_step, demo=demo, sizes=sizes)
    settings = {"huber": huber, "double": double, "margin": 0.8, "weight": 0.5}
    want = [_autograd(q, target, batch, k, **settings) for k in (0, 1)]
    losses, norms = update(batch, 0.9, huber, double, 0.8, 0.5, MAX_NORM)
    assert losses.shape == norms.shape == (2,) and (norms > 0).all()
    for k in (0, 1):
        assert losses[k] == pytest.approx(want[k][0], rel=1e-5)
        for got, param in zip(q.parameters(), want[k][2], strict=True):
            th.testing.assert_close(got[k], param, rtol=1e-5, atol=1e-6)
    for got, grad in zip(update.grads, want[1][1], strict=True):  # the last member's
        th.testing.assert_close(th.from_numpy(got), grad, rtol=1e-5, atol=1e-6)


def test_the_clip_scales_only_a_gradient_above_the_norm() -> None:
    """With ``max_norm`` far above the gradient's norm, the gradient is autograd's unclipped;
    with it below, autograd's times ``max_norm / norm``."""
    for max_norm in (1e6, 0.01):
        update, q, target = _update(1)
        batch = _batch(1)
        params = [p[0].detach().clone().requires_grad_() for p in q.parameters()]
        _, norms = update(batch, 0.9, True, False, 0.0, 0.0, max_norm)
        with th.no_grad():
            next_q = _mlp([p[0] for p in target.parameters()], batch.next_obs[0]).max(1).values
            y = batch.rewards[0, :, 0] + (1 - batch.dones[0, :, 0]) * (0.9 * next_q)
        chosen = _mlp(params, batch.obs[0]).gather(1, batch.actions[0])[:, 0]
        th.nn.functional.smooth_l1_loss(chosen, y).backward()
        norm = float(th.sqrt(sum(p.grad.square().sum() for p in params)))
        assert norms[0] == pytest.approx(norm, rel=1e-5)
        scale = min(1.0, max_norm / (norm + 1e-6))
        for got, p in zip(update.grads, params, strict=True):
            th.testing.assert_close(th.from_numpy(got), p.grad * scale, rtol=1e-5, atol=1e-8)


def test_adam_at_a_later_step_uses_that_steps_bias_correction() -> None:
    """Adam state of step 99 (moments given): the kernel's step 100 is torch's."""
    update, q, target = _update(1)
    g = th.Generator().manual_seed(5)
    reference = [p[0].detach().clone().requires_grad_() for p in q.parameters()]
    ref_adam = th.optim.Adam(reference, lr=LR, fused=True)
    for p, r in zip(q.parameters(), reference, strict=True):
        avg, sq = th.randn(p.shape, generator=g) * 0.01, th.rand(p.shape, generator=g) * 1e-4
        state = update.adam.state[p]
        state["exp_avg"].copy_(avg), state["exp_avg_sq"].copy_(sq), state["step"].fill_(99)
        ref_adam.state[r] = {
            "step": th.tensor(99.0),
            "exp_avg": avg[0].clone(),
            "exp_avg_sq": sq[0].clone(),
        }
    batch = _batch(1)
    _, grads, _ = _autograd(q, target, batch, 0)  # from the start (q moves next)
    update(batch, 0.9, True, False, 0.0, 0.0, MAX_NORM)
    assert all(float(s) == 100.0 for s in update.steps)
    for r, gr in zip(reference, grads, strict=True):
        r.grad = gr
    ref_adam.step()
    for got, want in zip(q.parameters(), reference, strict=True):
        th.testing.assert_close(got[0], want.detach(), rtol=1e-5, atol=1e-7)


def test_a_member_steps_bit_for_bit_alike_alone_and_in_any_ensemble() -> None:
    """Member 0 of seed 3 alone and as the middle of three (other members, other data around
    it): three steps leave its weights, moments and losses the same to the bit."""
    alone, q_alone, _ = _update(1, seed=3)
    three, q_three, _ = _update(3, seed=3)
    with th.no_grad():  # the middle member of three is the lone member
        for a, b in zip(q_alone.parameters(), q_three.parameters(), strict=True):
            b[1].copy_(a[0])
        for a, b in zip(alone.target.parameters(), three.target.parameters(), strict=True):
            b[1].copy_(a[0])
    for step in range(3):
        small = _batch(1, seed=10 + step)
        big = _batch(3, seed=20 + step)
        for field in ("obs", "actions", "next_obs", "rewards", "dones"):
            getattr(big, field)[1] = getattr(small, field)[0]
        lone_loss, _ = alone(small, 0.9, True, False, 0.0, 0.0, MAX_NORM)
        mid_loss, _ = three(big, 0.9, True, False, 0.0, 0.0, MAX_NORM)
        assert lone_loss[0] == mid_loss[1]
    for a, b in zip(q_alone.parameters(), q_three.parameters(), strict=True):
        assert th.equal(a[0], b[1])
    for a, b in zip(alone.params, three.params, strict=True):
        sa, sb = alone.adam.state[a], three.adam.state[b]
        assert th.equal(sa["exp_avg_sq"][0], sb["exp_avg_sq"][1])


def test_the_forward_of_any_depth_is_the_networks() -> None:
    q, _ = _nets(2, sizes=(4, 16, 9, 5, 2))
    x = th.randn(2, 11, 4, generator=th.Generator().manual_seed(2))
    sizes = [4, 16, 9, 5, 2]
    acts = kernel.typed([np.zeros((s, 11), np.float32) for s in sizes])
    ws = kernel.typed([w.numpy() for w in q.weights])
    bs = kernel.typed([b.numpy() for b in q.biases])
    for k in (0, 1):
        got = kernel._forward(ws, bs, k, x[k].numpy(), acts)
        want = _mlp([p[k] for p in q.parameters()], x[k])
        np.testing.assert_allclose(got, want.T.numpy(), rtol=1e-5, atol=1e-6)


def test_blas_runs_on_one_thread_and_a_nan_shows() -> None:
    """The kernel's BLAS is limited to one thread (two workers fill the two cores), and a NaN
    in the inputs reaches the loss (the fast-math flags never assume it away)."""
    blas = [lib for lib in threadpool_info() if lib["user_api"] == "blas"]
    assert blas and all(lib["num_threads"] == 1 for lib in blas)
    update, _, _ = _update(1)
    batch = _batch(1)
    batch.rewards[0, 0, 0] = float("nan")
    losses, _ = update(batch, 0.9, False, False, 0.0, 0.0, MAX_NORM)
    assert np.isnan(losses[0])


def _dueling(p: list[th.Tensor], x: th.Tensor) -> th.Tensor:
    """A dueling network ``Q = V + A - mean_a A`` on one hidden layer (SB3's layout)."""
    w0, b0, wv, bv, wa, ba = p
    h = th.relu(x @ w0.T + b0[:, 0])
    a = h @ wa.T + ba[:, 0]
    return h @ wv.T + bv[:, 0] + a - a.mean(dim=1, keepdim=True)


def test_a_dueling_head_steps_as_autograds_dueling_network() -> None:
    """Gradients through the fold into the value and advantage parts (the scratch's), the
    clip over them and Adam on them: the head's step is autograd's and torch's Adam's, and the
    folded layer follows the head at the next call."""
    update, q, target = _update(1, sizes=STOP_GO, dueling=True)
    batch = _batch(1, sizes=STOP_GO)
    params = [p[0].detach().clone().requires_grad_() for p in q.parameters()]
    with th.no_grad():
        values = _dueling([p[0] for p in target.parameters()], batch.next_obs[0])
        y = batch.rewards[0] + (1 - batch.dones[0]) * (0.9 * values.max(1, keepdim=True).values)
    chosen = _dueling(params, batch.obs[0]).gather(1, batch.actions[0])
    th.nn.functional.smooth_l1_loss(chosen, y).backward()
    th.nn.utils.clip_grad_norm_(params, 0.05)  # small enough to clip
    grads = [p.grad.clone() for p in params]
    th.optim.Adam(params, lr=LR, fused=True).step()
    _, norms = update(batch, 0.9, True, False, 0.0, 0.0, 0.05)
    assert norms[0] > 0.05
    for got, want in zip(update.heads, grads, strict=True):
        th.testing.assert_close(th.from_numpy(got), want, rtol=1e-5, atol=1e-7)
    for got, want in zip(q.parameters(), params, strict=True):
        th.testing.assert_close(got[0], want.detach(), rtol=1e-5, atol=1e-7)
    q.fold()
    x = batch.obs[:, :3]
    th.testing.assert_close(q(x)[0], _dueling([p.detach() for p in params], x[0]))


def test_a_deep_copy_trains_its_own_networks_from_the_same_moments() -> None:
    """A copy made after a step binds to copies of the networks and Adam, moments and count
    included: its next step is the original's to the bit, and leaves the original as it was."""
    import copy

    update, q, _ = _update(1)
    update(_batch(1, seed=3), 0.9, True, False, 0.0, 0.0, MAX_NORM)
    twin = copy.deepcopy(update)
    before = [p.clone() for p in q.parameters()]
    twin(_batch(1, seed=4), 0.9, True, False, 0.0, 0.0, MAX_NORM)
    assert all(th.equal(a, b) for a, b in zip(q.parameters(), before, strict=True))
    assert float(update.steps[0]) == 1.0 and float(twin.steps[0]) == 2.0
    update(_batch(1, seed=4), 0.9, True, False, 0.0, 0.0, MAX_NORM)
    assert all(th.equal(a, b) for a, b in zip(q.parameters(), twin.q.parameters(), strict=True))


def test_each_call_takes_its_own_discount_and_batch_size() -> None:
    """One update object, steps at gamma 0.9 and batch 7, then 0.5, then batches 5 and 2 (as
    many rows as two actions: nothing takes the batch for the actions): each is autograd's at
    its own discount and size, nothing carried over from the call before."""
    update, q, target = _update(1)
    for gamma, size, seed in ((0.9, 7, 1), (0.5, 7, 2), (0.5, 5, 3), (0.5, 2, 4)):
        batch = _batch(1, b=size, seed=seed)
        params = [p[0].detach().clone().requires_grad_() for p in q.parameters()]
        with th.no_grad():
            next_q = _mlp([p[0] for p in target.parameters()], batch.next_obs[0]).max(1).values
            y = batch.rewards[0, :, 0] + (1 - batch.dones[0, :, 0]) * (gamma * next_q)
        chosen = _mlp(params, batch.obs[0]).gather(1, batch.actions[0])[:, 0]
        loss = th.nn.functional.smooth_l1_loss(chosen, y)
        loss.backward()
        losses, _ = update(batch, gamma, True, False, 0.0, 0.0, 1e9)
        assert losses[0] == pytest.approx(float(loss.detach()) * size, rel=1e-5)
        for got, p in zip(update.grads, params, strict=True):
            th.testing.assert_close(th.from_numpy(got), p.grad, rtol=1e-5, atol=1e-7)
