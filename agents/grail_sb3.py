"""The GRAIL systems over SB3 skills: H-GRAIL, M-GRAIL (and its greedy chain) and Bandit-MDB
with their selectors unchanged and each goal's skill an SB3 policy (``agents/sb3_skills.py``).

Each is its own system with its own parameters (the ``skills`` field is the SB3 one and there
is no world model), so the utility-skill systems and every existing config hash stay as they
were.
"""

from __future__ import annotations

from typing import Any, ClassVar, cast

import numpy as np
from pydantic import Field, create_model

from ..envs.world import ObsMode, Perception
from .bandit_mdb import BanditMDB, BanditMDBParams
from .base import Params, TaskView
from .grail import GrailSystem
from .hgrail import HGrail, HGrailParams
from .mgrail import MGrail, MGrailGreedyChain, MGrailParams
from .sb3_skills import PPOSkillParams, SACSkillParams, SB3SkillParams, SB3Skills


def with_sb3_skills(base: type[Params]) -> type[Params]:
    """``base`` (a GRAIL system's parameters) with SB3 skills in place of the utility skills
    and without the world model they plan with; every other field as in ``base``."""
    fields: dict[str, Any] = {
        name: (info.annotation, info)
        for name, info in base.model_fields.items()
        if name not in ("skills", "world_model")
    }
    fields["skills"] = (
        SB3SkillParams,
        Field(
            default_factory=SACSkillParams,
            description="the SB3 skill learner: {kind: sac, ...} (SAC+HER) or {kind: ppo, ...}",
        ),
    )
    name = base.__name__.removesuffix("Params") + "SB3Params"
    model = create_model(name, __base__=Params, __module__=__name__, **fields)
    model.__doc__ = f"{base.__doc__} Skills: one goal-conditioned SB3 model."
    return model


# Module-level names, so that the parameters (and agents holding them) pickle.
HGrailSB3Params = with_sb3_skills(HGrailParams)
MGrailSB3Params = with_sb3_skills(MGrailParams)
BanditMDBSB3Params = with_sb3_skills(BanditMDBParams)


class SB3SkillSystem(GrailSystem):
    """The skill hooks of :class:`~agents.grail.GrailSystem` filled by :class:`SB3Skills`.

    Put before a GRAIL system in the bases (``class HGrailSB3(SB3SkillSystem, HGrail)``): the
    system keeps its selectors, its skills are SB3 policies. The policies need a direction
    to the buttons, so these systems perceive the ``vector`` perception (distances and 3-D
    offsets); their selectors still read the lit vector only.

    Paper: the GRAIL systems' skill level, with SB3's SAC (Haarnoja et al. 2018) and HER
    (Andrychowicz et al. 2017) in place of e-MDB's utility models.

    :param task: the buttons and world geometry (never the graph).
    :param params: the system's parameters (:func:`with_sb3_skills`).
    :param seed: seeds every random number drawn in training (and the SB3 model).
    """

    perception: ClassVar[ObsMode] = "vector"
    uses_torch: ClassVar[bool] = True
    skills: SB3Skills

    def _build_skills(self, task: TaskView, seed: int) -> None:
        # self.params is a with_sb3_skills model (built at run time), whose skills are SB3's.
        skill_params = cast("SACSkillParams | PPOSkillParams", self.params.skills)
        self.skills = SB3Skills(task, skill_params, self.context, seed)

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
        del self.skills  # not deep-copied: the SB3 model saves its own state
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


# SB3 skills replace the utility skills the system inherits.
class HGrailSB3(SB3SkillSystem, HGrail):  # type: ignore[misc]
    """H-GRAIL (bandit over targets, Q-learning sub-goal selector) over context-free SB3
    skills.

    Paper: Romero et al., "Autonomous open-ended learning of tasks with non-stationary
    interdependencies", section 2 (H-GRAIL), with SB3 skills.
    """

    Params = HGrailSB3Params


# SB3 skills replace the utility skills the system inherits.
class MGrailSB3(SB3SkillSystem, MGrail):  # type: ignore[misc]
    """M-GRAIL (Q-learning goal selector on competence improvement) over context-free SB3
    skills; on demand it runs the asked goal's skill.

    Paper: Romero et al., sections 2 and 4.1 (M-GRAIL), with SB3 skills.
    """

    Params = MGrailSB3Params


# SB3 skills replace the utility skills the system inherits.
class MGrailChainSB3(SB3SkillSystem, MGrailGreedyChain):  # type: ignore[misc]
    """M-GRAIL over SB3 skills that chains greedily on its own Q-values on demand
    (:class:`~agents.mgrail.MGrailGreedyChain`).

    Paper: Romero et al., section 2 (M-GRAIL), with SB3 skills.
    """

    Params = MGrailSB3Params


# SB3 skills replace the utility skills the system inherits.
class BanditMDBSB3(SB3SkillSystem, BanditMDB):  # type: ignore[misc]
    """Bandit-MDB (competence-improvement bandit) over contextual SB3 skills: the policy sees
    the lit vector and must press the goal's preconditions itself.

    Paper: Romero et al., sections 3 and 4.1 (Bandit-MDB), with SB3 skills.
    """

    Params = BanditMDBSB3Params
