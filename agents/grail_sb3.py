"""The GRAIL systems over SB3 skills: H-GRAIL, M-GRAIL (and its greedy chain) and Bandit-MDB
with their selectors unchanged and each goal's skill an SB3 policy (``agents/sb3_skills.py``).

Each is its own system with its own parameters (the ``skills`` field is the SB3 one and there
is no world model), so the utility-skill systems and every existing config hash stay as they
were.
"""

from __future__ import annotations

from typing import ClassVar, cast

from .bandit_mdb import BanditMDB, BanditMDBParams
from .base import Params, TaskView
from .hgrail import HGrail, HGrailParams
from .mgrail import MGrail, MGrailGreedyChain, MGrailParams
from .sb3_skills import PPOSkillParams, SACSkillParams, SB3SkillParams, SB3Skills
from .skill_systems import LearntSkillSystem, with_skills


def with_sb3_skills(base: type[Params]) -> type[Params]:
    """``base`` (a GRAIL system's parameters) with SB3 skills in place of the utility skills
    and without the world model they plan with; every other field as in ``base``."""
    model = with_skills(
        base,
        SB3SkillParams,
        SACSkillParams,
        "the SB3 skill learner: {kind: sac, ...} (SAC+HER) or {kind: ppo, ...}",
        "SB3",
        __name__,
    )
    model.__doc__ = f"{base.__doc__} Skills: one goal-conditioned SB3 model."
    return model


# Module-level names, so that the parameters (and agents holding them) pickle.
HGrailSB3Params = with_sb3_skills(HGrailParams)
MGrailSB3Params = with_sb3_skills(MGrailParams)
BanditMDBSB3Params = with_sb3_skills(BanditMDBParams)


class SB3SkillSystem(LearntSkillSystem):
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

    uses_torch: ClassVar[bool] = True
    skills: SB3Skills

    def _build_skills(self, task: TaskView, seed: int) -> None:
        # self.params is a with_sb3_skills model (built at run time), whose skills are SB3's.
        skill_params = cast("SACSkillParams | PPOSkillParams", self.params.skills)
        self.skills = SB3Skills(task, skill_params, self.context, seed)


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
