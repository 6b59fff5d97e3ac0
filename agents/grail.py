"""The body the GRAIL family shares: the competence and intrinsic motivation of every goal,
and skills (utility models over a learned world model here; SB3 policies in
``agents/grail_sb3.py``). A system adds only how it picks goals."""

from __future__ import annotations

from abc import abstractmethod
from typing import ClassVar

import numpy as np
from pydantic import Field

from ..envs.world import ObsMode, Perception
from . import kernels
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


class GrailSystem(Agent):
    """Competence, intrinsic motivation and the selection record of every goal; the skills
    come from a subclass (:class:`UtilitySystem`, or the SB3 skills of
    ``agents/grail_sb3.py``) through the hooks :meth:`_build_skills`, :meth:`act`,
    :meth:`_observe_skill`, :meth:`_train_skill` and :meth:`_skill_scalars`. Systems
    implement :meth:`select_goal` and extend :meth:`end_trial` with their selector's update.

    Paper: the lower levels of M-GRAIL, H-GRAIL and Bandit-MDB: skills and
    competence-improvement intrinsic motivations (GRAIL).

    :param task: the buttons and world geometry (never the graph).
    :param params: the system's parameters (with a ``competence`` field).
    :param seed: seeds every random number drawn in training.
    """

    params: GrailParams
    #: whether skills see the lit vector (Bandit-MDB) or not (M-GRAIL, H-GRAIL).
    context: ClassVar[bool] = False
    uses_torch: ClassVar[bool] = False  # NumPy skills; the SB3 ones say otherwise

    def __init__(self, task: TaskView, params: Params, seed: int) -> None:
        super().__init__(task, params, seed)
        p = self.params
        self._build_skills(task, seed)
        self.competence = Competence(self.n, p.competence.beta, p.competence.window)
        self.activated = np.zeros(self.n, dtype=bool)  # buttons achieved in this trial
        self.recent = np.full(RECENT_TRIALS, -1, dtype=np.int64)
        self.trials = 0

    @abstractmethod
    def _build_skills(self, task: TaskView, seed: int) -> None:
        """Build the skill learner (called first, before the competence is built)."""

    @abstractmethod
    def _observe_skill(
        self,
        goal: int,
        perception: Perception,
        action: np.ndarray,
        next_perception: Perception,
        activated: np.ndarray,
    ) -> None:
        """One training transition of skill ``goal``."""

    @abstractmethod
    def _train_skill(
        self, goal: int, success: bool, lit_before: np.ndarray, lit: np.ndarray
    ) -> None:
        """Skill ``goal``'s trial ended (``success``: its goal was achieved)."""

    def _skill_scalars(self) -> dict[str, float]:
        return {}

    def motivation(self, goal: int) -> float:
        """Intrinsic motivation of ``goal`` from its skill competence.

        :param goal: the goal.
        """
        return motivation(self.competence, goal, self.params.competence.motivation)

    def observe(
        self,
        goal: int,
        perception: Perception,
        action: np.ndarray,
        next_perception: Perception,
        activated: np.ndarray,
    ) -> None:
        self.activated |= activated
        self._observe_skill(goal, perception, action, next_perception, activated)

    def end_trial(self, goal: int, success: bool, lit_before: np.ndarray, lit: np.ndarray) -> None:
        """Train the skill, update competence. Subclasses call this first, then update their
        selectors (``self.activated`` holds the buttons achieved during the trial until the
        next trial starts)."""
        self._train_skill(goal, success, lit_before, lit)
        self.competence.update(goal, success)
        self.recent[self.trials % RECENT_TRIALS] = goal
        self.trials += 1

    def start_trial(self) -> None:
        """Clear the per-trial record (call at the start of :meth:`select_goal`)."""
        self.activated[:] = False

    def scalars(self) -> dict[str, float]:
        out: dict[str, float] = {}
        recent = self.recent[self.recent >= 0]
        for g, name in enumerate(self.task.names):
            out[f"competence/{name}"] = float(self.competence.value[g])
            out[f"motivation/{name}"] = self.motivation(g)
            out[f"frequency/{name}"] = float(np.mean(recent == g)) if len(recent) else 0.0
        out.update(self._skill_scalars())
        return out


