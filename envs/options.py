"""The button world as a semi-MDP over options (Sutton, Precup and Singh, 1999).

Each goal's skill is an option: it can start anywhere, follows its policy, and terminates
when its button is achieved or after T steps. One step of this environment runs one trial of
the chosen option, so any discrete-action learner (SB3 DQN or PPO) can act as a goal
selector over trained or scripted skills. Each step reports its SMDP facts in ``info``
(option, steps ``k``, per-step rewards, discount ``gamma^k``, whether the option ended early)
and, for sb3-contrib's ``MaskablePPO``, ``action_masks()`` says which options make sense.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

# The options are agents' skills: this module stands above the agents (docs/development.md,
# "Layers"); envs/__init__.py registers it by name, so importing the world does not import it.
from ..agents.option_skills import Skill, as_skill
from .gym_env import ButtonsEnv
from .task import TRIAL_STEPS
from .world import Perception


def scripted_reach(step_size: float) -> Skill:
    """The straight-line reach of the oracle, as a skill for every goal."""

    def skill(goal: int, perception: Perception) -> np.ndarray:
        # a cap the camera has not seen (NaN) is not reached for: the arm stays
        offset = np.nan_to_num(perception.offsets[0, goal], nan=0.0)
        return np.clip(offset / step_size, -1.0, 1.0)

    return skill


class ButtonOptionsEnv(gym.Env[np.ndarray, np.int64]):
    """Options over the button world: the action is the goal whose skill runs this trial.

    Observation: the lit vector (float32 0/1). An option runs until its goal is achieved or
    ``trial_steps`` steps have passed (or the episode's goal is achieved on the way). Each
    world step has the reward of :class:`ButtonsEnv`: with a ``goal``, 1 when the goal is
    achieved, which terminates the episode; without one, the number of newly lit buttons,
    the episode terminating when all are lit. The option's reward accumulates them:
    ``sum``, or ``discounted`` (``sum_t gamma^t r_t``, the SMDP reward). ``info`` holds
    ``option``, ``k`` (steps run), ``rewards`` (per step), ``discount`` (``gamma^k``, what
    an SMDP learner bootstraps with), ``ended_early`` (the option ended before its
    timeout), ``achieved`` (its goal was), ``lit`` and ``newly_lit``. ``gymnasium.make``
    truncates after one epoch of 8 trials.

    :param skills: the option policies: a :data:`Skill` callable, or a learnt one: an agent
        of a trained run (``hgrail_bench.harness.evaluate.load_final_agent``) or a goal-conditioned
        SB3 model with ``flat_sac``'s observation (see
        ``hgrail_bench.agents.option_skills``); default: scripted straight-line reaching.
    :param trial_steps: T, the steps after which an option times out.
    :param goal: a button name, or ``None``.
    :param reward: how an option's per-step rewards add up: ``sum`` or ``discounted``.
    :param gamma: the per-step discount of ``discounted`` and of ``info["discount"]``.
    :param mask: which options :meth:`action_masks` offers: ``all`` (default) or ``unlit``
        (the buttons not lit yet, and the goal).
    :param env_kwargs: passed to :class:`ButtonsEnv` (backend, graph, schedule, task...).
    """

    # gymnasium declares metadata an instance attribute; ruff (RUF012) wants it a ClassVar.
    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}  # type: ignore[misc]

    def __init__(
        self,
        skills: Skill | Any | None = None,
        trial_steps: int = TRIAL_STEPS,
        goal: str | None = None,
        reward: Literal["sum", "discounted"] = "sum",
        gamma: float = 0.99,
        mask: Literal["all", "unlit"] = "all",
        **env_kwargs: Any,
    ) -> None:
        if reward not in ("sum", "discounted"):
            raise ValueError(f"reward must be 'sum' or 'discounted', not {reward!r}")
        if mask not in ("all", "unlit"):
            raise ValueError(f"mask must be 'all' or 'unlit', not {mask!r}")
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], not {gamma!r}")
        if trial_steps < 1:
            raise ValueError(f"trial_steps must be positive, not {trial_steps!r}")
        self.buttons = ButtonsEnv(goal=None, **env_kwargs)
        task = self.buttons.task
        if skills is None:
            self.skills: Skill = scripted_reach(task.step_size)
        elif _is_plain_skill(skills):
            self.skills = skills
        else:
            self.skills = as_skill(skills, task.n)
        self.trial_steps = trial_steps
        self.reward_mode = reward
        self.gamma = gamma
        self.mask = mask
        self.goal = None if goal is None else self.buttons.button_names.index(goal)
        self.observation_space = spaces.Box(0.0, 1.0, (task.n,), dtype=np.float32)
        self.action_space = spaces.Discrete(task.n)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        _, info = self.buttons.reset(seed=seed, options=options)
        self._perception = self.buttons.world.perceive()
        return info["lit"].astype(np.float32), info

    def action_masks(self) -> np.ndarray:
        """``(n,)`` bool: the options that make sense now (sb3-contrib's ``MaskablePPO``
        reads this): all of them, or with ``mask="unlit"`` the unlit buttons and the goal."""
        lit = self.buttons.world.lit[0]
        if self.mask == "all":
            return np.ones(len(lit), dtype=bool)
        allowed = ~lit
        if self.goal is not None:
            allowed[self.goal] = True
        return allowed

    def _step_reward(self, before: np.ndarray, lit: np.ndarray, activated: np.ndarray) -> float:
        if self.goal is None:
            return float((lit & ~before).sum())
        return float(activated[self.goal])

    def _episode_over(self, lit: np.ndarray, activated: np.ndarray) -> bool:
        return bool(lit.all()) if self.goal is None else bool(activated[self.goal])

    def step(
        self, action: np.int64 | int
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        option = int(action)
        world = self.buttons.world
        start = world.lit[0].copy()
        rewards: list[float] = []
        achieved = terminated = False
        while len(rewards) < self.trial_steps and not (achieved or terminated):
            before = world.lit[0].copy()
            action_3d = self.skills(option, self._perception)
            self._perception, activated = world.step(np.asarray(action_3d)[None])
            lit = world.lit[0]
            rewards.append(self._step_reward(before, lit, activated[0]))
            achieved = bool(activated[0, option])
            terminated = self._episode_over(lit, activated[0])
        k = len(rewards)
        if self.reward_mode == "sum":
            reward = float(sum(rewards))
        else:
            reward = float(np.dot(self.gamma ** np.arange(k), rewards))
        lit = world.lit[0].copy()
        info = {
            "option": option,
            "k": k,
            "rewards": np.array(rewards),
            "discount": self.gamma**k,
            "ended_early": k < self.trial_steps,
            "achieved": achieved,
            "steps": k,
            "lit": lit,
            "newly_lit": lit & ~start,
        }
        return lit.astype(np.float32), reward, terminated, False, info


def _is_plain_skill(skills: Any) -> bool:
    """A :data:`Skill` callable, as opposed to an agent or an SB3 model (both have
    ``predict`` or ``act``)."""
    return callable(skills) and not hasattr(skills, "act") and not hasattr(skills, "predict")
