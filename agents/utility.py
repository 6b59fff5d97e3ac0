"""Utility-model skills: one small neural value function per goal, trained on traces.

Each skill ``g`` has a utility model ``U_g(perception) in [0, 1]``. When g lights at the end
of a trial, the last L perceptions of the trial form a trace, labelled with utilities rising
exponentially towards the goal; a failed trial gives an anti-trace labelled 0. The skill acts
by sampling candidate displacements, predicting the perception each leads to with the world
model, and taking the best-valued one. Before it has any trace it explores by novelty.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from . import kernels
from .base import MAX_SIZE
from .mlp import MLP
from .world_model import WorldModel


class UtilityParams(BaseModel):
    """The utility-model skill learner."""

    model_config = ConfigDict(extra="forbid")

    hidden: int = Field(
        default=32,
        gt=0,
        le=MAX_SIZE,
        description="hidden tanh units (e-MDB: 128; 32 here for speed)",
    )
    lr: float = Field(default=3e-3, gt=0, description="Adam learning rate (e-MDB: 1e-3)")
    trace_length: int = Field(
        default=20, gt=0, le=MAX_SIZE, description="L: perceptions per trace (e-MDB)"
    )
    trace_floor: float = Field(
        default=0.01,
        gt=0,
        le=1,
        description="utility of the oldest perception of a full trace (rising to 1, e-MDB)",
    )
    anti_traces: bool = Field(default=True, description="failed trials train towards 0 (e-MDB)")
    buffer: int = Field(
        default=1000,
        gt=0,
        description="labelled perceptions kept per skill, traces and anti-traces each",
    )
    batch: int = Field(
        default=32, gt=0, le=MAX_SIZE, description="perceptions per gradient step (e-MDB)"
    )
    train_steps: int = Field(
        default=8, ge=0, le=MAX_SIZE, description="gradient steps after every trial of the skill"
    )
    candidates: int = Field(
        default=32, gt=0, le=MAX_SIZE, description="candidate displacements per step"
    )
    selection: Literal["softmax", "argmax"] = Field(
        default="softmax",
        description="choice among candidates while learning (argmax when evaluated)",
    )
    temperature: float = Field(
        default=0.02, gt=0, description="softmax temperature over candidate utilities"
    )
    hindsight: bool = Field(
        default=False,
        description="a button lit while another skill runs also gives its own skill a trace "
        "(r_b = 1 whenever b lights); off as in e-MDB, where only the executed goal learns",
    )
    fallback: Literal["novelty", "random"] = Field(
        default="random",
        description="before a skill has a trace: the candidate leading farthest from the "
        "perceptions seen (e-MDB novelty) or a random one",
    )
    novelty_memory: int = Field(
        default=128,
        gt=0,
        le=MAX_SIZE,
        description="recent perceptions the novelty fallback compares with",
    )
    distance_scale: float = Field(
        default=0.2, gt=0, description="metres per input unit (distances are divided by it)"
    )


class UtilitySkills:
    """One utility-model skill per goal, sharing a world model.

    Paper: e-MDB utility models (Romero, Duro et al. 2019-2020): value functions over
    perception learned from traces, used with a world model to choose actions.

    :param n: number of goals (= buttons).
    :param context: whether the utility models also see the lit vector (Bandit-MDB).
    :param params: network, trace and action-selection parameters.
    :param rng: initial weights.
    """

    def __init__(
        self, n: int, context: bool, params: UtilityParams, rng: np.random.Generator
    ) -> None:
        self.n = n
        self.context = context
        self.params = params
        width = 2 * n if context else n
        self.nets = MLP(width, params.hidden, 1, "sigmoid", params.lr, rng, members=n)
        shape = (n, params.buffer, width)
        self.pos_x, self.pos_y = np.zeros(shape), np.zeros((n, params.buffer))
        self.neg_x = np.zeros(shape)
        self.pos_size = np.zeros(n, dtype=np.int64)
        self.neg_size = np.zeros(n, dtype=np.int64)
        self.pos_writes = np.zeros(n, dtype=np.int64)
        self.neg_writes = np.zeros(n, dtype=np.int64)
        self.seen = np.zeros((n, params.novelty_memory, n))
        self.seen_size = np.zeros(n, dtype=np.int64)
        self.seen_writes = np.zeros(n, dtype=np.int64)
        self.loss = np.full(n, np.nan)

    def features(self, distances: np.ndarray, lit: np.ndarray) -> np.ndarray:
        """Utility-model inputs ``(..., width)``: scaled distances (and the lit vector).

        :param distances: ``(..., n)``.
        :param lit: ``(..., n)`` bool, broadcastable to ``distances``.
        """
        x = distances * (1.0 / self.params.distance_scale)
        if not self.context:
            return x
        return np.concatenate([x, np.broadcast_to(lit, distances.shape)], axis=-1)

    def has_traces(self, goal: int) -> bool:
        """Whether skill ``goal`` has ever reached its goal (so its utility model is used).

        :param goal: the skill.
        """
        return bool(self.pos_size[goal] > 0)

    def act(
        self,
        goals: np.ndarray,
        distances: np.ndarray,
        lit: np.ndarray,
        world_model: WorldModel,
        explore: bool,
        rng: np.random.Generator,
        idle: np.ndarray | None = None,
    ) -> np.ndarray:
        """Actions ``(B, 3)``: for each world, the best-valued of the candidate displacements.

        :param goals: ``(B,)`` the skill running in each world.
        :param distances: ``(B, n)`` current distances.
        :param lit: ``(B, n)`` current lit state.
        :param world_model: predicts the distances each candidate leads to.
        :param explore: softmax (or novelty before traces) when learning; argmax otherwise.
        :param rng: the generator for candidates and choices.
        :param idle: ``(B,)`` bool, worlds whose actions the caller discards: the compiled
            path skips them (with the same draws); this reference path computes them anyway.
        """
        if (fast := kernels.compiled()) is not None:
            return fast.act(self, goals, distances, lit, world_model, explore, rng, idle)
        batch = len(goals)
        cands = rng.uniform(-1.0, 1.0, size=(batch, self.params.candidates, 3))
        predicted = world_model.predict(distances, cands)  # (B, C, n)
        logits = self._logits(goals, predicted, lit)
        if explore and self.params.selection == "softmax":
            values = 1.0 / (1.0 + np.exp(-logits))
            z = np.exp((values - values.max(1, keepdims=True)) / self.params.temperature)
            cdf = np.cumsum(z, axis=1)
            chosen = (cdf < rng.random(batch)[:, None] * cdf[:, -1:]).sum(1)
        else:
            chosen = np.argmax(logits, axis=1)
        for b in np.flatnonzero(self.pos_size[goals] == 0):
            chosen[b] = self._fallback(int(goals[b]), predicted[b], explore, rng)
        return cands[np.arange(batch), chosen]

    def _logits(self, goals: np.ndarray, predicted: np.ndarray, lit: np.ndarray) -> np.ndarray:
        """Pre-sigmoid utilities ``(B, C)`` of the predicted perceptions, each world by its
        skill's model in one batched product (the lit part of the first layer is shared by a
        world's candidates)."""
        n, scale = self.n, 1.0 / self.params.distance_scale
        if len(goals) == 1:  # training: one world, plain 2-D products
            w1, b1, w2, b2 = (p[int(goals[0])] for p in self.nets.params)
            bias = b1 + lit[0] @ w1[n:] if self.context else b1
            return (np.tanh((predicted[0] * scale) @ w1[:n] + bias) @ w2 + b2).T
        w1, b1, w2, b2 = (p[goals] for p in self.nets.params)
        pre = np.matmul(predicted, w1[:, :n]) * scale
        bias = b1 + np.einsum("bn,bnh->bh", lit, w1[:, n:]) if self.context else b1
        return np.matmul(np.tanh(pre + bias[:, None, :]), w2)[..., 0] + b2

    def _fallback(
        self, goal: int, predicted: np.ndarray, explore: bool, rng: np.random.Generator
    ) -> int:
        size = int(self.seen_size[goal])
        if not explore or self.params.fallback == "random" or size == 0:
            return int(rng.integers(len(predicted)))
        seen = self.seen[goal, :size]
        gaps = ((predicted[:, None, :] - seen[None]) ** 2).sum(-1).min(1)
        return int(np.argmax(gaps))

    def remember(self, goal: int, distances: np.ndarray) -> None:
        """Add a perception to the novelty memory of skill ``goal``.

        :param goal: the skill that was running.
        :param distances: ``(n,)`` the distances perceived.
        """
        self.seen[goal, self.seen_writes[goal] % self.params.novelty_memory] = distances
        self.seen_writes[goal] += 1
        self.seen_size[goal] = min(self.seen_size[goal] + 1, self.params.novelty_memory)

    def trace_labels(self, length: int) -> np.ndarray:
        """Utilities of the last ``length`` perceptions of a successful trial (oldest first):
        ``floor^((L-1-k)/(L-1))``, rising exponentially from ``floor`` L-1 steps before the
        goal to 1 at the goal.

        :param length: how many perceptions the trace has (at most L).
        """
        big_l = self.params.trace_length
        steps_before = np.arange(length - 1, -1, -1, dtype=np.float64)
        if big_l == 1:
            return np.ones(length)
        return self.params.trace_floor ** (steps_before / (big_l - 1))

    def learn(self, goal: int, inputs: np.ndarray, success: bool, rng: np.random.Generator) -> None:
        """Store a trial of skill ``goal`` as a trace (success) or anti-trace, then retrain.

        :param goal: the skill.
        :param inputs: ``(T, width)`` the utility-model inputs of the trial, oldest first.
        :param success: whether the goal lit at the end of the trial.
        :param rng: draws the replay batch.
        """
        recent = inputs[-self.params.trace_length :]
        if success:
            self._store(goal, recent, self.trace_labels(len(recent)), positive=True)
        elif self.params.anti_traces:
            self._store(goal, recent, np.zeros(len(recent)), positive=False)
        self.train(goal, rng)

    def _store(self, goal: int, x: np.ndarray, y: np.ndarray, positive: bool) -> None:
        cap = self.params.buffer
        writes = self.pos_writes if positive else self.neg_writes
        sizes = self.pos_size if positive else self.neg_size
        idx = (writes[goal] + np.arange(len(x))) % cap
        if positive:
            self.pos_x[goal, idx] = x
            self.pos_y[goal, idx] = y
        else:
            self.neg_x[goal, idx] = x
        writes[goal] += len(x)
        sizes[goal] = min(sizes[goal] + len(x), cap)

    def train(self, goal: int, rng: np.random.Generator) -> None:
        """A few gradient steps of skill ``goal``'s utility model on balanced replay: half
        trace perceptions, half anti-trace perceptions (when it has any of each).

        :param goal: the skill.
        :param rng: draws the batches.
        """
        if (fast := kernels.compiled()) is not None:
            return fast.train_skill(self, goal, rng)
        pos, neg = int(self.pos_size[goal]), int(self.neg_size[goal])
        if pos == 0:
            return
        half = self.params.batch // 2 if neg else self.params.batch
        for _ in range(self.params.train_steps):
            ip = rng.integers(0, pos, half)
            x, y = self.pos_x[goal, ip], self.pos_y[goal, ip]
            if neg:
                ineg = rng.integers(0, neg, self.params.batch - half)
                x = np.concatenate([x, self.neg_x[goal, ineg]])
                y = np.concatenate([y, np.zeros(len(ineg))])
            self.loss[goal] = self.nets.fit_batch(x, y[:, None], goal)
