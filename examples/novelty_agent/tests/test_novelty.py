"""The count-based novelty agent: keeps the protocol's contract, prefers the goals it has
tried least in the current lit state, and its config runs the official experiment 1."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hgrail_novelty import CountNovelty, CountNoveltyParams

from hgrail_bench.agents.base import TaskView
from hgrail_bench.envs.task import ButtonTask
from hgrail_bench.harness.config import load_config
from hgrail_bench.leaderboard.agent_checker import CONTRACTS, check_agent
from hgrail_bench.leaderboard.submissions import match_protocol, official_configs

HERE = Path(__file__).resolve().parents[1]


def test_keeps_the_protocol_contract() -> None:
    assert check_agent("hgrail_novelty.agent:CountNovelty") == list(CONTRACTS)


def test_prefers_the_least_tried_goal_in_each_state() -> None:
    task = TaskView.of(ButtonTask.default(), "paper")
    agent = CountNovelty(task, CountNoveltyParams(temperature=1e-3), seed=0)
    nothing, red = np.zeros(6, dtype=bool), np.eye(6, dtype=bool)[0]
    first = [agent.select_goal(nothing) for _ in range(6)]
    assert sorted(first) == list(range(6))  # every goal once before any goal twice
    assert agent.select_goal(red) in range(6)  # a new state: its own counts start at zero
    assert agent.counts.sum() == 7 and agent.bonus(red).min() < agent.bonus(red).max()


def test_its_config_is_the_official_experiment_1() -> None:
    config = load_config(HERE / "novelty.yaml")
    assert config.system_type("novelty") == "hgrail_novelty.agent:CountNovelty"
    assert match_protocol(config, official_configs()) == ("exp1", "")
