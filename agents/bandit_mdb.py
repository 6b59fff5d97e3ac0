"""Bandit-MDB: a bandit goal selector on competence improvement over e-MDB skills that see
the lit vector, so each skill must learn to press its goal's preconditions itself."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pydantic import Field

from .base import Params, TaskView
from .grail import GrailParams, UtilitySystem
from .selectors import Bandit, BanditParams


class BanditMDBParams(GrailParams):
    """Bandit-MDB's goal selector (the skills and competence are the shared parts)."""

    goal_selector: BanditParams = Field(
        default_factory=BanditParams,
        description="bandit over goals, rewarded by the executed goal's competence improvement",
    )


class BanditMDB(UtilitySystem):
    """Bandit-MDB: e-MDB (Romero, Duro et al. 2020) with a competence-improvement bandit.

    The interdependencies are handled inside the skills: the utility model of ``g`` sees the
    lit vector, and its traces (the last L perceptions before g lit) include the presses of
    g's preconditions made within the same trial.

    Paper: Romero et al., "Autonomous open-ended learning of tasks with non-stationary
    interdependencies", sections 3 and 4.1 (Bandit-MDB).

    :param task: the buttons and world geometry.
    :param params: :class:`BanditMDBParams`.
    :param seed: training seed.
    """

    Params: ClassVar[type[Params]] = BanditMDBParams
    params: BanditMDBParams
    context: ClassVar[bool] = True

    def __init__(self, task: TaskView, params: BanditMDBParams, seed: int) -> None:
        super().__init__(task, params, seed)
        self.bandit = Bandit(self.n, self.params.goal_selector)

    def select_goal(self, lit: np.ndarray) -> int:
        self.start_trial()
        return self.bandit.select(self.rng)

    def end_trial(self, goal: int, success: bool, lit_before: np.ndarray, lit: np.ndarray) -> None:
        super().end_trial(goal, success, lit_before, lit)
        self.bandit.update(goal, self.motivation(goal))

    def scalars(self) -> dict[str, float]:
        out = super().scalars()
        for g, name in enumerate(self.task.names):
            out[f"values/{name}"] = float(self.bandit.values[g])
        return out
