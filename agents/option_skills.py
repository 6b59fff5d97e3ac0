"""Learnt skills as options of ``ButtonOptions-v0``: a trained run's agent, or an SB3 model.

``envs/options.py`` runs any :data:`Skill` (``(goal, perception) -> action``); this module
turns what training produces into one, acting greedily with learning frozen, as the
protocol's evaluation does.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..envs.world import Perception
from .base import Agent, perceived

#: a skill: (goal index, perception of one world) -> action (3,) in [-1, 1]
Skill = Callable[[int, Perception], np.ndarray]


def agent_skill(agent: Agent, seed: int = 0) -> Skill:
    """The skills of ``agent`` (e.g. ``hgrail_bench.harness.evaluate.load_final_agent``): goal g's
    option is ``agent.act([g], ...)`` with ``explore=False``.

    :param agent: a system whose ``act`` drives the wrist for a goal.
    :param seed: the generator the agent's greedy action choice may draw from (utility
        skills draw their candidate displacements).
    """
    rng = np.random.default_rng(seed)

    def skill(goal: int, perception: Perception) -> np.ndarray:
        seen = perceived(perception, agent.perception)
        return np.asarray(agent.act(np.array([goal]), seen, False, rng))[0]

    return skill


def sb3_skill(model: Any, n: int, length_scale: float = 0.1) -> Skill:
    """A goal-conditioned SB3 model with ``flat_sac``'s observation as the skill of every goal:
    distances and 3-D offsets divided by ``length_scale``, the lit vector (when the
    observation has ``6n`` entries; ``5n``: context-free), then the one-hot goal.

    :param model: an SB3 ``BaseAlgorithm`` (``SAC.load(...)``, ``PPO.load(...)``).
    :param n: the number of buttons.
    :param length_scale: metres per observation unit, as the model was trained with.
    """
    size = int(np.prod(model.observation_space.shape))
    if size not in (5 * n, 6 * n):
        raise ValueError(
            f"the model observes {size} numbers; a skill of {n} buttons observes {6 * n} "
            f"(with the lit vector) or {5 * n}"
        )
    sees_lit = size == 6 * n

    def skill(goal: int, perception: Perception) -> np.ndarray:
        parts = [perception.distances[0] / length_scale]
        if sees_lit:
            parts.append(perception.lit[0])
        parts += [perception.offsets[0].reshape(-1) / length_scale, np.eye(n)[goal]]
        obs = np.concatenate(parts, dtype=np.float32)
        action, _ = model.predict(obs, deterministic=True)
        return np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)

    return skill


def as_skill(skills: Any, n: int) -> Skill:
    """:func:`agent_skill` for an agent, :func:`sb3_skill` for an SB3 model.

    :param skills: an :class:`~agents.base.Agent` or an SB3 ``BaseAlgorithm``.
    :param n: the number of buttons.
    """
    if isinstance(skills, Agent):
        return agent_skill(skills)
    if hasattr(skills, "predict") and hasattr(skills, "observation_space"):
        return sb3_skill(skills, n)
    raise TypeError(
        f"skills must be a (goal, perception) -> action callable, an agent or an SB3 model, "
        f"not {type(skills).__name__}"
    )
