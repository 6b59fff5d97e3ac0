"""The body the GRAIL family shares: utility-model skills over a learned world model, and the
competence and intrinsic motivation of every goal. A system adds only how it picks goals."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pydantic import Field

from ..envs.task import Graph
from ..envs.world import Perception
from .base import Agent, Params, TaskView
from .competence import Competence, CompetenceParams
from .motivation import motivation
from .utility import UtilityParams, UtilitySkills
from .world_model import WorldModel, WorldModelParams

#: selections remembered for the ``frequency/<goal>`` scalars (10 epochs of 8 trials).
RECENT_TRIALS = 80


class GrailParams(Params):
    """Parts every GRAIL-family system has."""

    competence: CompetenceParams = Field(
        default_factory=CompetenceParams,
        description="competence per goal and the intrinsic motivation read from it",
    )
    skills: UtilityParams = Field(
        default_factory=UtilityParams, description="the utility-model skill learner"
    )
    world_model: WorldModelParams = Field(
        default_factory=WorldModelParams, description="the world model the skills plan with"
    )


class UtilitySystem(Agent):
    """Skills, world model and competence; subclasses implement :meth:`select_goal` and
    extend :meth:`end_trial` with their selector's update.

    Paper: the two lower levels of M-GRAIL, H-GRAIL and Bandit-MDB: utility-model skills
    (e-MDB) and competence-improvement intrinsic motivations (GRAIL).

    :param task: the buttons and world geometry (never the graph).
    :param params: :class:`GrailParams` or a subclass.
    :param seed: seeds every random number drawn in training.
    """

    params: GrailParams
    #: whether skills see the lit vector (Bandit-MDB) or not (M-GRAIL, H-GRAIL).
    context: ClassVar[bool] = False
    perception = "paper"  # the paper's (d, s): distances and lit state only

    def __init__(self, task: TaskView, params: Params, seed: int) -> None:
        super().__init__(task, params, seed)
        p = self.params
        self.world_model = WorldModel(self.n, task.step_size, p.world_model, self.rng)
        self.skills = UtilitySkills(self.n, self.context, p.skills, self.rng)
        self.competence = Competence(self.n, p.competence.beta, p.competence.window)
        self._inputs: list[np.ndarray] = []
        self.activated = np.zeros(self.n, dtype=bool)  # buttons achieved in this trial
        self.recent = np.full(RECENT_TRIALS, -1, dtype=np.int64)
        self.trials = 0

    def motivation(self, goal: int) -> float:
        """Intrinsic motivation of ``goal`` from its skill competence.

        :param goal: the goal.
        """
        return motivation(self.competence, goal, self.params.competence.motivation)

    def act(
        self, goals: np.ndarray, perception: Perception, explore: bool, rng: np.random.Generator
    ) -> np.ndarray:
        return self.skills.act(
            goals, perception.distances, perception.lit, self.world_model, explore, rng
        )

    def observe(
        self,
        goal: int,
        perception: Perception,
        action: np.ndarray,
        next_perception: Perception,
        activated: np.ndarray,
    ) -> None:
        d, d_next = perception.distances[0], next_perception.distances[0]
        self.world_model.add(d, action, d_next)
        # What the skill evaluates when it plans: the next distances, in the current context.
        self._inputs.append(self.skills.features(d_next, perception.lit[0]))
        self.skills.remember(goal, d_next)
        self.activated |= activated
        if self.params.skills.hindsight and activated.any():
            others = activated.copy()
            others[goal] = False  # the running skill learns at the end of its trial
            for b in np.flatnonzero(others):
                self.skills.learn(int(b), np.array(self._inputs), True, self.rng)

    def end_trial(self, goal: int, success: bool, lit_before: np.ndarray, lit: np.ndarray) -> None:
        """Retrain the skill on its new trace and the world model, update competence.
        Subclasses call this first, then update their selectors (``self.activated`` holds
        the buttons achieved during the trial until the next trial starts)."""
        if self._inputs:
            self.skills.learn(goal, np.array(self._inputs), success, self.rng)
        self.world_model.train(self.rng)
        self.competence.update(goal, success)
        self.recent[self.trials % RECENT_TRIALS] = goal
        self.trials += 1
        self._inputs = []

    def start_trial(self) -> None:
        """Clear the per-trial record (call at the start of :meth:`select_goal`)."""
        self.activated[:] = False

    def scalars(self, graph: Graph) -> dict[str, float]:
        out: dict[str, float] = {}
        recent = self.recent[self.recent >= 0]
        for g, name in enumerate(self.task.names):
            out[f"competence/{name}"] = float(self.competence.value[g])
            out[f"motivation/{name}"] = self.motivation(g)
            out[f"frequency/{name}"] = float(np.mean(recent == g)) if len(recent) else 0.0
        losses = self.skills.loss[~np.isnan(self.skills.loss)]
        if len(losses):
            out["losses/utility"] = float(losses.mean())
        if not np.isnan(self.world_model.loss):
            out["losses/world_model"] = self.world_model.loss
        return out
