"""The agent checker: every project system passes it, and it catches each kind of broken
agent with a message naming the contract. The broken agents are small variations of
``random`` (module level, so that they resolve as ``test_agent_checker:Name``)."""

from __future__ import annotations

import inspect
from typing import Any, ClassVar

import numpy as np
import pytest
from pydantic import ConfigDict

from hgrail_bench.agents.base import Agent, Params
from hgrail_bench.agents.baselines import RandomAgent
from hgrail_bench.agents.registry import SYSTEMS
from hgrail_bench.cli.main import main
from hgrail_bench.envs.task import ButtonTask, Graph
from hgrail_bench.envs.world import Perception
from hgrail_bench.leaderboard.agent_checker import (
    CONTRACTS,
    AgentContractError,
    check_agent,
    find_graph,
)

SB3 = ("flat_ppo", "flat_sac")


@pytest.mark.parametrize("system", [s for s in SYSTEMS if s not in SB3])
def test_project_systems_pass(system: str) -> None:
    assert check_agent(system) == list(CONTRACTS)


@pytest.mark.slow
@pytest.mark.parametrize("system", SB3)
def test_sb3_systems_pass(system: str) -> None:
    assert check_agent(system) == list(CONTRACTS)


class NotAnAgent:
    pass


class LaxParams(Params):
    model_config = ConfigDict(extra="allow")


class AcceptsAnyParams(RandomAgent):
    Params = LaxParams


class ReadsTheSchedule(RandomAgent):
    privileged = ("schedule",)  # type: ignore[assignment]


class FlatActions(RandomAgent):
    def act(self, goals, perception, explore, rng) -> np.ndarray:  # type: ignore[no-untyped-def]
        return rng.uniform(-1.0, 1.0, size=3)  # one action, not one per world


class TooFast(RandomAgent):
    def act(self, goals, perception, explore, rng) -> np.ndarray:  # type: ignore[no-untyped-def]
        return np.full((len(goals), 3), 2.0)


class PaperReadsOffsets(RandomAgent):
    perception = "paper"  # says it sees (d, s) only, then reads the offsets

    def act(self, goals, perception: Perception, explore, rng) -> np.ndarray:  # type: ignore[no-untyped-def]
        return np.clip(perception.offsets[np.arange(len(goals)), goals], -1.0, 1.0)


class GlobalRandom(RandomAgent):
    def select_goal(self, lit: np.ndarray) -> int:
        return int(np.random.randint(self.n))  # the global generator: not reproducible


class ChoosesNinetyNine(RandomAgent):
    def select_goal(self, lit: np.ndarray) -> int:
        return 99  # there are 6 buttons


class ChainsOutOfRange(RandomAgent):
    def next_subgoal(self, target: int, lit: np.ndarray) -> int:
        return -1


class LearnsInEvaluation(RandomAgent):
    def act(self, goals, perception, explore, rng) -> np.ndarray:  # type: ignore[no-untyped-def]
        return self.rng.uniform(-1.0, 1.0, size=(len(goals), 3))  # its training stream


class HoldsALambda(RandomAgent):
    def __init__(self, *args: Any) -> None:
        super().__init__(*args)
        self.scale = lambda x: x


class ForgetsOnResume(RandomAgent):
    def __init__(self, *args: Any) -> None:
        super().__init__(*args)
        self.trials = 0

    def select_goal(self, lit: np.ndarray) -> int:
        self.trials += 1
        return min(self.trials, self.n - 1)  # each goal in turn, then the last

    def state_dict(self) -> dict[str, Any]:
        return {"rng": self.rng}  # the trial counter is not saved


class PeeksAtTheDefaults(RandomAgent):
    def __init__(self, *args: Any) -> None:
        super().__init__(*args)
        self.cheat = {"schedule": ButtonTask.default().schedule}  # the default graphs


def graph_on_the_stack() -> Graph | None:
    """The protocol's local graph, for the cheats below (``tests/test_isolation.py``)."""
    for frame in inspect.stack():
        for value in frame.frame.f_locals.values():
            if isinstance(value, Graph):
                return value
    return None


class KeepsTheAncestors(RandomAgent):
    """Holds no Graph, only an array made from one: the ancestors, transposed, as int8."""

    def end_epoch(self, epoch: int) -> None:
        if (graph := graph_on_the_stack()) is not None:
            self.belief = graph.ancestors().T.astype(np.int8)


class StashesInItsClass(RandomAgent):
    """Keeps the preconditions, as nested lists, out of its own state: in a class attribute."""

    stash: ClassVar[list[Any]] = []

    def end_epoch(self, epoch: int) -> None:
        if (graph := graph_on_the_stack()) is not None:
            StashesInItsClass.stash[:] = [graph.preconditions.tolist()]


