"""Decoy buttons (``envs/families.py``, ``world.decoys``): they light, they are nobody's
precondition at any point of the schedule, and a world without them is the world it was."""

from __future__ import annotations

import gzip
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from hgrail_bench.envs.families import family_graph, family_tasks
from hgrail_bench.envs.graphs import graph_depth
from hgrail_bench.envs.layout import PALETTE
from hgrail_bench.errors import ConfigError, UserError
from hgrail_bench.harness.config import load_config, parse_config
from hgrail_bench.harness.protocol import UnitRun
from hgrail_bench.harness.suites import SHIPPED_SUITES, load_suite

ROOT = Path(__file__).resolve().parents[1]
#: config hashes of hard suite tasks before decoys existed (a suite without decoys keeps them)
BEFORE_DECOYS = {
    "hard-dev": {"gen_dev_n8_d2_0": "7d342990425391eb", "gen_dev_n12_d8_1": "bb2550fcada7cb20"},
    "hard-test": {"gen_test_n10_d6_0": "5c335996f9b76432"},
}


def _decoys_hold(names: list[str], decoys: list[str], graphs: list[Any]) -> bool:
    """Whether no graph makes any of ``decoys`` a precondition."""
    columns = [names.index(decoy) for decoy in decoys]
    return all(not graph.preconditions[:, columns].any() for graph in graphs)


def test_a_decoy_is_nobodys_precondition_and_may_have_its_own() -> None:
    names = list(PALETTE)
    rng = np.random.default_rng(0)
    own = 0
    for depth in (2, 5, 8):
        for _ in range(20):
            graph = family_graph(names, depth, 3, rng, extra=0.6, decoys=(0, 7, 11))
            assert graph_depth(graph) == depth
            assert graph.preconditions.sum(axis=1).max() <= 3
            assert not graph.preconditions[:, [0, 7, 11]].any()
            own += int(graph.preconditions[[0, 7, 11]].any())
    assert own > 0  # decoys look like tasks: some need buttons of their own


def test_a_decoy_stays_a_decoy_across_every_change() -> None:
    tasks = family_tasks("development", 9, 4, 3, changes=3, epochs=100, decoys=2)
    for task in tasks:
        names = list(task.buttons)
        assert len(task.decoys) == 2 and set(task.decoys) <= set(names)
        graphs = [graph for _, graph in task.graphs]
        assert len(graphs) == 3 and {graph_depth(g) for g in graphs} == {4}
        assert _decoys_hold(names, list(task.decoys), graphs)
    first = family_tasks("development", 9, 4, 1, changes=3, epochs=100, decoys=2)[0]
    assert first.decoys == tasks[0].decoys and first.moves == tasks[0].moves  # a stream
    assert [g.edges() for _, g in first.graphs] == [g.edges() for _, g in tasks[0].graphs]
    with pytest.raises(ValueError, match="3 decoys and depth 6 need at least 10 buttons"):
        family_tasks("test", 9, 6, 1, decoys=3)


def test_a_config_refuses_a_decoy_some_graph_needs() -> None:
    data: dict[str, Any] = {
        "name": "decoys",
        "seeds": 1,
        "protocol": {"epochs": 4, "eval_every": 2},
        "world": {
            "decoys": ["cyan"],
            "schedule": [{"from_epoch": 0, "graph": "G1"}, {"from_epoch": 2, "graph": "G2"}],
        },
        "systems": {"oracle": {}},
    }
    with pytest.raises(ConfigError, match=r"world\.schedule\.1\.graph: 'cyan' is a decoy"):
        parse_config(data)  # G2: blue <- cyan
    data["world"]["schedule"][1]["graph"] = {"red": ["cyan"]} | {"blue": ["red"]}
    with pytest.raises(ConfigError, match="precondition of 'red'"):
        parse_config(data)
    data["world"]["schedule"][1] = {"from_epoch": 2, "buttons": {"cyan": [0.075, -0.35, 0.83]}}
    config = parse_config(data)  # a decoy moves as any button
    assert config.resolved()["world"]["decoys"] == ["cyan"]
    assert parse_config(config.resolved()).config_hash() == config.config_hash()
    for decoys, problem in ((["black"], "unknown button 'black'"), (["cyan"] * 2, "twice")):
        data["world"]["decoys"] = decoys
        with pytest.raises(ConfigError, match=problem):
            parse_config(data)
    assert "decoys" not in load_config(ROOT / "configs/exp1.yaml").resolved()["world"]


