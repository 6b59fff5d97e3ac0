"""SB3 skills: each goal's skill is a Stable-Baselines3 policy, driven step by step inside the
protocol exactly as ``flat_sac`` / ``flat_ppo`` are (``agents/sb3.py``).

All goals share one goal-conditioned model whose goal input is the goal being executed (the
selected goal, not a target): reward 1 when that goal is achieved, episode = trial,
timeouts truncated. With SAC, HER relabels every trial with the other goals it achieved, so
every skill learns from every trial. Context-free skills see the distances and offsets only;
contextual ones (Bandit-MDB) also see the lit vector.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Discriminator, Field, Tag

from ..envs.world import Perception
from .base import TaskView
from .sb3 import FlatPPO, FlatSAC, FlatSB3, PPOParams, SACParams


class SACSkillParams(SACParams):
    """SAC+HER skills, scheduled for speed: one gradient step of 128 every 4 world steps (a
    quarter of ``flat_sac``'s default updates, half its batch)."""

    kind: Literal["sac"] = Field(default="sac", description="the SB3 algorithm of the skills")
    her: bool = Field(
        default=True,
        description="also store each trial relabelled with every other goal it achieved "
        "(every skill learns from every trial)",
    )
    learning_starts: int = Field(
        default=1000, ge=0, description="uniform random actions, no updates, for this many steps"
    )
    batch_size: int = Field(default=128, gt=0, description="minibatch size of a gradient step")
    train_freq: int = Field(default=4, gt=0, description="environment steps between updates")
    wait_for_reward: bool = Field(
        default=True,
        description="a goal never rewarded yet (a relabelled reward counts) explores with "
        "uniform actions, and no update runs before the first reward: SAC trained on none "
        "drifts to a policy that never presses the button, and never recovers",
    )


class PPOSkillParams(PPOParams):
    """PPO skills (SB3 defaults except the smaller rollout, as ``flat_ppo``)."""

    kind: Literal["ppo"] = Field(default="ppo", description="the SB3 algorithm of the skills")


def _skill_kind(value: Any) -> str:
    if isinstance(value, dict):
        return str(value.get("kind", "sac"))
    return str(getattr(value, "kind", "sac"))


#: the ``skills:`` setting of the SB3-skill systems: ``{kind: sac, ...}`` or ``{kind: ppo, ...}``
SB3SkillParams = Annotated[
    Annotated[SACSkillParams, Tag("sac")] | Annotated[PPOSkillParams, Tag("ppo")],
    Discriminator(
        _skill_kind,
        custom_error_type="skill_kind",
        custom_error_message="kind must be 'sac' or 'ppo'",
    ),
]


class SkillSAC(FlatSAC):
    """``flat_sac``'s driver with :class:`SACSkillParams`. With ``wait_for_reward``, a goal
    whose skill has never been rewarded (a relabelled reward counts) explores with uniform
    actions, as a utility skill without traces acts at random, and no update runs before
    the first reward of any goal.

    :param task: the buttons and world geometry.
    :param params: :class:`SACSkillParams`.
    :param seed: training seed.
    :param sees_lit: whether the observation holds the lit vector.
    """

    Params = SACSkillParams
    params: SACSkillParams

    def __init__(
        self, task: TaskView, params: SACSkillParams, seed: int, sees_lit: bool = True
    ) -> None:
        super().__init__(task, params, seed, sees_lit)
        self.rewarded = np.zeros(self.n, dtype=bool)  # goals with a reward in the buffer

    def _add(
        self, base: np.ndarray, next_base: np.ndarray, goal: int, action: np.ndarray, hit: bool
    ) -> None:
        super()._add(base, next_base, goal, action, hit)
        self.rewarded[goal] |= hit

    def act(
        self, goals: np.ndarray, perception: Perception, explore: bool, rng: np.random.Generator
    ) -> np.ndarray:
        if explore and self.params.wait_for_reward and not self.rewarded[goals].all():
            return rng.uniform(-1.0, 1.0, size=(len(goals), 3))
        return super().act(goals, perception, explore, rng)

    def _update_due(self) -> bool:
        waiting = self.params.wait_for_reward and not self.rewarded.any()
        return super()._update_due() and not waiting


DRIVERS: dict[str, type[FlatSB3]] = {"sac": SkillSAC, "ppo": FlatPPO}


class SB3Skills:
    """Every goal's skill as one goal-conditioned SB3 model (SAC+HER by default).

    :param task: the buttons and world geometry.
    :param params: :class:`SACSkillParams` or :class:`PPOSkillParams`.
    :param context: whether the policy sees the lit vector (Bandit-MDB's skills).
    :param seed: the SB3 model's seed.
    """

    def __init__(
        self, task: TaskView, params: SACSkillParams | PPOSkillParams, context: bool, seed: int
    ) -> None:
        driver = DRIVERS[params.kind]
        self.driver = driver(task, params, seed, sees_lit=context)

    def act(
        self, goals: np.ndarray, perception: Perception, explore: bool, rng: np.random.Generator
    ) -> np.ndarray:
        """Actions ``(B, 3)`` of the skills ``goals``; samples (or random warm-up) when
        exploring, the policy's mean otherwise."""
        return self.driver.act(goals, perception, explore, rng)

    def observe(
        self,
        goal: int,
        perception: Perception,
        action: np.ndarray,
        next_perception: Perception,
        activated: np.ndarray,
    ) -> None:
        """One training transition of skill ``goal`` (rewarded when ``goal`` is achieved)."""
        self.driver.observe(goal, perception, action, next_perception, activated)

    def end_trial(self, goal: int, success: bool, lit_before: np.ndarray, lit: np.ndarray) -> None:
        """The trial (episode) of skill ``goal`` ended: truncated unless ``success``."""
        self.driver.end_trial(goal, success, lit_before, lit)

    def scalars(self) -> dict[str, float]:
        return self.driver.scalars()

    def state_dict(self) -> dict[str, Any]:
        return self.driver.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.driver.load_state_dict(state)
