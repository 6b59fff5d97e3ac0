"""Competence per goal: an exponential average of the successes of the attempts at it."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from .base import MAX_SIZE


class CompetenceParams(BaseModel):
    """How competence is tracked and how it becomes intrinsic motivation."""

    model_config = ConfigDict(extra="forbid")

    beta: float = Field(
        default=0.1, gt=0, le=1, description="competence step: C_g <- C_g + beta (success - C_g)"
    )
    window: int = Field(
        default=10,
        gt=0,
        le=MAX_SIZE,
        description="attempts between the two competences whose change is IM",
    )
    motivation: Literal["absolute", "positive"] = Field(
        default="absolute",
        description="IM = |C_g(now) - C_g(window attempts ago)| (absolute: a drop draws "
        "attention back) or its positive part",
    )


class Competence:
    """``C_g <- C_g + beta (success - C_g)`` after every attempt at g, with the values of the
    last ``window`` attempts kept so that the change over the window can be read.

    Paper: the competence predictor of the GRAIL lineage (Santucci et al. 2016; Mannella,
    Santucci et al. 2018).

    :param n: number of goals.
    :param beta: step size of the exponential average.
    :param window: how many past values to keep per goal.
    """

    def __init__(self, n: int, beta: float, window: int) -> None:
        self.beta = beta
        self.window = window
        self.value = np.zeros(n)
        self.attempts = np.zeros(n, dtype=np.int64)
        # history[g, k % window] is C_g just before attempt k (a ring of the last `window`).
        self.history = np.zeros((n, window))

    def update(self, goal: int, success: bool) -> float:
        """Record an attempt at ``goal``; returns the new ``C_goal``.

        :param goal: the goal attempted.
        :param success: whether it was achieved.
        """
        self.history[goal, self.attempts[goal] % self.window] = self.value[goal]
        self.value[goal] += self.beta * (float(success) - self.value[goal])
        self.attempts[goal] += 1
        return float(self.value[goal])

    def past(self, goal: int) -> float:
        """``C_goal`` as it was ``window`` attempts ago (0, the initial value, before that).

        :param goal: the goal.
        """
        if self.attempts[goal] < self.window:
            return 0.0
        return float(self.history[goal, self.attempts[goal] % self.window])
