"""The ensemble's update as one compiled call: every member's whole DQN step, member after
member, so that a member's activations stay in its core's cache.

``update_members`` runs, for member ``k`` of the stack: the target network's forward on the
next observations (and, for double DQN, the online network's), the online forward on the
observations, the 1-step or n-step target, the Huber (or MSE) loss and DQfD's margin, the
backward pass, the gradient-norm clip over the member's own trained parameters, and Adam;
then member ``k + 1``. The stacked path (``StackedQ``, batched products over all K members)
spilled its ``(K, 1024, 64)`` activations out of the 512 KiB L2 from K = 4 on; here one
member's ``(1024, 64)`` float32 (256 KiB) is written and read while still in cache
(``docs/speed.md``). Products with many terms go to BLAS (numba's ``np.dot``, one thread);
the output layer (A = 2 rows: BLAS serves it badly), bias, ReLU and their gradients are fused.

Layouts are SB3's per member (``StackedQ``'s ``(K, out, in)`` weights and ``(K, out, 1)`` biases,
read and written in place as numpy views); activations run feature-major, ``(features,
batch)``. A member's arithmetic never depends on the others or on K, so it learns bit for bit
the same alone and in any ensemble (``tests/agents/test_ensemble.py``).
"""

from __future__ import annotations

import copy

import numba as nb
import numpy as np
import scipy.linalg.cython_blas  # noqa: F401  (numba's np.dot calls this BLAS)
import torch as th
from numba.typed import List
from threadpoolctl import threadpool_limits

#: LLVM may reorder and contract float operations (reductions vectorise), but never assumes
#: away NaN or infinity, so a diverging run still shows its NaN.
FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}

# one core per worker: the studies already run one process per core
threadpool_limits(limits=1, user_api="blas")

#: a division by zero gives inf or NaN, as numpy's and torch's do, with no branch to raise
#: Python's ``ZeroDivisionError`` inside the loops (that branch keeps LLVM from vectorising)
ERRORS = "numpy"

F32 = np.float32


def _bias_relu(h: np.ndarray, b: np.ndarray) -> None:
    """``h <- relu(h + b)`` in place: ``h`` ``(J, B)``, ``b`` ``(J, 1)``."""
    for j in range(h.shape[0]):
        bj = b[j, 0]
        hj = h[j]
        for t in range(h.shape[1]):
            v = hj[t] + bj
            hj[t] = v if v > 0 else F32(0.0)


def _relu_head(h: np.ndarray, b: np.ndarray, w: np.ndarray, c: np.ndarray, q: np.ndarray):
    """The last hidden layer's bias and ReLU, in place on ``h`` ``(H, B)``, fused with the
    output layer: ``q`` ``(A, B)`` ``= w (A, H) @ h + c (A, 1)``; one pass over ``h`` when
    A = 2 (stop and go)."""
    for a in range(q.shape[0]):
        qa = q[a]
        for t in range(q.shape[1]):
            qa[t] = c[a, 0]
    two = q.shape[0] == 2
    if not two:
        _bias_relu(h, b)
    for j in range(h.shape[0]):
        hj = h[j]
        if two:
            bj, w0, w1, q0, q1 = b[j, 0], w[0, j], w[1, j], q[0], q[1]
            for t in range(h.shape[1]):
                v = hj[t] + bj
                v = v if v > 0 else F32(0.0)
                hj[t] = v
                q0[t] += w0 * v
                q1[t] += w1 * v
            continue
        for a in range(q.shape[0]):
            waj = w[a, j]
            qa = q[a]
            for t in range(q.shape[1]):
                qa[t] += waj * hj[t]


