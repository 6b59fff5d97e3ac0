"""The learned world model: next distances from current distances and a displacement."""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from . import kernels
from .base import MAX_SIZE
from .mlp import MLP


class WorldModelParams(BaseModel):
    """The forward model shared by a system's skills."""

    model_config = ConfigDict(extra="forbid")

    hidden: int = Field(
        default=32, gt=0, le=MAX_SIZE, description="hidden tanh units (our choice, speed)"
    )
    lr: float = Field(default=3e-3, gt=0, description="Adam learning rate")
    buffer: int = Field(default=20000, gt=0, description="transitions kept for replay")
    batch: int = Field(default=64, gt=0, le=MAX_SIZE, description="transitions per gradient step")
    train_steps: int = Field(
        default=4,
        ge=0,
        le=MAX_SIZE,
        description="gradient steps at the end of every training trial",
    )
    distance_scale: float = Field(
        default=0.5, gt=0, description="metres per input unit (distances are divided by it)"
    )


class WorldModel:
    """``d' = d + step * f([d / scale, a])``: the change of every distance after displacement
    ``a``, learned online from every training transition. The lit vector is predicted to stay
    as it is (lit buttons stay lit within an epoch).

    Paper: e-MDB's learned world model, used to evaluate candidate actions by predicting the
    perception they lead to (Romero, Duro et al.).

    :param n: number of buttons.
    :param step_size: metres per unit action (the action's scale, part of the action space).
    :param params: network and training parameters.
    :param rng: initial weights.
    """

    def __init__(
        self, n: int, step_size: float, params: WorldModelParams, rng: np.random.Generator
    ) -> None:
        self.params = params
        self.step_size = step_size
        self.net = MLP(n + 3, params.hidden, n, "linear", params.lr, rng)
        self.inputs = np.zeros((params.buffer, n + 3))
        self.targets = np.zeros((params.buffer, n))
        self.size = 0
        self.writes = 0
        self.loss = float("nan")

    def predict(self, distances: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Predicted next distances ``(B, C, n)`` for candidate actions ``(B, C, 3)``.

        :param distances: ``(B, n)`` current distances.
        :param actions: ``(B, C, 3)`` candidate displacements in ``[-1, 1]``.
        """
        n = distances.shape[1]
        w1, b1, w2, b2 = (p[0] for p in self.net.params)
        # The first layer split in its distance and action parts: the distances are shared
        # by every candidate of a world.
        hd = (distances / self.params.distance_scale) @ w1[:n] + b1
        h = np.tanh(hd[:, None, :] + actions @ w1[n:])
        return distances[:, None, :] + self.step_size * (h @ w2 + b2)

    def add(self, distances: np.ndarray, action: np.ndarray, next_distances: np.ndarray) -> None:
        """Store one transition.

        :param distances: ``(n,)`` before.
        :param action: ``(3,)`` displacement.
        :param next_distances: ``(n,)`` after.
        """
        if (fast := kernels.compiled()) is not None:
            return fast.add_transition(self, distances, action, next_distances)
        i = self.writes % self.params.buffer
        n = len(distances)
        self.inputs[i, :n] = distances / self.params.distance_scale
        self.inputs[i, n:] = action
        self.targets[i] = (next_distances - distances) / self.step_size
        self.writes += 1
        self.size = min(self.size + 1, self.params.buffer)

    def train(self, rng: np.random.Generator) -> None:
        """A few gradient steps on replayed transitions.

        :param rng: draws the batches.
        """
        if (fast := kernels.compiled()) is not None:
            return fast.train_world_model(self, rng)
        if self.size < self.params.batch:
            return
        for _ in range(self.params.train_steps):
            idx = rng.integers(0, self.size, self.params.batch)
            self.loss = self.net.fit_batch(self.inputs[idx], self.targets[idx])
