"""M-GRAIL: goal selection as an MDP. One Q-learning goal selector over the lit vector,
rewarded by the competence improvement of the goal it executed; context-free skills."""

from __future__ import annotations

from typing import ClassVar, Literal

import numpy as np
from pydantic import Field

from .base import Params, TaskView
from .competence import CompetenceParams
from .grail import GrailParams, UtilitySystem
from .selectors import QLearning, QParams, lit_index


class MGrailParams(GrailParams):
    """M-GRAIL's goal selector (the skills and competence are the shared parts)."""

    competence: CompetenceParams = Field(
        default_factory=lambda: CompetenceParams(motivation="positive"),
        description="competence per goal; IM is its positive improvement (an absolute change "
        "rewards failing a goal in a state where its preconditions are unmet)",
    )
    goal_selector: QParams = Field(
        default_factory=lambda: QParams(rule="softmax", temperature=0.1, initial=1.0),
        description="Q-learning, state = lit vector, action = goal, reward = competence "
        "improvement of the executed goal",
    )


class MGrail(UtilitySystem):
    """M-GRAIL (Santucci et al. 2019; Romero et al. 2021).

    The goal selector learns which goal to practise in which lit state, so that the value of
    precondition goals backs up from the competence gained on the goals they enable. Asked
    for ``g`` on demand it can only run ``g``'s skill: intrinsic motivations vanish once
    competence plateaus, and no curriculum is stored. :class:`MGrailGreedyChain` tests that
    claim instead of assuming it.

    Paper: Romero et al., "Autonomous open-ended learning of tasks with non-stationary
    interdependencies", sections 2 and 4.1 (M-GRAIL).

    :param task: the buttons and world geometry.
    :param params: :class:`MGrailParams`.
    :param seed: training seed.
    """

    Params: ClassVar[type[Params]] = MGrailParams
    params: MGrailParams
    #: how it pursues a goal on demand: its own skill alone (the paper's reading of M-GRAIL),
    #: or a greedy chain on the learnt goal-selection values (:class:`MGrailGreedyChain`).
    on_demand: ClassVar[Literal["own_skill", "greedy_chain"]] = "own_skill"

    def __init__(self, task: TaskView, params: MGrailParams, seed: int) -> None:
        super().__init__(task, params, seed)
        self.selector = QLearning(1 << self.n, self.n, self.params.goal_selector)

    def select_goal(self, lit: np.ndarray) -> int:
        self.start_trial()
        return self.selector.select(lit_index(lit), self.rng)

    def end_trial(self, goal: int, success: bool, lit_before: np.ndarray, lit: np.ndarray) -> None:
        super().end_trial(goal, success, lit_before, lit)
        # The end of an epoch is a time limit: bootstrap from the state reached.
        self.selector.update(
            lit_index(lit_before), goal, self.motivation(goal), lit_index(lit), terminal=False
        )

    def next_subgoal(self, target: int, lit: np.ndarray) -> int:
        if self.on_demand == "own_skill":
            return target
        # Unlit goals only, so that a greedy choice never loops on a lit button.
        values = np.where(lit, -np.inf, self.selector.q[lit_index(lit)])
        if values[target] >= values.max():
            return target  # the target is (one of) the best
        return int(np.argmax(values))

    def scalars(self) -> dict[str, float]:
        out = super().scalars()
        reset = self.selector.q[0]
        for g, name in enumerate(self.task.names):
            out[f"values/{name}"] = float(reset[g])
            out[f"values_mean/{name}"] = float(self.selector.q[:, g].mean())
        return out


class MGrailGreedyChain(MGrail):
    """M-GRAIL, trained exactly as :class:`MGrail`, that on demand chains skills greedily on
    its own goal-selection Q-values: asked for ``g`` in lit state ``s``, it runs the unlit
    goal of highest ``Q(s, .)`` (``g`` on ties), one per trial, and ``g`` counts when it
    lights. The best it can do with what it stored, so that whether its values hold a usable
    curriculum is measured, not assumed (a separate system, so that M-GRAIL's parameters,
    and so every existing config hash, stay as they were).

    Paper: Romero et al., section 2: M-GRAIL "is not able to execute these sequences once
    the evaluations determined by intrinsic motivations have vanished".
    """

    on_demand = "greedy_chain"