def _head_back(h, w, g, dw, dc, gh, db) -> None:
    """The output layer's backward from ``g`` ``(A, B)`` (the loss's gradient in ``q``):
    ``dw = g @ h^T``, ``dc = g.sum(1)``, and the last hidden layer's ``gh = (w^T @ g) *
    (h > 0)`` ``(H, B)`` with its bias gradient ``db = gh.sum(1)``; one pass over ``h`` per
    hidden unit when A = 2."""
    for a in range(g.shape[0]):
        s = F32(0.0)
        for t in range(g.shape[1]):
            s += g[a, t]
        dc[a, 0] = s
    two = g.shape[0] == 2
    for j in range(h.shape[0]):
        hj = h[j]
        ghj = gh[j]
        if two:
            w0, w1, g0, g1 = w[0, j], w[1, j], g[0], g[1]
            s, d0, d1 = F32(0.0), F32(0.0), F32(0.0)
            for t in range(g.shape[1]):
                x = hj[t]
                d0 += g0[t] * x
                d1 += g1[t] * x
                v = w0 * g0[t] + w1 * g1[t]
                v = v if x > 0 else F32(0.0)
                ghj[t] = v
                s += v
            dw[0, j], dw[1, j], db[j, 0] = d0, d1, s
            continue
        for a in range(g.shape[0]):
            ga = g[a]
            s = F32(0.0)
            for t in range(g.shape[1]):
                s += ga[t] * hj[t]
            dw[a, j] = s
        for t in range(g.shape[1]):
            ghj[t] = 0.0
        for a in range(g.shape[0]):
            waj = w[a, j]
            ga = g[a]
            for t in range(g.shape[1]):
                ghj[t] += waj * ga[t]
    if not two:
        _mask_rowsum(gh, h, db)


def _mask_rowsum(g: np.ndarray, h: np.ndarray, db: np.ndarray) -> None:
    """ReLU's gradient in place, ``g <- g * (h > 0)``, and ``db = g.sum(1)``."""
    for j in range(g.shape[0]):
        gj = g[j]
        hj = h[j]
        s = F32(0.0)
        for t in range(g.shape[1]):
            v = gj[t] if hj[t] > 0 else F32(0.0)
            gj[t] = v
            s += v
        db[j, 0] = s


def _forward(ws, bs, k: int, x: np.ndarray, acts) -> np.ndarray:
    """Member ``k``'s Q-values ``(A, B)`` of observations ``x`` ``(B, D)``, every layer's
    input kept in ``acts`` (``acts[0]`` is ``x^T``; the last entry holds ``q``)."""
    a0 = acts[0]
    for t in range(x.shape[0]):
        for i in range(x.shape[1]):
            a0[i, t] = x[t, i]
    last = len(ws) - 1
    for layer in range(last):
        np.dot(ws[layer][k], acts[layer], acts[layer + 1])
        if layer < last - 1:
            _bias_relu(acts[layer + 1], bs[layer][k])
        else:
            _relu_head(acts[layer + 1], bs[layer][k], ws[last][k], bs[last][k], acts[last + 1])
    return acts[last + 1]


def _loss_gradient(q, next_q, actions, rewards, dones, discounts, demo, huber, margin, weight, g):
    """The member's summed loss and its gradient in ``q`` ``(A, B)`` into ``g``: the target
    ``r + (1 - done) * (discount * next_q)``, Huber (beta 1) or squared error, averaged over
    the batch, plus DQfD's margin ``max_a [q_a + margin (a != a_E)] - q_{a_E}`` times
    ``weight`` on demonstration rows (``demo`` 1)."""
    n = q.shape[1]
    total = 0.0
    for a in range(q.shape[0]):
        for t in range(n):
            g[a, t] = 0.0
    for t in range(n):
        act = actions[t, 0]
        target = rewards[t, 0] + (F32(1.0) - dones[t, 0]) * (discounts[t, 0] * next_q[t])
        error = q[act, t] - target
        if huber:
            size = abs(error)
            total += 0.5 * error * error if size < 1 else size - 0.5
            slope = min(max(error, F32(-1.0)), F32(1.0))
        else:
            total += error * error
            slope = F32(2.0) * error
        g[act, t] += slope / n
        if weight and demo[t, 0]:
            top, best = 0, -np.inf
            for a in range(q.shape[0]):
                raised = q[a, t] + (margin if a != act else F32(0.0))
                if raised > best:
                    top, best = a, raised
            total += (best - q[act, t]) * demo[t, 0] * weight
            step = demo[t, 0] * weight / n
            g[top, t] += step
            g[act, t] -= step
    return total