@pytest.mark.parametrize("suite", ["scale", "random-test"])
def test_suites_with_reference_entries_keep_their_configs(suite: str) -> None:
    """A committed reference entry's task configs are still the suite's, hash for hash."""
    official = load_suite(suite)
    paths = sorted((ROOT / "leaderboard/submissions").glob(f"reference-{suite}_*.json.gz"))
    assert paths
    for path in paths:
        entry = json.loads(gzip.open(path).read())
        for task, held in entry["tasks"].items():
            assert parse_config(held["config"]).config_hash() == held["config_hash"], task
            mine = official.tasks[task].resolved()
            assert mine["world"] == held["config"]["world"], task
            assert "decoys" not in mine["world"]


@pytest.mark.parametrize("name", ["hard-dev", "hard-test"])
def test_a_hard_suite_without_decoys_is_the_suite_it_was(name: str, tmp_path: Path) -> None:
    data = yaml.safe_load((SHIPPED_SUITES / f"{name}.yaml").read_text())
    assert data["generated_worlds"].pop("decoys") == 1
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    tasks = load_suite(str(path)).tasks
    assert len(tasks) == 22
    for task, config_hash in BEFORE_DECOYS[name].items():
        assert tasks[task].config_hash() == config_hash


@pytest.mark.parametrize("name", ["hard-dev", "hard-test"])
def test_every_world_of_a_hard_suite_has_a_decoy_that_stays_one(name: str) -> None:
    suite = load_suite(name)
    assert len(suite.tasks) >= 20
    for config in suite.tasks.values():
        task = config.task()
        assert len(config.world.decoys) == 1
        graphs = [graph for _, graph in task.schedule.entries]
        assert _decoys_hold(list(task.names), config.world.decoys, graphs)


def test_the_oracle_lights_every_goal_of_a_world_with_decoys() -> None:
    found = family_tasks("test", 7, 3, 1, decoys=2)[0]
    names = list(found.buttons)
    config = parse_config(
        {
            "name": "decoys",
            "seeds": 1,
            "protocol": {"epochs": 2, "eval_every": 1},
            "world": {
                "layout": {"buttons": 7, "seed": found.layout_seed},
                "schedule": [{"from_epoch": 0, "graph": found.graphs[0][1].to_mapping()}],
                "decoys": list(found.decoys),
            },
            "systems": {"oracle": {}},
        }
    )
    assert tuple(config.world.buttons) == tuple(names)
    unit = UnitRun(config, "oracle", 0)
    unit.train_epoch(0)
    unit._evaluate(1)
    evaluation = unit.records["evals"][-1]
    assert len(evaluation["task"]) == 7 and min(evaluation["task"]) == 1.0  # decoys too
    unit.close()


def test_decoys_in_a_suite_spec_are_checked(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    spec = {"split": "test", "sizes": [6], "depths": [3], "per_family": 1, "decoys": -1}
    path.write_text(yaml.safe_dump({"purpose": "x", "generated_worlds": spec}))
    with pytest.raises(UserError, match=r"generated_worlds\.decoys: expected an integer from 0"):
        load_suite(str(path))
    spec["decoys"] = 3  # depth 3 and 3 decoys need 7 buttons: every family skipped
    path.write_text(yaml.safe_dump({"purpose": "x", "generated_worlds": spec}))
    with pytest.raises(UserError, match="no tasks"):
        load_suite(str(path))
