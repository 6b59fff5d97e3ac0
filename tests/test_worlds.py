"""Worlds of any size (``envs/layout.py``), graph families (``envs/families.py``), the suites
built on them (hard-dev, hard-test, scale) and ``bench --scale``."""

from __future__ import annotations

import gzip
import itertools
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hgrail_bench.analysis.bench_scale import bench_scale, growth_exponent
from hgrail_bench.envs.families import family_graph, family_split, family_tasks, structure_key
from hgrail_bench.envs.graphs import graph_depth
from hgrail_bench.envs.gym_env import ButtonsEnv
from hgrail_bench.envs.layout import MAX_BUTTONS, PALETTE, TABLE_CELLS, generate_layout
from hgrail_bench.envs.options import ButtonOptionsEnv
from hgrail_bench.envs.task import DEFAULT_POSITIONS, ButtonTask, Graph
from hgrail_bench.errors import ConfigError
from hgrail_bench.harness.config import load_config, parse_config
from hgrail_bench.harness.protocol import UnitRun
from hgrail_bench.harness.suites import load_suite

ROOT = Path(__file__).resolve().parents[1]


def _world(n: int, seed: int, graph: dict[str, list[str]]) -> dict[str, Any]:
    return {
        "name": "worlds",
        "seeds": 1,
        "protocol": {"epochs": 2, "eval_every": 1},
        "world": {
            "layout": {"buttons": n, "seed": seed},
            "schedule": [{"from_epoch": 0, "graph": graph}],
        },
        "systems": {"random": {}, "oracle": {}, "hgrail": {}},
    }


def test_a_generated_world_is_drawn_from_its_seed_and_fits_the_table() -> None:
    assert all(tuple(p) in TABLE_CELLS for p in DEFAULT_POSITIONS.values())  # the paper's six
    for n, seed in itertools.product((4, 8, 12), (0, 1, 7)):
        layout = generate_layout(n, seed)
        assert layout == generate_layout(n, seed)
        assert len(layout) == n and set(layout) <= set(PALETTE)
        positions = np.array(list(layout.values()))
        gaps = [np.linalg.norm(a - b) for a, b in itertools.combinations(positions, 2)]
        assert min(gaps) > 2 * 0.03  # more than twice the press radius: one press, one cap
    assert generate_layout(8, 0) != generate_layout(8, 1)
    with pytest.raises(ValueError, match="1 to 12 buttons"):
        generate_layout(MAX_BUTTONS + 1, 0)


def test_a_config_layout_gives_the_generated_buttons_and_reads_back_the_same() -> None:
    names = list(generate_layout(8, 3))
    config = parse_config(_world(8, 3, {names[1]: [names[0]]}))
    assert tuple(config.world.buttons) == tuple(names)
    again = parse_config(config.resolved())  # a run directory's config, read back
    assert again.config_hash() == config.config_hash()
    moved = config.resolved()
    moved["world"]["buttons"][names[0]] = [0.3, 0.1, 0.83]
    with pytest.raises(ConfigError, match=r"differs from the world world\.layout generates"):
        parse_config(moved)
    no_graph = _world(8, 3, {})
    del no_graph["world"]["schedule"]
    with pytest.raises(ConfigError, match="needs its graphs: its buttons are " + names[0]):
        parse_config(no_graph)


def test_the_paper_world_configs_hash_as_their_committed_records() -> None:
    """The six-button world is the default, unchanged: a committed reference entry's config
    still hashes to the hash it was recorded under, and exp1's world is that world."""
    entry = json.loads(
        gzip.open(ROOT / "leaderboard/submissions/reference-exp1_hgrail.json.gz").read()
    )
    recorded = parse_config(entry["config"])
    assert recorded.config_hash() == entry["config_hash"]
    config = load_config(ROOT / "configs/exp1.yaml")
    assert config.resolved()["world"] == entry["config"]["world"]
    assert "layout" not in config.resolved()["world"]


def test_every_interface_takes_a_world_of_eight_buttons() -> None:
    task = ButtonTask.generated(8, 2, None)
    assert task.n == 8
    env = ButtonsEnv(task=task)
    observation, _ = env.reset(seed=0)
    assert observation.shape == (16,)  # a distance and a lit state per button
    env.step(env.action_space.sample())
    options = ButtonOptionsEnv(task=task)
    options.reset(seed=0)
    options.step(3)
    assert options.action_space.n == 8
    names = list(task.names)
    config = parse_config(_world(8, 2, {names[2]: [names[0], names[1]]}))
    unit = UnitRun(config, "oracle", 0)
    unit.train_epoch(0)
    unit._evaluate(1)
    evaluation = unit.records["evals"][-1]
    assert len(evaluation["task"]) == 8 and min(evaluation["task"]) == 1.0  # the oracle lights all
    unit.close()


def test_the_torchrl_env_takes_a_generated_task() -> None:
    pytest.importorskip("torchrl")
    from hgrail_bench.envs.torchrl_env import ButtonWorldEnv

    task = ButtonTask.generated(10, 0, None)
    env = ButtonWorldEnv(batch_size=4, task=task)
    state = env.reset()
    assert state["lit"].shape == (4, 10)


def test_a_family_graph_has_its_depth_and_fan_in() -> None:
    names = list(PALETTE)
    rng = np.random.default_rng(0)
    for depth in (2, 5, 8, 11):
        for _ in range(20):
            graph = family_graph(names, depth, 3, rng, extra=0.6)
            assert graph_depth(graph) == depth
            assert graph.preconditions.sum(axis=1).max() <= 3