def _backward(ws, k: int, acts, grad_q, outs, fgrads) -> None:
    """Member ``k``'s gradients of every layer into ``fgrads`` (weight, bias per layer) from
    ``grad_q`` ``(A, B)``, with ``outs[l]`` the gradient at layer ``l``'s output."""
    last = len(ws) - 1
    _head_back(
        acts[last],
        ws[last][k],
        grad_q,
        fgrads[2 * last],
        fgrads[2 * last + 1],
        outs[last - 1],
        fgrads[2 * last - 1],
    )
    for layer in range(last - 1, -1, -1):
        np.dot(outs[layer], acts[layer].T, fgrads[2 * layer])
        if layer:
            np.dot(ws[layer][k].T, outs[layer], outs[layer - 1])
            _mask_rowsum(outs[layer - 1], acts[layer], fgrads[2 * layer - 1])


def update_members(state, scratch, batch, head: bool, settings) -> tuple:
    """One DQN step of every member in place; returns each member's summed loss and its
    gradient norm before the clip, both ``(K,)``. The scratch's gradients keep the last
    member's, clipped.

    ``state``: the online network's stacked weights and biases, the target's, what is trained
    (the layers, or with a dueling ``head`` the hidden layers and the head's value and
    advantage weight and bias) and Adam's two moments of each; ``scratch``: one member's
    layer gradients (and, with a ``head``, the trained parameters' gradients, sharing the
    hidden layers'), its online and target activations and the gradients at each layer's
    output; ``batch``: observations, next observations, actions, rewards, dones, discounts and
    the demonstration flags, each ``(K, B, ...)``. ``settings``: ``[huber, double, margin,
    weight, max_norm, lr, beta1, beta2, eps, step]`` with ``step`` Adam's count after this
    step. (``state`` and ``scratch`` are typed lists of typed lists: one cheap argument each.)"""
    ws, bs, tws, tbs, params = state[0], state[1], state[2], state[3], state[4]
    avgs, sqs = state[5], state[6]
    obs, next_obs, actions, rewards, dones, discounts, demo = batch
    fgrads, heads, acts, target_acts, outs = (
        scratch[0],
        scratch[1],
        scratch[2],
        scratch[3],
        scratch[4],
    )
    huber, double, margin, weight = settings[0] > 0, settings[1] > 0, F32(settings[2]), settings[3]
    beta1, beta2, eps = settings[6], settings[7], settings[8]
    step_size = settings[5] / (1.0 - beta1 ** settings[9])
    root2 = np.sqrt(1.0 - beta2 ** settings[9])
    losses, norms = np.zeros(obs.shape[0]), np.zeros(obs.shape[0])
    next_q = np.empty(obs.shape[1], np.float32)
    last = len(ws) - 1
    grads = heads if head else fgrads
    for k in range(obs.shape[0]):
        values = _forward(tws, tbs, k, next_obs[k], target_acts)
        picks = _forward(ws, bs, k, next_obs[k], acts) if double else values
        _next_values(values, picks, next_q)
        q = _forward(ws, bs, k, obs[k], acts)
        member = (actions[k], rewards[k], dones[k], discounts[k], demo[k])
        losses[k] = _loss_gradient(q, next_q, *member, huber, margin, weight, outs[last])
        _backward(ws, k, acts, outs[last], outs, fgrads)
        if head:
            _through_head(fgrads, heads, last)
        norms[k] = _clip(grads, settings[4])
        for i in range(len(params)):
            _adam(
                params[i][k], avgs[i][k], sqs[i][k], grads[i], beta1, beta2, step_size, root2, eps
            )
    return losses, norms


