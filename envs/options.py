"""The button world as a semi-MDP over options (Sutton, Precup and Singh, 1999).

Each goal's skill is an option: it can start anywhere, follows its policy, and terminates
when its button is achieved or after T steps. One step of this environment runs one trial of
the chosen option, so any discrete-action learner (SB3 DQN or PPO) can act as a goal
selector over trained or scripted skills.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .gym_env import ButtonsEnv
from .world import Perception

#: a skill: (goal index, perception of one world) -> action (3,) in [-1, 1]
Skill = Callable[[int, Perception], np.ndarray]


def scripted_reach(step_size: float) -> Skill:
    """The straight-line reach of the oracle, as a skill for every goal."""

    def skill(goal: int, perception: Perception) -> np.ndarray:
        return np.clip(perception.offsets[0, goal] / step_size, -1.0, 1.0)

    return skill


class ButtonOptionsEnv(gym.Env[np.ndarray, np.int64]):
    """Options over the button world: the action is the goal whose skill runs this trial.

    Observation: the lit vector (float32 0/1). With a ``goal`` the reward is 1 when the goal
    is achieved, which terminates the episode; without one, the reward counts newly lit
    buttons and the episode terminates when all are lit. ``gymnasium.make`` truncates after
    one epoch of 8 trials.

    :param skills: the option policies; default: scripted straight-line reaching.
    :param trial_steps: T, the steps after which an option times out.
    :param goal: a button name, or ``None``.
    :param env_kwargs: passed to :class:`ButtonsEnv` (backend, graph, schedule, task...).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(
        self,
        skills: Skill | None = None,
        trial_steps: int = 70,
        goal: str | None = None,
        **env_kwargs: Any,
    ) -> None:
        self.buttons = ButtonsEnv(goal=None, **env_kwargs)
        task = self.buttons.task
        self.skills = skills or scripted_reach(task.step_size)
        self.trial_steps = trial_steps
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

    def step(
        self, action: np.int64 | int
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        option = int(action)
        world = self.buttons.world
        before = world.lit[0].copy()
        achieved, steps = False, 0
        while steps < self.trial_steps and not achieved:
            action_3d = self.skills(option, self._perception)
            self._perception, activated = world.step(np.asarray(action_3d)[None])
            achieved = bool(activated[0, option])
            steps += 1
        lit = world.lit[0].copy()
        newly_lit = lit & ~before
        if self.goal is None:
            reward, terminated = float(newly_lit.sum()), bool(lit.all())
        else:
            terminated = bool(lit[self.goal])
            reward = float(terminated)
        info = {"lit": lit, "newly_lit": newly_lit, "achieved": achieved, "steps": steps}
        return lit.astype(np.float32), reward, terminated, False, info

    def close(self) -> None:
        self.buttons.close()