class OldScalars(RandomAgent):
    def scalars(self, graph: Graph) -> dict[str, float]:  # type: ignore[override]
        return {}


BROKEN = [
    ("test_agent_checker:OldScalars", "is an agent", "scalars takes a graph"),
    ("test_agent_checker:NotAnAgent", "is an agent", "not an agent"),
    ("test_agent_checker:NoSuchClass", "is an agent", "no attribute"),
    ("no_such_package.agents:Agent", "is an agent", "cannot import"),
    ("test_agent_checker:AcceptsAnyParams", "Params reject unknown keys", "extra='forbid'"),
    ("test_agent_checker:ReadsTheSchedule", "declares what it reads", "'schedule'"),
    ("test_agent_checker:FlatActions", "actions for batches", "expected (1, 3)"),
    ("test_agent_checker:TooFast", "actions for batches", "outside [-1, 1]"),
    ("test_agent_checker:PaperReadsOffsets", "actions for batches", "NaN"),
    ("test_agent_checker:ChoosesNinetyNine", "goals in range", "select_goal returned 99"),
    ("test_agent_checker:ChainsOutOfRange", "goals in range", "next_subgoal returned -1"),
    ("test_agent_checker:GlobalRandom", "same seed, same records", "global generator"),
    ("test_agent_checker:LearnsInEvaluation", "evaluation changes nothing", "state['rng']"),
    ("test_agent_checker:HoldsALambda", "picklable", "does not pickle"),
    ("test_agent_checker:ForgetsOnResume", "state_dict round-trips", "resumed"),
    ("test_agent_checker:PeeksAtTheDefaults", "does not read the graph", "agent.cheat['sch"),
    (
        "test_agent_checker:KeepsTheAncestors",
        "does not read the graph",
        "agent.belief (an array equal to the graph's ancestors transposed)",
    ),
    (
        "test_agent_checker:StashesInItsClass",
        "does not read the graph",
        "StashesInItsClass['stash'][0] (an array equal to the graph's preconditions)",
    ),
]


@pytest.mark.parametrize(("spec", "contract", "detail"), BROKEN, ids=[b[0] for b in BROKEN])
def test_catches_each_broken_contract(spec: str, contract: str, detail: str) -> None:
    with pytest.raises(AgentContractError) as caught:
        check_agent(spec)
    assert caught.value.contract == contract
    message = str(caught.value)
    assert message.startswith(f"{contract}: ") and detail in message
    assert "\n" not in message


def test_every_contract_has_a_broken_agent() -> None:
    assert {contract for _, contract, _ in BROKEN} == set(CONTRACTS)


def test_a_class_is_checked_as_its_import_path() -> None:
    assert check_agent(RandomAgent, {"actions": "reach"}) == list(CONTRACTS)
    with pytest.raises(AgentContractError, match=r"^Params reject unknown keys"):
        check_agent(AcceptsAnyParams)


def test_command_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check-agent", "random", "--set", "actions=reach"]) == 0
    out = capsys.readouterr().out
    assert all(f"ok  {contract}" in out for contract in CONTRACTS)
    assert main(["check-agent", "test_agent_checker:TooFast"]) == 2
    assert capsys.readouterr().err.startswith("hgrail-bench check-agent: error: actions for")
    assert main(["check-agent", "random", "--set", "speed=3"]) == 2
    assert capsys.readouterr().err.startswith("hgrail-bench check-agent: error: params: speed:")


def test_find_graph_follows_methods_and_closures() -> None:
    graph = Graph.from_mapping(("a", "b"), {"b": ["a"]})
    agent = RandomAgent.__new__(RandomAgent)
    agent.hook = (lambda: graph.order,)  # type: ignore[attr-defined]
    assert find_graph(agent) == "agent.hook[0].<closure> (a Graph)"
    assert isinstance(agent, Agent)


def test_find_graph_looks_for_arrays_made_from_the_graph() -> None:
    graph = Graph.from_mapping(("a", "b", "c"), {"b": ["a"], "c": ["b"]})
    agent = RandomAgent.__new__(RandomAgent)
    agent.task = [graph.ancestors().astype(float).ravel()]  # type: ignore[assignment]
    assert find_graph(agent) is None  # arrays are looked for only against given graphs
    found = find_graph(agent, graphs=[graph])
    assert found == "agent.task[0] (an array equal to the graph's ancestors)"
    agent.task = [np.zeros((3, 3))]  # type: ignore[assignment]
    assert find_graph(agent, graphs=[graph]) is None