def _next_values(values: np.ndarray, picks: np.ndarray, out: np.ndarray) -> None:
    """The next state's value per transition into ``out`` ``(B,)``: ``values`` ``(A, B)`` at
    the action with the largest ``picks`` (the first of ties, as torch's ``argmax``); SB3's
    max when ``picks`` is ``values``, double DQN's when it is the online network's."""
    for t in range(values.shape[1]):
        pick = 0
        for a in range(picks.shape[0]):
            if picks[a, t] > picks[pick, t]:
                pick = a
        out[t] = values[pick, t]


def _through_head(fgrads, heads, last: int) -> None:
    """A dueling head's gradients through the fold from the folded layer's (``fgrads``' last
    two): the value's sums the actions', the advantages' are centred over the actions."""
    for part in range(2):
        full, value, adv = (
            fgrads[2 * last + part],
            heads[2 * last + part],
            heads[2 * last + 2 + part],
        )
        for c in range(full.shape[1]):
            s = F32(0.0)
            for a in range(full.shape[0]):
                s += full[a, c]
            value[0, c] = s
            mean = s / full.shape[0]
            for a in range(full.shape[0]):
                adv[a, c] = full[a, c] - mean


def _clip(grads, max_norm: float) -> float:
    """``torch.nn.utils.clip_grad_norm_`` of one member's ``grads`` in place; returns the norm
    before: the gradients scaled by ``min(1, max_norm / (norm + 1e-6))``."""
    total = F32(0.0)
    for g in grads:
        flat = g.reshape(-1)
        for i in range(flat.size):
            total += flat[i] * flat[i]
    norm = np.sqrt(total)
    scale = F32(min(1.0, max_norm / (norm + 1e-6)))
    if scale < 1:
        for g in grads:
            flat = g.reshape(-1)
            for i in range(flat.size):
                flat[i] *= scale
    return norm


def _adam(p, m, v, g, beta1, beta2, step_size, root2, eps) -> None:
    """Adam on one member's parameter ``p`` with its (clipped) gradient ``g``."""
    b1, b2 = F32(beta1), F32(beta2)
    c1, c2 = F32(1.0 - beta1), F32(1.0 - beta2)
    lr_t, root, e = F32(step_size), F32(root2), F32(eps)
    fp, fm, fv, fg = p.reshape(-1), m.reshape(-1), v.reshape(-1), g.reshape(-1)
    for i in range(fp.size):
        grad = fg[i]
        fm[i] = b1 * fm[i] + c1 * grad
        fv[i] = b2 * fv[i] + c2 * grad * grad
        fp[i] -= lr_t * fm[i] / (np.sqrt(fv[i]) / root + e)


#: the compiled functions, defined as plain Python above and compiled here (with
#: ``NUMBA_DISABLE_JIT=1`` they run as written: how the mutation run reaches them)
KERNELS = (
    "_bias_relu",
    "_relu_head",
    "_head_back",
    "_mask_rowsum",
    "_forward",
    "_loss_gradient",
    "_backward",
    "_next_values",
    "_through_head",
    "_clip",
    "_adam",
    "update_members",
)
for _name in KERNELS:
    globals()[_name] = nb.njit(fastmath=FASTMATH, error_model=ERRORS, cache=True)(globals()[_name])


def typed(arrays: list[np.ndarray]) -> List:
    """A numba typed list of same-rank float32 arrays (what the kernels take)."""
    out = List()
    for a in arrays:
        out.append(a)
    return out