class UtilitySystem(GrailSystem):
    """Utility-model skills over a learned world model (the paper's skills).

    Paper: e-MDB utility models (Romero, Duro et al.), as the skills of M-GRAIL, H-GRAIL and
    Bandit-MDB.

    :param task: the buttons and world geometry (never the graph).
    :param params: :class:`GrailParams` or a subclass.
    :param seed: seeds every random number drawn in training.
    """

    perception: ClassVar[ObsMode] = "paper"  # the paper's (d, s): distances and lit state only

    def _build_skills(self, task: TaskView, seed: int) -> None:
        p = self.params
        self.world_model = WorldModel(self.n, task.step_size, p.world_model, self.rng)
        self.skills = UtilitySkills(self.n, self.context, p.skills, self.rng)
        self._inputs: list[np.ndarray] = []

    def act(
        self, goals: np.ndarray, perception: Perception, explore: bool, rng: np.random.Generator
    ) -> np.ndarray:
        return self.skills.act(
            goals, perception.distances, perception.lit, self.world_model, explore, rng
        )

    def act_skipping_idle(
        self,
        goals: np.ndarray,
        perception: Perception,
        explore: bool,
        rng: np.random.Generator,
        idle: np.ndarray,
    ) -> np.ndarray:
        if type(self).act is not UtilitySystem.act:  # a subclass acts otherwise (SB3 skills)
            return self.act(goals, perception, explore, rng)
        return self.skills.act(
            goals, perception.distances, perception.lit, self.world_model, explore, rng, idle
        )

    def _observe_skill(
        self,
        goal: int,
        perception: Perception,
        action: np.ndarray,
        next_perception: Perception,
        activated: np.ndarray,
    ) -> None:
        d, d_next = perception.distances[0], next_perception.distances[0]
        if (fast := kernels.compiled()) is not None:  # the same three steps, one call
            lit = perception.lit[0]
            self._inputs.append(
                fast.observe(self.world_model, self.skills, goal, d, action, d_next, lit)
            )
        else:
            self.world_model.add(d, action, d_next)
            # What the skill evaluates when it plans: the next distances, in the current context.
            self._inputs.append(self.skills.features(d_next, perception.lit[0]))
            self.skills.remember(goal, d_next)
        if self.params.skills.hindsight and activated.any():
            self._learn_in_hindsight(goal, activated)

    def observe_compiled_steps(self, goal: int, inputs: np.ndarray, activated: np.ndarray) -> None:
        """The compiled trial's hook (``harness/compiled_trial.py``): it ran steps of a
        training trial of ``goal`` as :meth:`_observe_skill` would, the world model's and the
        novelty memory's part already done (``agents/compiled.py``, ``observe_kernel``), and
        hands back the rest: the steps' skill ``inputs`` (one row per step) join the trial's,
        and the buttons their last step ``activated`` learn in hindsight."""
        self._inputs.extend(inputs)
        if self.params.skills.hindsight and len(inputs) and activated.any():
            self._learn_in_hindsight(goal, activated)

    def _learn_in_hindsight(self, goal: int, activated: np.ndarray) -> None:
        """Every button but ``goal`` that ``activated`` lights: its skill learns the trial's
        inputs so far as a success."""
        others = activated.copy()
        others[goal] = False  # the running skill learns at the end of its trial
        for b in np.flatnonzero(others):
            self.skills.learn(int(b), np.array(self._inputs), True, self.rng)

    def _train_skill(
        self, goal: int, success: bool, lit_before: np.ndarray, lit: np.ndarray
    ) -> None:
        """Retrain the skill on its new trace, and the world model."""
        if self._inputs:
            self.skills.learn(goal, np.array(self._inputs), success, self.rng)
        self.world_model.train(self.rng)
        self._inputs = []

    def _skill_scalars(self) -> dict[str, float]:
        out: dict[str, float] = {}
        losses = self.skills.loss[~np.isnan(self.skills.loss)]
        if len(losses):
            out["losses/utility"] = float(losses.mean())
        if not np.isnan(self.world_model.loss):
            out["losses/world_model"] = self.world_model.loss
        return out
