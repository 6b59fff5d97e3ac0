"""Reference systems of the *given skills* track: scripted pressing (:func:`~agents.base.press`)
for every goal, so that only goal discovery and practice allocation are left to learn.

- ``infer_scripted``: infers each goal's preconditions as the intersection of what was lit
  whenever it lit, and chains them on demand (a belief that failed is dropped and re-inferred);
  ``infer_explore_scripted`` also tries a target directly one trial in ten, which is what
  unlearns a changed graph (exp2);
- ``hgrail_scripted``, ``mgrail_scripted``: H-GRAIL's and M-GRAIL's selectors unchanged over
  scripted skills (their own systems, so that the learners' config hashes stay as they were);
- ``random_scripted``: uniform goals over scripted skills, with no curriculum (the floor).

They show how much of the gap between a learner and the oracle is skill learning and how much
is curriculum.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from pydantic import create_model

from ..envs.world import ObsMode, Perception
from .base import Agent, Params, TaskView, press
from .grail import GrailSystem
from .hgrail import HGrail, HGrailParams
from .mgrail import MGrail, MGrailParams


def without_skill_learner(base: type[Params]) -> type[Params]:
    """``base`` (a GRAIL system's parameters) without the skill learner and world model:
    scripted skills have no parameters."""
    fields: dict[str, Any] = {
        name: (info.annotation, info)
        for name, info in base.model_fields.items()
        if name not in ("skills", "world_model")
    }
    name = base.__name__.removesuffix("Params") + "ScriptedParams"
    model = create_model(name, __base__=Params, __module__=__name__, **fields)
    model.__doc__ = f"{base.__doc__} Skills: scripted pressing."
    return model


# Module-level names, so that the parameters (and agents holding them) pickle.
HGrailScriptedParams = without_skill_learner(HGrailParams)
MGrailScriptedParams = without_skill_learner(MGrailParams)


class ScriptedSkillSystem(GrailSystem):
    """The skill hooks of :class:`~agents.grail.GrailSystem` filled by scripted pressing.

    Put before a GRAIL system in the bases (``class HGrailScripted(ScriptedSkillSystem,
    HGrail)``): the system keeps its selectors and competence; its skills learn nothing.
    Pressing needs a direction to the buttons, so these systems perceive the ``vector``
    perception; their selectors still read the lit vector only.

    :param task: the buttons and world geometry (never the graph).
    :param params: the system's parameters (:func:`without_skill_learner`).
    :param seed: seeds every random number drawn in training.
    """

    perception: ClassVar[ObsMode] = "vector"
    scripted_motion: ClassVar[bool] = True

    def _build_skills(self, task: TaskView, seed: int) -> None:
        """Nothing to build: the skills are scripted."""

    def act(
        self, goals: np.ndarray, perception: Perception, explore: bool, rng: np.random.Generator
    ) -> np.ndarray:
        return press(goals, perception, self.task)

    def _observe_skill(
        self,
        goal: int,
        perception: Perception,
        action: np.ndarray,
        next_perception: Perception,
        activated: np.ndarray,
    ) -> None:
        """Scripted skills learn nothing from a transition."""

    def _train_skill(
        self, goal: int, success: bool, lit_before: np.ndarray, lit: np.ndarray
    ) -> None:
        """Scripted skills learn nothing from a trial."""

    def _skill_scalars(self) -> dict[str, float]:
        return {}  # no losses: nothing is trained


class HGrailScripted(ScriptedSkillSystem, HGrail):
    """H-GRAIL (bandit over targets, Q-learning sub-goal selector) over scripted skills.

    Paper: Romero et al., "Autonomous open-ended learning of tasks with non-stationary
    interdependencies", section 2 (H-GRAIL), with the skill level given.
    """

    Params = HGrailScriptedParams


class MGrailScripted(ScriptedSkillSystem, MGrail):
    """M-GRAIL (Q-learning goal selector on competence improvement) over scripted skills; on
    demand it runs the asked goal's skill.

    Paper: Romero et al., sections 2 and 4.1 (M-GRAIL), with the skill level given.
    """

    Params = MGrailScriptedParams


class RandomScripted(Agent):
    """Uniform goal choice over scripted skills; on demand the asked goal's skill alone.

    :param task: the buttons and world geometry.
    :param params: no parameters.
    :param seed: training seed.
    """

    scripted_motion = True
    uses_torch = False

    def select_goal(self, lit: np.ndarray) -> int:
        return int(self.rng.integers(self.n))

    def act(
        self, goals: np.ndarray, perception: Perception, explore: bool, rng: np.random.Generator
    ) -> np.ndarray:
        return press(goals, perception, self.task)


class InferredPreconditions(Agent):
    """Scripted skills and preconditions inferred from successes: goal g's believed
    preconditions are the buttons lit every time g lit (the intersection over its successes).

    Training: a target is drawn uniformly (``self.rng``) among the unlit buttons and pursued
    until it lights or a trial fails; each trial executes the next step of the planned chain
    (:meth:`next_subgoal`). A goal of no success yet is tried directly, so chains are found by
    what happens to be lit; only presses of unlit buttons are learnt from (a lit button
    pressed again, with every button lit, would make its descendants look like needs). A
    goal that fails with all its believed preconditions lit had a wrong belief (scripted
    pressing does not miss): the belief is dropped and re-inferred from the next successes,
    which is how a changed graph is unlearnt.

    :param task: the buttons and world geometry.
    :param params: no parameters.
    :param seed: training seed.
    """

    scripted_motion = True
    uses_torch = False
    #: the probability that a training trial executes its target directly, whatever the
    #: believed preconditions: 0 here (beliefs only shrink by what lights)
    explore: ClassVar[float] = 0.0

    def __init__(self, task: TaskView, params: Params, seed: int) -> None:
        super().__init__(task, params, seed)
        self.needs = np.zeros((self.n, self.n), dtype=bool)  # needs[g, b]: b believed needed
        self.known = np.zeros(self.n, dtype=bool)  # g has lit since its belief was formed
        self.target: int | None = None

    def begin_epoch(self, epoch: int) -> None:
        self.target = None  # the world was reset

    def select_goal(self, lit: np.ndarray) -> int:
        if self.target is None:
            unlit = np.flatnonzero(~lit)
            self.target = int(self.rng.choice(unlit if len(unlit) else np.arange(self.n)))
        if self.explore and self.rng.random() < self.explore:
            return self.target  # tests a belief that may name a precondition no longer needed
        return self.next_subgoal(self.target, lit)

    def current_target(self) -> int | None:
        return self.target

    def end_trial(self, goal: int, success: bool, lit_before: np.ndarray, lit: np.ndarray) -> None:
        if lit_before[goal]:  # pressing a lit button (all were lit) says nothing of its needs
            pass
        elif success:
            seen = lit.copy()
            seen[goal] = False
            self.needs[goal] = self.needs[goal] & seen if self.known[goal] else seen
            self.known[goal] = True
        elif self.known[goal] and not (self.needs[goal] & ~lit_before).any():
            self.known[goal] = False  # its believed preconditions were lit: the belief is wrong
        if not success or (self.target is not None and lit[self.target]):
            self.target = None

    def next_subgoal(self, target: int, lit: np.ndarray) -> int:
        """The first unlit believed precondition of ``target``, followed down to one whose own
        believed preconditions are lit (or unknown); ``target`` when all are lit."""
        goal, visited = target, {target}
        while self.known[goal]:
            missing = [int(b) for b in np.flatnonzero(self.needs[goal] & ~lit) if b not in visited]
            if not missing:
                break
            goal = missing[0]
            visited.add(goal)
        return goal

    def act(
        self, goals: np.ndarray, perception: Perception, explore: bool, rng: np.random.Generator
    ) -> np.ndarray:
        return press(goals, perception, self.task)


class ExploringInferredPreconditions(InferredPreconditions):
    """:class:`InferredPreconditions` that executes a training trial's target directly one
    time in ten, whatever its believed preconditions. Without it a changed graph can lock the
    beliefs: after exp2's change every goal's chain starts at a button that now needs the
    others (red believed a root needs green, which needs blue, which needs cyan, which is
    believed to need red), so nothing lights again; a direct try of cyan lights it, and its
    belief shrinks to what was lit.

    :param task: the buttons and world geometry.
    :param params: no parameters.
    :param seed: training seed.
    """

    explore = 0.1
