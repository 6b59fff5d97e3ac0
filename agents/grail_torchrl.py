"""H-GRAIL over TorchRL SAC skills whose seeds train as a batch (``agents/torchrl_sac.py``):
the goal and sub-goal selectors of ``hgrail``, each goal's skill one goal-conditioned SAC
policy with hindsight relabelling, and the gradient steps of the seeds of one worker run
as one ``vmap``ped call (``agents/seed_batch.py``).

Only this module and ``torchrl_sac.py`` import torchrl for a system: ``pip install -c
constraints.txt -e '.[torchrl]'``.
"""

from __future__ import annotations

from typing import ClassVar, cast

from .base import Params, TaskView
from .hgrail import HGrail, HGrailParams
from .skill_systems import LearntSkillSystem, with_skills
from .torchrl_sac import TorchRLSACParams, TorchRLSACSkills


def with_torchrl_skills(base: type[Params]) -> type[Params]:
    """``base`` (a GRAIL system's parameters) with TorchRL SAC skills in place of the utility
    skills and without their world model; every other field as in ``base``."""
    model = with_skills(
        base,
        TorchRLSACParams,
        TorchRLSACParams,
        "the TorchRL SAC+HER skill learner (seeds batched)",
        "TorchRL",
        __name__,
    )
    model.__doc__ = f"{base.__doc__} Skills: one goal-conditioned TorchRL SAC policy."
    return model


# A module-level name, so that the parameters (and agents holding them) pickle.
HGrailTorchRLParams = with_torchrl_skills(HGrailParams)


class TorchRLSkillSystem(LearntSkillSystem):
    """The skill hooks of a GRAIL system filled by :class:`TorchRLSACSkills`; its seeds
    train as a batch. Nothing is drawn from torch's global generator (the skills have
    generators of their own, so that threads sharing the process do not share draws).

    :param task: the buttons and world geometry (never the graph).
    :param params: the system's parameters (:func:`with_torchrl_skills`).
    :param seed: seeds every random number drawn in training (and the networks).
    """

    uses_torch: ClassVar[bool] = True
    trains_seeds_together: ClassVar[bool] = True
    skills: TorchRLSACSkills

    def _build_skills(self, task: TaskView, seed: int) -> None:
        skill_params = cast(TorchRLSACParams, self.params.skills)  # a with_torchrl_skills model
        self.skills = TorchRLSACSkills(task, skill_params, self.context, seed)


# TorchRL skills replace the utility skills the system inherits.
class HGrailTorchRL(TorchRLSkillSystem, HGrail):  # type: ignore[misc]
    """H-GRAIL (bandit over targets, Q-learning sub-goal selector) over context-free TorchRL
    SAC skills, seeds trained as a batch.

    Paper: Romero et al., "Autonomous open-ended learning of tasks with non-stationary
    interdependencies", section 2 (H-GRAIL), with SAC (Haarnoja et al. 2018) and HER
    (Andrychowicz et al. 2017) skills.
    """

    Params = HGrailTorchRLParams