def test_the_structure_key_ignores_names_and_sees_structure() -> None:
    names = list(PALETTE)[:8]
    graph = family_graph(names, 4, 3, np.random.default_rng(1))
    order = np.random.default_rng(2).permutation(8)
    relabelled = Graph.from_mapping(
        names,
        {
            names[order[b]]: [names[order[p]] for p in np.flatnonzero(graph.preconditions[b])]
            for b in range(8)
        },
    )
    assert structure_key(relabelled) == structure_key(graph)
    assert family_split(relabelled) == family_split(graph)
    chain = Graph.from_mapping(names[:3], {names[1]: [names[0]], names[2]: [names[1]]})
    fork = Graph.from_mapping(names[:3], {names[1]: [names[0]], names[2]: [names[0]]})
    assert structure_key(chain) != structure_key(fork)


def test_the_hard_suites_are_disjoint_by_structure_and_big_enough() -> None:
    dev, test = load_suite("hard-dev"), load_suite("hard-test")
    keys: dict[str, set[str]] = {}
    for suite in (dev, test):
        assert len(suite.tasks) >= 20
        keys[suite.name] = set()
        for config in suite.tasks.values():
            task = config.task()
            assert 8 <= task.n <= 12
            assert config.world.layout is not None
            graphs = [graph for _, graph in task.schedule.entries]
            assert len(graphs) == 3 and len(task.schedule.moves) == 1  # graph, move, graph
            assert len({graph_depth(g) for g in graphs}) == 1
            assert max(int(g.preconditions.sum(axis=1).max()) for g in graphs) <= 3
            keys[suite.name] |= {structure_key(g) for g in graphs}
    assert not keys["hard-dev"] & keys["hard-test"]  # no graph of one is a relabelled other's
    assert max(graph_depth(c.task().schedule.entries[0][1]) for c in test.tasks.values()) == 8


def test_the_scale_suite_is_one_family_at_four_sizes() -> None:
    suite = load_suite("scale")
    sizes = sorted({config.task().n for config in suite.tasks.values()})
    assert sizes == [6, 8, 10, 12]
    assert {graph_depth(c.task().schedule.entries[0][1]) for c in suite.tasks.values()} == {3}


def test_family_tasks_are_a_stream() -> None:
    """The k-th task of a family is the same whatever else is asked for."""
    three = family_tasks("test", 9, 4, 3, changes=2, epochs=100)
    first = family_tasks("test", 9, 4, 1, changes=2, epochs=100)[0]
    assert first.buttons == three[0].buttons and first.moves == three[0].moves
    assert [g.edges() for _, g in first.graphs] == [g.edges() for _, g in three[0].graphs]
    assert [epoch for epoch, _ in three[0].graphs] == [0, 33]
    assert [epoch for epoch, _ in three[0].moves] == [66]


def test_bench_scale_times_each_size_beside_the_paper_world() -> None:
    result = bench_scale(epochs=1, evaluations=1, sizes=(6, 8), systems=("random",))
    rows = result["systems"]["random"]["worlds"]
    assert set(rows) == {"paper", "6", "8"}
    assert all(row["ms_per_epoch"] > 0 for row in rows.values())
    assert growth_exponent((6, 12), [1.0, 4.0]) == 2.0


def test_the_camera_refuses_buttons_it_cannot_tell_apart() -> None:
    pytest.importorskip("robosuite")
    data = _world(12, 0, {})
    data["backend"], data["world"]["perception"] = "robosuite", "camera"
    data["systems"] = {"oracle": {}}
    with pytest.raises(ConfigError, match=r"world\.buttons: .*for the camera"):
        parse_config(data)
    data["world"] = {"perception": "camera"}  # the paper's six: apart in hue
    assert parse_config(data).world.perception == "camera"


def test_open_problems_name_the_world_sizes_no_entry_solves() -> None:
    from hgrail_bench.leaderboard.tracks import LEARNT, open_problems_line

    best = {
        "0": (1.0, "a / hgrail"),
        "3": (0.4, "a / hgrail"),
        "12 buttons": (0.39, "a / hgrail"),
        "6 buttons": (0.95, "b / mgrail"),
    }
    line = open_problems_line(LEARNT, best, 0.9)
    assert line.endswith(
        "goals of depth 3 (best: a / hgrail 0.40); the worlds of 12 buttons (best: a / hgrail "
        "0.39)."
    )
    solved = {"0": (1.0, "a"), "8 buttons": (0.95, "a")}
    assert "every goal depth and world size has an entry" in open_problems_line(LEARNT, solved, 0.9)
    assert "every goal depth has" in open_problems_line(LEARNT, {"0": (1.0, "a")}, 0.9)


@pytest.mark.parametrize("name", ["hard-dev", "hard-test"])
def test_every_goal_of_a_hard_suite_is_in_the_oracles_reach(name: str) -> None:
    """The oracle lights one button a trial: a goal and all its ancestors must fit in the K
    trials of an epoch, or the privileged bound itself could not reach it (``scale`` keeps the
    paper's K = 8, docs/suites.md)."""
    for task, config in load_suite(name).tasks.items():
        for _, graph in config.task().schedule.entries:
            presses = int(graph.ancestors().sum(axis=1).max()) + 1
            assert presses <= config.protocol.trials_per_epoch, (task, presses)
