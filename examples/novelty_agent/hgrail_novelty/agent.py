"""Count-based novelty as the goal selector of the GRAIL family.

Where H-GRAIL and Bandit-MDB choose the goal to practise by competence improvement, this
system chooses by novelty: in lit state ``s`` it prefers the goal ``g`` it has tried least
often there, with the bonus ``1 / sqrt(1 + N(s, g))`` of count-based exploration (Strehl and
Littman 2008; Bellemare et al. 2016) in a softmax. The skills, the world model and the
competence estimates are the shared GRAIL parts, unchanged.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from hgrail_bench.agents import base
from hgrail_bench.agents.grail import GrailParams, UtilitySystem
from hgrail_bench.agents.selectors import lit_index


class CountNoveltyParams(GrailParams):
    """The novelty selector's settings (skills, world model, competence: the GRAIL ones)."""

    temperature: float = Field(
        default=0.05, gt=0, description="softmax temperature over the novelty bonuses"
    )


class CountNovelty(UtilitySystem):
    """Count-based novelty goal selection over the GRAIL utility-model skills.

    Every trial it counts ``N(s, g)``, the trials at goal ``g`` started in lit state ``s``, and
    picks ``g`` with probability proportional to ``exp(bonus(s, g) / temperature)``, where
    ``bonus = 1 / sqrt(1 + N(s, g))``. Asked for a goal on demand it runs that goal's skill
    (no stored curriculum).

    Paper: count-based exploration bonuses (Strehl and Littman, "An analysis of model-based
    interval estimation for Markov decision processes", JCSS 2008), here over goals.

    :param task: what the agent is told of the task (never the graph).
    :param params: :class:`CountNoveltyParams`.
    :param seed: training seed.
    """

    Params = CountNoveltyParams
    params: CountNoveltyParams

    def __init__(self, task: base.TaskView, params: base.Params, seed: int) -> None:
        super().__init__(task, params, seed)
        self.counts = np.zeros((1 << self.n, self.n), dtype=np.int64)

    def bonus(self, lit: np.ndarray) -> np.ndarray:
        """``(n,)`` novelty of each goal in lit state ``lit``."""
        return 1.0 / np.sqrt(1.0 + self.counts[lit_index(lit)])

    def select_goal(self, lit: np.ndarray) -> int:
        self.start_trial()
        logits = self.bonus(lit) / self.params.temperature
        weights = np.exp(logits - logits.max())
        goal = int(self.rng.choice(self.n, p=weights / weights.sum()))
        self.counts[lit_index(lit), goal] += 1
        return goal

    def scalars(self) -> dict[str, float]:
        out = super().scalars()
        reset = self.bonus(np.zeros(self.n, dtype=bool))
        for g, name in enumerate(self.task.names):
            out[f"novelty/{name}"] = float(reset[g])
        out["novelty/states_visited"] = float((self.counts.sum(axis=1) > 0).sum())
        return out
