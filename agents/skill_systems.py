"""The GRAIL systems with learnt skills in place of the utility skills: their parameters
(:func:`with_skills`) and the skill hooks filled by a skill learner (:class:`LearntSkillSystem`).
The SB3 skills (``grail_sb3.py``) and the TorchRL skills (``grail_torchrl.py``) are two such
learners."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar, Protocol

import numpy as np
from pydantic import Field, create_model

from ..envs.world import ObsMode, Perception
from .base import Params
from .grail import GrailSystem


def with_skills(
    base: type[Params],
    skills: Any,
    default: Callable[[], Any],
    description: str,
    suffix: str,
    module: str,
) -> type[Params]:
    """``base`` (a GRAIL system's parameters) with ``skills`` in place of the utility skills
    and without the world model they plan with; every other field as in ``base``.

    :param skills: the ``skills`` field's type; ``default`` builds its default.
    :param suffix: the model is named ``<base without Params><suffix>Params``, in ``module``
        (where it must be a module-level name, so that parameters pickle).
    """
    fields: dict[str, Any] = {
        name: (info.annotation, info)
        for name, info in base.model_fields.items()
        if name not in ("skills", "world_model")
    }
    fields["skills"] = (skills, Field(default_factory=default, description=description))
    name = base.__name__.removesuffix("Params") + suffix + "Params"
    model = create_model(name, __base__=Params, __module__=module, **fields)
    return model


class SkillLearner(Protocol):
    """What a learnt-skill system asks of its skill learner."""

    def act(
        self, goals: np.ndarray, perception: Perception, explore: bool, rng: np.random.Generator
    ) -> np.ndarray: ...

    def observe(
        self,
        goal: int,
        perception: Perception,
        action: np.ndarray,
        next_perception: Perception,
        activated: np.ndarray,
    ) -> None: ...

    def end_trial(
        self, goal: int, success: bool, lit_before: np.ndarray, lit: np.ndarray
    ) -> None: ...

    def scalars(self) -> dict[str, float]: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


class LearntSkillSystem(GrailSystem):
    """The skill hooks of :class:`~agents.grail.GrailSystem` filled by a skill learner
    (``self.skills``, built by :meth:`_build_skills`).

    Put before a GRAIL system in the bases: the system keeps its selectors, its skills are
    the learner's policies. They need a direction to the buttons, so these systems perceive
    the ``vector`` perception (distances and 3-D offsets); their selectors still read the
    lit vector only.
    """

    perception: ClassVar[ObsMode] = "vector"
    skills: SkillLearner

    def act(
        self, goals: np.ndarray, perception: Perception, explore: bool, rng: np.random.Generator
    ) -> np.ndarray:
        return self.skills.act(goals, perception, explore, rng)

    def _observe_skill(
        self,
        goal: int,
        perception: Perception,
        action: np.ndarray,
        next_perception: Perception,
        activated: np.ndarray,
    ) -> None:
        self.skills.observe(goal, perception, action, next_perception, activated)

    def _train_skill(
        self, goal: int, success: bool, lit_before: np.ndarray, lit: np.ndarray
    ) -> None:
        self.skills.end_trial(goal, success, lit_before, lit)

    def _skill_scalars(self) -> dict[str, float]:
        return self.skills.scalars()

    def state_dict(self) -> dict[str, Any]:
        skills = self.skills
        del self.skills  # not deep-copied: the learner saves its own state
        try:
            state = super().state_dict()
        finally:
            self.skills = skills
        state["skills"] = skills.state_dict()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        state = dict(state)
        self.skills.load_state_dict(state.pop("skills"))
        super().load_state_dict(state)
