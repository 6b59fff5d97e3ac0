"""The curriculum readouts: the hypothetical path a sub-goal policy implies, and the chains
the evaluation actually executed, on scripted policies whose answers are known."""

from __future__ import annotations

import numpy as np
import pytest

from hgrail_bench.agents.base import TaskView
from hgrail_bench.agents.baselines import OracleAgent
from hgrail_bench.agents.curriculum import edge_scores, executed_ancestors, implied_ancestors
from hgrail_bench.envs.gym_env import make_world
from hgrail_bench.harness.config import parse_config
from hgrail_bench.harness.protocol import evaluate

RED, GREEN, BLUE, CYAN, YELLOW, MAGENTA = range(6)


class ReverseOrder(OracleAgent):
    """Presses the right preconditions, last one first: blue before green before red for
    cyan. Every press fails while its own precondition is unlit."""

    def next_subgoal(self, target: int, lit: np.ndarray) -> int:
        missing = [b for b in self._order if self._needs[target, b] and not lit[b]]
        return missing[-1] if missing else target


class PressEverything(OracleAgent):
    """Lights every other button it can (preconditions lit) before the target."""

    def next_subgoal(self, target: int, lit: np.ndarray) -> int:
        ready = [b for b in self._order if b != target and not lit[b] and lit[self._needs[b]].all()]
        return ready[0] if ready else target


def _evaluate(cls: type[OracleAgent]) -> tuple[OracleAgent, np.ndarray, list[list[int]]]:
    config = parse_config({"seeds": 1, "protocol": {"epochs": 1}, "systems": {"oracle": {}}})
    task = config.task()
    agent = cls(TaskView.of(task, cls.perception), OracleAgent.Params(), 0)
    world = make_world(task, "kinematic", task.n)
    graph = task.schedule.graph_at(0)
    agent.observe_graph(graph)  # privileged: told the graph, as the protocol does
    result = evaluate(agent, world, graph, config, np.random.default_rng(0))
    world.close()
    return agent, graph.ancestors(), result.lit_order


def test_executed_chains_count_only_what_lit_before_the_target() -> None:
    orders = [[RED], [RED, GREEN, YELLOW], [], [YELLOW, RED], [YELLOW], [MAGENTA]]
    implied = executed_ancestors(orders, 6)
    assert np.flatnonzero(implied[GREEN]).tolist() == [RED]  # yellow lit after green
    assert not implied[BLUE].any()  # nothing lit
    assert not implied[CYAN].any()  # cyan never lit: its presses imply nothing
    assert not implied[MAGENTA].any()  # lit first, with nothing before it


def test_reverse_order_scores_perfectly_hypothetically_but_not_when_executed() -> None:
    agent, ancestors, lit_order = _evaluate(ReverseOrder)
    # The hypothetical path assumes each press lights: the right set, so 1.00 and 1.00.
    assert edge_scores(implied_ancestors(agent.next_subgoal, 6), ancestors) == (1.0, 1.0)
    # What happened: blue and cyan never light, green lights after red (one edge, found).
    assert CYAN not in lit_order[CYAN] and BLUE not in lit_order[BLUE]
    assert lit_order[GREEN] == [RED, GREEN]
    precision, recall = edge_scores(executed_ancestors(lit_order, 6), ancestors)
    assert precision == 1.0
    assert recall == pytest.approx(2 / 7)  # red -> green, yellow -> magenta of 7 edges


def test_press_everything_has_full_recall_and_the_precision_says_so() -> None:
    agent, ancestors, lit_order = _evaluate(PressEverything)
    hypothetical = edge_scores(implied_ancestors(agent.next_subgoal, 6), ancestors)
    executed = edge_scores(executed_ancestors(lit_order, 6), ancestors)
    assert hypothetical[1] == executed[1] == 1.0
    assert all(target in order for target, order in enumerate(lit_order))
    # Every button that lit before a target is an edge: 2 + 3 + 4 + 5 + 4 + 5 = 23 of them,
    # of which the graph's 7.
    assert lit_order[RED] == [YELLOW, MAGENTA, RED]
    assert executed_ancestors(lit_order, 6).sum() == 23
    assert executed[0] == pytest.approx(7 / 23)
