"""The common protocol: budgets, evaluation, determinism and exact resumption."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from hgrail_bench.harness.config import RunConfig, parse_config
from hgrail_bench.harness.protocol import (
    GoalOutOfRange,
    UnitRun,
    checked_goal,
    evaluate,
    unit_seeds,
)


def test_oracle_is_perfect_and_random_is_far_below(tiny_config: RunConfig) -> None:
    oracle = UnitRun(tiny_config, "oracle", 0).run()
    random = UnitRun(tiny_config, "random", 0).run()
    assert [e["task_competence"] for e in oracle["evals"]] == [1.0] * 4
    assert [e["skill_competence"] for e in oracle["evals"]] == [1.0] * 4
    assert all(all(epoch) for epoch in oracle["train"]["success"])
    assert max(e["task_competence"] for e in random["evals"]) <= 0.5


def test_records_follow_the_budgets(tiny_config: RunConfig) -> None:
    records = UnitRun(tiny_config, "random", 1).run()
    train = records["train"]
    assert records["epochs_done"] == 6
    assert [len(epoch) for epoch in train["goal"]] == [8] * 6
    assert all(1 <= steps <= 70 for epoch in train["steps"] for steps in epoch)
    # a failed trial always runs to the timeout
    for steps, successes in zip(train["steps"], train["success"], strict=True):
        assert all(s == 70 for s, ok in zip(steps, successes, strict=True) if not ok)
    assert [e["epoch"] for e in records["evals"]] == [0, 2, 4, 6]


def test_naive_reach_has_skill_but_not_task_competence(tiny_data: dict[str, Any]) -> None:
    tiny_data["systems"] = {"random": {"actions": "reach"}}
    config = parse_config(tiny_data)
    unit = UnitRun(config, "random", 0)
    result = evaluate(
        unit.agent,
        unit.eval_world,
        config.task().schedule.graph_at(0),
        config,
        np.random.default_rng(0),
    )
    assert result.skill.tolist() == [1.0] * 6
    # from a reset world a naive reach lights only the buttons without preconditions
    assert result.task.tolist() == [1.0, 0.0, 0.0, 0.0, 1.0, 0.0]


def test_oracle_follows_a_schedule_change(tiny_data: dict[str, Any]) -> None:
    tiny_data["world"] = {
        "schedule": [{"from_epoch": 0, "graph": "G1"}, {"from_epoch": 3, "graph": "G2"}]
    }
    records = UnitRun(parse_config(tiny_data), "oracle", 0).run()
    assert [e["task_competence"] for e in records["evals"]] == [1.0] * 4


def test_same_seed_same_records(tiny_config: RunConfig) -> None:
    assert UnitRun(tiny_config, "random", 0).run() == UnitRun(tiny_config, "random", 0).run()
    assert UnitRun(tiny_config, "random", 0).run() != UnitRun(tiny_config, "random", 1).run()
    assert unit_seeds(0, 0) != unit_seeds(0, 1)


def test_resume_from_checkpoint_gives_the_same_records(
    tiny_config: RunConfig, tmp_path: Path
) -> None:
    whole = UnitRun(tiny_config, "random", 0).run()
    checkpoint = tmp_path / "ckpt.npz"

    class Stop(Exception):
        pass

    def stop_after_three(done: int) -> None:
        if done == 3:
            raise Stop

    try:
        UnitRun(tiny_config, "random", 0, checkpoint).run(stop_after_three)
    except Stop:
        pass
    assert checkpoint.exists()
    resumed = UnitRun(tiny_config, "random", 0, checkpoint)
    assert resumed.records["epochs_done"] == 3
    assert resumed.run() == whole


def test_evaluations_record_the_executed_chains(tiny_config: RunConfig) -> None:
    """The oracle lights each goal's ancestors in order, then the goal: one trial each."""
    records = UnitRun(tiny_config, "oracle", 0).run()
    graph = tiny_config.task().schedule.graph_at(0)
    for evaluation in records["evals"]:
        for goal, (order, subgoals) in enumerate(
            zip(evaluation["task_lit_order"], evaluation["task_subgoals"], strict=True)
        ):
            assert order == subgoals and order[-1] == goal
            assert sorted(order[:-1]) == np.flatnonzero(graph.ancestors()[goal]).tolist()


def test_a_goal_out_of_range_is_a_one_line_error_naming_the_system(
    tmp_path: Path, tiny_data: dict[str, Any], capsys: pytest.CaptureFixture[str]
) -> None:
    from hgrail_bench.cli.main import main

    tiny_data["systems"] = {"mine": {"type": "test_agent_checker:ChoosesNinetyNine"}}
    with pytest.raises(GoalOutOfRange, match=r"^system 'mine': select_goal returned 99, not"):
        UnitRun(parse_config(tiny_data), "mine", 0).run()
    config = tmp_path / "bad.yaml"
    config.write_text(yaml.safe_dump(tiny_data))
    argv = ["run", str(config), "--out", str(tmp_path / "run"), "--workers", "1", "--quiet"]
    assert main(argv) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "select_goal returned 99" in error


@pytest.mark.parametrize("goal", [6, -1, 2.0, True, None])
def test_checked_goal_takes_only_button_indices(goal: Any) -> None:
    with pytest.raises(GoalOutOfRange):
        checked_goal(goal, 6, "mine", "select_goal")
    assert checked_goal(np.int64(5), 6, "mine", "select_goal") == 5
