"""The GRAIL family under the common protocol: smoke runs, exact resume, the curriculum
readout, and short runs that show learning."""

from pathlib import Path

import numpy as np
import pytest

from hgrail_bench.agents.curriculum import edge_scores, implied_ancestors
from hgrail_bench.envs.task import ButtonTask
from hgrail_bench.harness.config import parse_config
from hgrail_bench.harness.protocol import UnitRun

GRAIL = ["hgrail", "mgrail", "bandit_mdb"]


def tiny(system: str, epochs: int, **protocol: int) -> dict:
    return {
        "seeds": 1,
        "protocol": {"epochs": epochs, "trials_per_epoch": 4, "trial_steps": 15, **protocol},
        "systems": {system: {}},
    }


@pytest.mark.parametrize("system", GRAIL)
def test_runs_and_logs_scalars(system: str) -> None:
    records = UnitRun(parse_config(tiny(system, 4, eval_every=2)), system, 0).run()
    assert [e["epoch"] for e in records["evals"]] == [0, 2, 4]
    scalars = records["evals"][-1]["scalars"]
    for key in ("motivation/red", "values/cyan", "frequency/blue", "competence/green"):
        assert key in scalars
    if system == "hgrail":
        assert 0.0 <= scalars["curriculum_precision"] <= 1.0
        assert 0.0 <= scalars["curriculum_recall"] <= 1.0


@pytest.mark.parametrize("system", GRAIL)
def test_resumed_run_continues_with_the_same_numbers(system: str, tmp_path: Path) -> None:
    config = parse_config(tiny(system, 6, eval_every=2, checkpoint_every=3))
    straight = UnitRun(config, system, 0).run()
    checkpoint = tmp_path / "unit.npz"
    UnitRun(config, system, 0, checkpoint).run()  # leaves the epoch-3 checkpoint behind
    resumed = UnitRun(config, system, 0, checkpoint)
    assert resumed.records["epochs_done"] == 3
    assert resumed.run() == straight


def test_state_dict_round_trip_is_exact() -> None:
    config = parse_config(tiny("bandit_mdb", 2))
    run = UnitRun(config, "bandit_mdb", 0)
    run.run()
    state = run.agent.state_dict()
    other = UnitRun(config, "bandit_mdb", 1).agent
    other.load_state_dict(state)
    for a, b in zip(run.agent.skills.nets.params, other.skills.nets.params, strict=True):
        assert np.array_equal(a, b)
    assert run.agent.rng.random() == other.rng.random()


def test_curriculum_readout_and_scores() -> None:
    graph = ButtonTask.default("G1").schedule.graph_at(0)
    ancestors = graph.ancestors()

    def oracle(target: int, lit: np.ndarray) -> int:
        missing = [b for b in graph.order() if ancestors[target, b] and not lit[b]]
        return missing[0] if missing else target

    implied = implied_ancestors(oracle, 6)
    assert np.array_equal(implied, ancestors)
    assert edge_scores(implied, ancestors) == (1.0, 1.0)
    # red -> cyan found and yellow -> cyan wrong: precision 1/2, recall 1/7.
    guess = np.zeros((6, 6), dtype=bool)
    guess[3, 0] = guess[3, 4] = True
    assert edge_scores(guess, ancestors) == pytest.approx((0.5, 1 / 7))
    assert edge_scores(np.zeros((6, 6), dtype=bool), ancestors) == (1.0, 0.0)


def two_button_chain(system: str, epochs: int) -> dict:
    """The default six buttons; only green has a precondition (red)."""
    graph = {name: [] for name in ("red", "green", "blue", "cyan", "yellow", "magenta")}
    graph["green"] = ["red"]
    return {
        "seeds": 1,
        "world": {"schedule": [{"from_epoch": 0, "graph": graph}]},
        "protocol": {"epochs": epochs, "trials_per_epoch": 8, "trial_steps": 40, "eval_every": 10},
        "systems": {system: {}},
    }


def late_task_competence(system: str, epochs: int) -> float:
    """Task competence over the last three evaluations."""
    records = UnitRun(parse_config(two_button_chain(system, epochs)), system, 0).run()
    return float(np.mean([e["task_competence"] for e in records["evals"][-3:]]))


@pytest.mark.slow
def test_hgrail_learns_a_two_button_chain() -> None:
    hgrail = late_task_competence("hgrail", 150)
    random = late_task_competence("random", 150)
    assert hgrail >= 0.8
    assert hgrail > random + 0.3


def test_hgrail_trial_cost_is_the_reward_of_a_failed_subgoal() -> None:
    data = tiny("hgrail", 1)
    data["systems"]["hgrail"] = {"trial_cost": 0.5}
    agent = UnitRun(parse_config(data), "hgrail", 0).agent
    lit = np.zeros(agent.n, dtype=bool)
    goal = agent.select_goal(lit)
    state = agent._state(agent.target, lit)
    agent.end_trial(goal, False, lit, lit)  # nothing lit: Q(s, goal) <- alpha * (-cost + 0)
    alpha = agent.params.subgoal_selector.alpha
    assert agent.subgoals.q[state, goal] == pytest.approx(-alpha * 0.5)


def test_mgrail_greedy_chain_follows_its_own_values() -> None:
    own = UnitRun(parse_config(tiny("mgrail", 1)), "mgrail", 0).agent
    chain = UnitRun(parse_config(tiny("mgrail_chain", 1)), "mgrail_chain", 0).agent
    lit = np.zeros(6, dtype=bool)
    for agent in (own, chain):
        agent.selector.q[:] = 0.0
        agent.selector.q[0, 0] = 0.5  # from the reset state: red is worth most
        agent.selector.q[1, 3] = 0.9  # once red is lit: cyan, then green
        agent.selector.q[1, 1] = 0.4
    assert [own.next_subgoal(3, lit), own.next_subgoal(1, lit)] == [3, 1]  # its own skill
    assert chain.next_subgoal(3, lit) == 0  # asked for cyan: red first
    red_lit = lit.copy()
    red_lit[0] = True
    assert chain.next_subgoal(1, red_lit) == 3  # its values say cyan next, not green
    # Lit buttons are never chosen again, and the target wins ties (here: all values 0).
    assert chain.next_subgoal(5, red_lit | np.eye(6, dtype=bool)[3]) == 5


def test_mgrail_greedy_chain_trains_exactly_as_mgrail() -> None:
    """Only the on-demand behaviour differs: the training records are the same."""
    data = tiny("mgrail", 3, eval_every=3)
    data["systems"]["mgrail_chain"] = {}
    config = parse_config(data)
    own = UnitRun(config, "mgrail", 0).run()
    chain = UnitRun(config, "mgrail_chain", 0).run()
    assert own["train"] == chain["train"]
    assert own["evals"][-1]["scalars"] == chain["evals"][-1]["scalars"]
