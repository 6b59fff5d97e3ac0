"""A one-hidden-layer perceptron in NumPy, trained by Adam on mean squared error.

The GRAIL-family networks are tiny (tens of inputs, one hidden layer) and are queried on 32
candidates per step: in NumPy a forward pass is a few microseconds, where a deep-learning
framework spends tens of microseconds per call in dispatch. Training is batched (a few
gradient steps at the end of a trial), so hand-written backpropagation is enough, and the
whole state (weights, Adam moments) is plain arrays that pickle and reload exactly.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

Output = Literal["linear", "sigmoid"]
#: Adam's moment decays and denominator offset (its defaults)
BETA1, BETA2, EPS = 0.9, 0.999, 1e-8


class MLP:
    """``x -> out(W2 tanh(W1 x + b1) + b2)``, fitted by Adam on mean squared error.

    ``members`` independent networks of the same shape share one set of arrays (the first
    axis of every parameter), so that a batch of worlds, each running a different skill, is
    evaluated in one batched product; each member is trained on its own.

    Paper: e-MDB utility models (Romero, Duro et al.): one hidden layer, sigmoid output, MSE,
    Adam.

    :param n_in: input size.
    :param n_hidden: hidden units (tanh).
    :param n_out: output size.
    :param output: ``sigmoid`` (values in [0, 1], utility models) or ``linear``.
    :param lr: Adam learning rate.
    :param rng: draws the initial weights (Glorot uniform).
    :param members: how many independent networks.
    """

    def __init__(
        self,
        n_in: int,
        n_hidden: int,
        n_out: int,
        output: Output,
        lr: float,
        rng: np.random.Generator,
        members: int = 1,
    ) -> None:
        def glorot(fan_in: int, fan_out: int) -> np.ndarray:
            limit = np.sqrt(6.0 / (fan_in + fan_out))
            return rng.uniform(-limit, limit, size=(members, fan_in, fan_out))

        self.params = [
            glorot(n_in, n_hidden),
            np.zeros((members, n_hidden)),
            glorot(n_hidden, n_out),
            np.zeros((members, n_out)),
        ]
        self.output = output
        self.lr = lr
        self._m = [np.zeros_like(p) for p in self.params]
        self._v = [np.zeros_like(p) for p in self.params]
        self.updates = np.zeros(members, dtype=np.int64)

    def _out(self, z: np.ndarray) -> np.ndarray:
        return 1.0 / (1.0 + np.exp(-z)) if self.output == "sigmoid" else z

    def __call__(self, x: np.ndarray, member: int = 0) -> np.ndarray:
        """Outputs ``(..., n_out)`` of network ``member`` for inputs ``(..., n_in)``.

        :param x: inputs.
        :param member: which network.
        """
        w1, b1, w2, b2 = (p[member] for p in self.params)
        return self._out(np.tanh(x @ w1 + b1) @ w2 + b2)

    def forward(self, x: np.ndarray, members: np.ndarray) -> np.ndarray:
        """Outputs ``(B, C, n_out)`` for inputs ``(B, C, n_in)``, row b by ``members[b]``.

        :param x: inputs.
        :param members: ``(B,)`` the network of each row.
        """
        w1, b1, w2, b2 = (p[members] for p in self.params)
        h = np.tanh(np.matmul(x, w1) + b1[:, None, :])
        return self._out(np.matmul(h, w2) + b2[:, None, :])

    def fit_batch(
        self, x: np.ndarray, y: np.ndarray, member: int = 0, weight: np.ndarray | None = None
    ) -> float:
        """One Adam step of network ``member`` on the (optionally weighted) mean squared
        error; returns the loss.

        :param x: ``(B, n_in)`` inputs.
        :param y: ``(B, n_out)`` targets.
        :param member: which network.
        :param weight: ``(B,)`` per-sample weights, or ``None`` for 1.
        """
        w1, b1, w2, b2 = (p[member] for p in self.params)
        h = np.tanh(x @ w1 + b1)
        out = self._out(h @ w2 + b2)
        err = out - y
        if weight is not None:
            err = err * weight[:, None]
        loss = float(np.mean(err * (out - y)))
        grad = 2.0 * err / err.size
        if self.output == "sigmoid":
            grad = grad * out * (1.0 - out)
        grad_h = (grad @ w2.T) * (1.0 - h * h)
        grads = [x.T @ grad_h, grad_h.sum(0), h.T @ grad, grad.sum(0)]
        scale = self.adam_step(member)
        for k, g in enumerate(grads):
            m, v = self._m[k][member], self._v[k][member]  # views: updated in place
            m *= BETA1
            m += (1.0 - BETA1) * g
            v *= BETA2
            v += (1.0 - BETA2) * g * g
            self.params[k][member] -= scale * m / (np.sqrt(v) + EPS)
        return loss

    def adam_step(self, member: int) -> float:
        """Count one more update of network ``member`` and return Adam's bias-corrected step
        size for it.

        :param member: which network.
        """
        self.updates[member] += 1
        return float(adam_step_sizes(self.lr, int(self.updates[member]) + 1)[-1])

    def adam_steps(self, member: int, count: int) -> np.ndarray:
        """:meth:`adam_step` ``count`` times, the step sizes as an array (one slice of a
        shared table instead of ``count`` Python calls).

        :param member: which network.
        :param count: how many updates.
        """
        first = int(self.updates[member]) + 1
        self.updates[member] += count
        return adam_step_sizes(self.lr, first + count)[first:]


#: step sizes by learning rate, index ``t`` for the ``t``-th update (grown on demand)
_STEP_SIZES: dict[float, np.ndarray] = {}


def adam_step_sizes(lr: float, stop: int) -> np.ndarray:
    """Adam's bias-corrected step sizes ``lr sqrt(1 - beta2^t) / (1 - beta1^t)`` for
    ``t < stop`` (index 0 unused), each computed by that scalar formula, once per ``lr``.

    :param lr: the learning rate.
    :param stop: one past the last ``t`` needed.
    """
    table = _STEP_SIZES.get(lr)
    if table is None or len(table) < stop:
        size = max(stop, 2 * (0 if table is None else len(table)), 1024)
        table = np.array(
            [np.nan] + [lr * np.sqrt(1.0 - BETA2**t) / (1.0 - BETA1**t) for t in range(1, size)]
        )
        table.flags.writeable = False
        _STEP_SIZES[lr] = table
    return table[:stop]
