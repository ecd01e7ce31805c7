"""The K members' Q-networks as stacked weights: the batched forward (acting and evaluation) and
the dueling head folded into the last layer; the update is ``agents/kernel.py``'s."""

from __future__ import annotations

import torch as th


class StackedQ:
    """K multilayer perceptrons of one architecture with stacked parameters.

    Layer ``l`` of member ``k`` is ``weights[l][k]`` ``(out, in)`` and ``biases[l][k]``
    ``(out, 1)``: an SB3 ``QNetwork``'s ``Linear`` layers in their own layout, ReLU between
    them. Activations run feature-major, ``(K, features, batch)``: with 2 actions the last
    layer is then a ``(2, hidden) @ (hidden, batch)`` product per member, about 2.5 times
    faster on this CPU than ``(batch, hidden) @ (hidden, 2)`` (``docs/speed.md``).
    """

    def __init__(self, weights: list[th.Tensor], biases: list[th.Tensor], dueling: bool = False):
        self.weights = [w.detach().clone().contiguous() for w in weights]
        self.biases = [b.detach().clone().contiguous() for b in biases]
        self.head: list[th.Tensor] | None = None
        if dueling:  # value (K, 1, H), (K, 1, 1) and advantages (K, A, H), (K, A, 1)
            w, b = self.weights[-1], self.biases[-1]
            value = [w.mean(dim=1, keepdim=True), b.mean(dim=1, keepdim=True)]
            self.head = [*value, w.clone(), b.clone()]  # folds back to the same last layer

    @property
    def k(self) -> int:
        return self.weights[0].shape[0]

    def parameters(self) -> list[th.Tensor]:
        """What is trained, layer by layer: weights and biases (with a dueling head, the last
        layer's are the value's weight and bias and the advantages' weight and bias)."""
        pairs = zip(self.weights, self.biases, strict=True)
        flat = [p for pair in pairs for p in pair]
        return flat if self.head is None else flat[:-2] + self.head

    def fold(self) -> None:
        """With a dueling head, the last layer it equals: ``Q = V + A - mean_a A`` is linear
        in the features, so its weight is ``w_V + w_A - mean_a w_A`` (bias alike)."""
        if self.head is None:
            return
        wv, bv, wa, ba = self.head
        with th.no_grad():  # in place: the update's views of the layer stay valid
            self.weights[-1].copy_(wv + wa - wa.mean(dim=1, keepdim=True))
            self.biases[-1].copy_(bv + ba - ba.mean(dim=1, keepdim=True))

    @staticmethod
    def linears(q_net: th.nn.Module) -> list[th.nn.Linear]:
        """The ``Linear`` layers of an SB3 ``QNetwork``, in order."""
        return [m for m in q_net.modules() if isinstance(m, th.nn.Linear)]

    @classmethod
    def of(cls, q_nets: list[th.nn.Module], dueling: bool = False) -> StackedQ:
        """The stack of ``q_nets`` (SB3 ``QNetwork`` instances of one architecture); with
        ``dueling``, a dueling head that starts as their last layer."""
        layers = [cls.linears(q) for q in q_nets]
        depth = len(layers[0])
        weights = [th.stack([m[i].weight.detach() for m in layers]) for i in range(depth)]
        biases = [th.stack([m[i].bias.detach()[:, None] for m in layers]) for i in range(depth)]
        return cls(weights, biases, dueling)

    def activations(self, x: th.Tensor) -> list[th.Tensor]:
        """Every layer's input and the output, feature-major: ``[x^T, h_1, ..., q^T]``, from
        observations ``x`` ``(K, B, D)``; ``q^T`` is ``(K, A, B)``. No autograd graph."""
        self.fold()
        out = [x.transpose(1, 2)]
        last = len(self.weights) - 1
        with th.no_grad():
            for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
                a = th.baddbmm(b, w, out[-1])
                out.append(a.relu_() if i < last else a)  # in place: one tensor fewer
        return out

    def forward(self, x: th.Tensor) -> th.Tensor:
        """Q-values ``(K, B, A)`` of observations ``(K, B, D)``, each member on its own rows."""
        return self.activations(x)[-1].transpose(1, 2)

    __call__ = forward

    def copy_from(self, other: StackedQ, tau: float = 1.0) -> None:
        """Move towards ``other`` by ``tau`` in place: a hard copy at 1 (exactly), else SB3's
        ``polyak_update`` (``mine * (1 - tau) + theirs * tau``)."""
        with th.no_grad():
            for mine, theirs in zip(self.parameters(), other.parameters(), strict=True):
                if tau == 1.0:
                    mine.copy_(theirs)
                else:
                    mine.mul_(1 - tau)
                    th.add(mine, theirs, alpha=tau, out=mine)

    def write(self, k: int, q_net: th.nn.Module) -> None:
        """Member ``k``'s values into ``q_net`` (an SB3 ``QNetwork`` of the architecture; a
        dueling head folded into its last ``Linear``)."""
        self.fold()
        with th.no_grad():
            for m, w, b in zip(self.linears(q_net), self.weights, self.biases, strict=True):
                m.weight.copy_(w[k])
                m.bias.copy_(b[k, :, 0])