class MemberUpdate:
    """``update_members`` bound to one ensemble's stacked networks and Adam: numpy views of
    their tensors (updated in place, so the torch side sees every step) and one member's
    scratch. A deep copy binds to the copied networks and Adam.

    Args:
        q, target: the online and target ``StackedQ`` (a dueling head folds in place).
        adam: the stacked Adam (its state is created here if fresh, as torch would).
    """

    def __init__(self, q, target, adam) -> None:
        self.q, self.target, self.adam = q, target, adam
        self.params = q.parameters()
        for p in self.params:
            if p not in adam.state:
                adam.state[p] = {
                    "step": th.tensor(0.0),
                    "exp_avg": th.zeros_like(p, memory_format=th.contiguous_format),
                    "exp_avg_sq": th.zeros_like(p, memory_format=th.contiguous_format),
                }
        state = [adam.state[p] for p in self.params]
        tensors = [q.weights, q.biases, target.weights, target.biases, self.params]
        tensors += [[s["exp_avg"] for s in state], [s["exp_avg_sq"] for s in state]]
        self.state = typed([typed([t.numpy() for t in ts]) for ts in tensors])
        self.steps = [s["step"] for s in state]
        shapes = [(w.shape[1], w.shape[2]) for w in q.weights]
        self.grads = typed([np.zeros(s, F32) for shape in shapes for s in (shape, (shape[0], 1))])
        self.heads = self.grads
        if q.head is not None:  # the hidden layers' gradients shared, the head's own
            own = [np.zeros(h.shape[1:], F32) for h in q.head]
            self.heads = typed([*list(self.grads)[: len(self.grads) - 2], *own])
        self.scratch: dict[int, List] = {}
        self.constants: dict[tuple, np.ndarray] = {}

    def __deepcopy__(self, memo: dict) -> MemberUpdate:
        return MemberUpdate(*(copy.deepcopy(x, memo) for x in (self.q, self.target, self.adam)))

    def _scratch(self, batch: int) -> List:
        """One member's gradients, activations (online, target) and layer-output gradients at
        ``batch``, as ``update_members`` takes them."""
        if batch not in self.scratch:
            w = self.q.weights
            sizes = [w[0].shape[2], *(x.shape[1] for x in w)]
            acts = [typed([np.zeros((s, batch), F32) for s in sizes]) for _ in range(2)]
            outs = typed([np.zeros((s, batch), F32) for s in sizes[1:]])
            self.scratch[batch] = typed([self.grads, self.heads, *acts, outs])
        return self.scratch[batch]

    def __call__(
        self,
        batch,
        gamma: float,
        huber: bool,
        double: bool,
        margin: float,
        margin_weight: float,
        max_norm: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """One step of every member on its own rows of ``batch`` (``replay.Batch``): Huber
        loss (else squared error), double DQN's target or SB3's, DQfD's ``margin`` weighted
        ``margin_weight`` on demonstrations (0: off), each member's gradient clipped to
        ``max_norm``. Returns the members' summed losses and gradient norms before the clip,
        ``(K,)``."""
        head = self.q.head is not None
        if head:
            self.q.fold()
            self.target.fold()
        obs = batch.obs.numpy()
        k, b = obs.shape[:2]
        group = self.adam.param_groups[0]
        step = float(self.steps[0]) + 1
        for s in self.steps:
            s.fill_(step)
        if batch.discounts is None:  # the 1-step discount in every row
            discounts = self._filled(k, b, gamma)
        else:
            discounts = batch.discounts.numpy()
        demo = self._filled(k, b, 0.0) if batch.demo is None else batch.demo.numpy()
        weight = margin_weight if batch.demo is not None else 0.0
        beta1, beta2 = group["betas"]
        loss = (float(huber), float(double), margin, weight, max_norm)
        settings = np.array((*loss, group["lr"], beta1, beta2, group["eps"], step))
        tensors = (batch.next_obs, batch.actions, batch.rewards, batch.dones)
        data = (obs, *(t.numpy() for t in tensors), discounts, demo)
        return update_members(self.state, self._scratch(b), data, head, settings)

    def _filled(self, k: int, b: int, value: float) -> np.ndarray:
        """A ``(k, b, 1)`` float32 array of ``value``, made once (the kernel only reads it)."""
        key = (k, b, value)
        if key not in self.constants:
            self.constants[key] = np.full((k, b, 1), value, F32)
        return self.constants[key]
