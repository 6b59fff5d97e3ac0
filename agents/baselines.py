"""Reference systems that learn nothing: ``random`` (the floor) and ``oracle`` (the ceiling)."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from ..envs.task import Graph
from ..envs.world import Perception
from .base import Agent, Params, TaskView, press, reach


class RandomParams(Params):
    actions: Literal["random", "reach"] = Field(
        default="random",
        description="uniform random displacements, or a naive straight reach to the goal "
        "that ignores preconditions",
    )


class RandomAgent(Agent):
    """Uniform goal choice; random actions or a naive reach.

    :param task: the buttons and world geometry.
    :param params: :class:`RandomParams`.
    :param seed: training seed.
    """

    Params = RandomParams
    params: RandomParams
    uses_torch = False

    def select_goal(self, lit: np.ndarray) -> int:
        return int(self.rng.integers(self.n))

    def act(
        self, goals: np.ndarray, perception: Perception, explore: bool, rng: np.random.Generator
    ) -> np.ndarray:
        if self.params.actions == "reach":
            offsets = perception.offsets[np.arange(len(goals)), goals]
            return reach(offsets, self.task.step_size)
        return rng.uniform(-1.0, 1.0, size=(len(goals), 3))


class OracleParams(Params):
    target: Literal["unlit", "uniform"] = Field(
        default="unlit",
        description="training targets: uniform over unlit buttons, or uniform over all",
    )


class OracleAgent(Agent):
    """Knows the graph in force, lights preconditions first (in topological order) and
    reaches in straight lines: the upper bound of the benchmark. Privileged: it is told the
    graph through :meth:`observe_graph`.

    :param task: the buttons and world geometry.
    :param params: :class:`OracleParams`.
    :param seed: training seed.
    """

    Params = OracleParams
    params: OracleParams
    privileged = ("graph",)
    scripted_motion = True
    uses_torch = False

    def __init__(self, task: TaskView, params: OracleParams, seed: int) -> None:
        super().__init__(task, params, seed)
        # No graph until the protocol tells it one (before every epoch and evaluation).
        self._order = list(range(self.n))
        self._needs = np.zeros((self.n, self.n), dtype=bool)
        self._target = 0

    def observe_graph(self, graph: Graph) -> None:
        self._order = graph.order()
        self._needs = graph.ancestors()

    def next_subgoal(self, target: int, lit: np.ndarray) -> int:
        for b in self._order:
            if (self._needs[target, b] or b == target) and not lit[b]:
                return b
        return target

    def select_goal(self, lit: np.ndarray) -> int:
        unlit = np.flatnonzero(~lit)
        if self.params.target == "uniform" or len(unlit) == 0:
            self._target = int(self.rng.integers(self.n))
        else:
            self._target = int(self.rng.choice(unlit))
        return self.next_subgoal(self._target, lit)

    def current_target(self) -> int | None:
        return self._target

    def act(
        self, goals: np.ndarray, perception: Perception, explore: bool, rng: np.random.Generator
    ) -> np.ndarray:
        return press(goals, perception, self.task)
