"""Suites: the random graph generator, its splits, suite files, and a tiny suite run."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from hgrail_bench.cli.main import main
from hgrail_bench.envs.graphs import (
    canonical,
    depths,
    graph_depth,
    random_graph,
    split_graphs,
    split_of,
)
from hgrail_bench.envs.task import DEFAULT_BUTTONS, PRESET_GRAPHS, Graph
from hgrail_bench.errors import UserError
from hgrail_bench.harness.config import load_config
from hgrail_bench.harness.suites import SHIPPED_SUITES, load_suite


def test_depth_is_the_longest_precondition_chain() -> None:
    g1 = Graph.from_mapping(DEFAULT_BUTTONS, PRESET_GRAPHS["G1"])
    assert depths(g1) == [0, 1, 2, 3, 0, 1] and graph_depth(g1) == 3
    # a shortcut does not shorten the chain: cyan <- red directly and via green, blue
    shortcut = {"green": ["red"], "blue": ["green"], "cyan": ["blue", "red"]}
    assert graph_depth(Graph.from_mapping(DEFAULT_BUTTONS, shortcut)) == 3


@pytest.mark.parametrize("depth", [0, 1, 3, 5])
def test_random_graphs_have_exactly_the_depth_asked_for(depth: int) -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        graph = random_graph(DEFAULT_BUTTONS, depth, rng)
        assert graph_depth(graph) == depth and not graph.find_cycle()


def test_a_depth_beyond_the_buttons_is_refused() -> None:
    with pytest.raises(ValueError, match="at least 4 buttons"):
        random_graph(("a", "b", "c"), 3, np.random.default_rng(0))


def test_the_generator_is_deterministic_and_prefix_stable() -> None:
    first = [canonical(g) for g in split_graphs("development", 2, 3)]
    assert first == [canonical(g) for g in split_graphs("development", 2, 3)]
    # asking for more graphs extends the list, it does not change the first ones
    assert [canonical(g) for g in split_graphs("development", 2, 5)][:3] == first
    assert len(set(first)) == 3


def test_splits_are_disjoint_and_defined_by_the_seed() -> None:
    for depth in (1, 2, 3, 4, 5):
        dev = {canonical(g) for g in split_graphs("development", depth, 8)}
        test = {canonical(g) for g in split_graphs("test", depth, 8)}
        assert len(dev) == len(test) == 8 and not dev & test
    graph = split_graphs("test", 3, 1)[0]
    assert split_of(graph) == "test"
    # another generator seed is another benchmark: its splits differ
    other = [canonical(g) for g in split_graphs("test", 3, 4, seed=1)]
    assert other != [canonical(g) for g in split_graphs("test", 3, 4)]


def test_shipped_suites_load_and_the_paper_suite_is_the_papers_configs() -> None:
    names = sorted(p.stem for p in SHIPPED_SUITES.glob("*.yaml"))
    assert names == [
        "hard-dev",
        "hard-test",
        "nonstationary",
        "paper",
        "random-dev",
        "random-test",
        "scale",
        "structure",
    ]
    paper = load_suite("paper")
    for task in ("exp1", "exp2"):
        config = load_config(SHIPPED_SUITES.parent / f"{task}.yaml")
        assert paper.tasks[task].config_hash() == config.config_hash()
    dev, test = load_suite("random-dev"), load_suite("random-test")
    assert len(dev.tasks) == len(test.tasks) == 10

    def graphs(suite: Any) -> set[str]:
        return {canonical(c.task().schedule.entries[0][1]) for c in suite.tasks.values()}

    assert not graphs(dev) & graphs(test)
    by_depth = [graph_depth(c.task().schedule.entries[0][1]) for c in test.tasks.values()]
    assert sorted(by_depth) == [1, 1, 2, 2, 3, 3, 4, 4, 5, 5]


def _write(path: Path, data: Any) -> str:
    path.write_text(yaml.safe_dump(data))
    return str(path)


@pytest.mark.parametrize(
    ("suite", "message"),
    [
        ({"tasks": {"a": {}}}, "purpose"),
        ({"purpose": "p", "tasks": {"a": {}}, "colour": 1}, "unknown key 'colour'"),
        ({"purpose": "p"}, "no tasks"),
        ({"purpose": "p", "tasks": {"a": {"protocol": {"epochs": 0}}}}, "tasks.a: protocol.epochs"),
        ({"purpose": "p", "tasks": {"a": {"config": "nosuch.yaml"}}}, "cannot read config"),
        ({"purpose": "p", "random_graphs": {"split": "train"}}, "random_graphs.split"),
        ({"purpose": "p", "random_graphs": {"split": "test", "depths": [9]}}, "depth 9"),
        ({"purpose": "p", "tasks": {"a b": {}}}, "task name 'a b'"),
    ],
)
def test_bad_suites_are_refused_in_one_line(
    tmp_path: Path, suite: dict[str, Any], message: str
) -> None:
    suite.setdefault("defaults", {"systems": {"random": {}}})
    with pytest.raises(UserError, match=message):
        load_suite(_write(tmp_path / "bad.yaml", suite))


def test_an_unknown_suite_name_lists_the_known_ones() -> None:
    with pytest.raises(UserError, match="known: hard-dev, hard-test, nonstationary, paper"):
        load_suite("nosuch")


def test_tiny_suite_runs_resumes_and_reports_per_task(
    tmp_path: Path, tiny_data: dict[str, Any], capsys: pytest.CaptureFixture[str]
) -> None:
    defaults = {k: v for k, v in tiny_data.items() if k != "name"}
    suite = {
        "purpose": "a tiny suite for the test",
        "defaults": defaults,
        "tasks": {
            "stationary": {},
            "changing": {
                "world": {
                    "schedule": [{"from_epoch": 0, "graph": "G1"}, {"from_epoch": 2, "graph": "G2"}]
                }
            },
        },
        "random_graphs": {"split": "development", "depths": [2], "per_depth": 1},
    }
    path = _write(tmp_path / "tiny_suite.yaml", suite)
    out = tmp_path / "suite"
    argv = ["run", "--suite", path, "--out", str(out), "--workers", "1", "--quiet"]
    assert main([*argv, "--seeds", "1", "--epochs", "4"]) == 0
    printed = capsys.readouterr().out
    tasks = ("stationary", "changing", "rand_dev_d2_0")
    for task in tasks:
        assert task in printed
        summary = json.loads((out / "tasks" / task / "summary.json").read_text())
        assert summary["systems"]["oracle"]["task_competence"]["final"]["mean"] == 1.0
    assert "a tiny suite for the test" in printed
    manifest = json.loads((out / "suite.json").read_text())
    assert set(manifest["tasks"]) == set(tasks)
    # a rerun recomputes nothing; each task is a normal run directory for report
    raw = out / "tasks" / "changing" / "raw" / "oracle" / "seed_000.json"
    stamp = raw.stat().st_mtime_ns
    assert main([*argv, "--seeds", "1", "--epochs", "4"]) == 0
    assert raw.stat().st_mtime_ns == stamp
    assert main(["report", str(out / "tasks" / "changing")]) == 0
    # the same directory with another budget is another suite: refused
    assert main([*argv, "--seeds", "1", "--epochs", "3"]) == 2
    assert "holds another suite" in capsys.readouterr().err


def test_run_needs_a_config_or_a_suite(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--quiet"]) == 2
    assert main(["run", "configs/quickstart.yaml", "--suite", "paper"]) == 2
    assert main(["run", "--suite", "paper", "--systems", "oracle"]) == 2
    err = capsys.readouterr().err
    assert "not both" in err and "--systems: oracle not in task exp1" in err


def test_a_suite_directory_resumes_with_a_subset_of_its_systems(
    tmp_path: Path, tiny_data: dict[str, Any], capsys: pytest.CaptureFixture[str]
) -> None:
    defaults = {k: v for k, v in tiny_data.items() if k != "name"}
    suite = {"purpose": "two tasks", "defaults": defaults, "tasks": {"a": {}, "b": {}}}
    path = _write(tmp_path / "two.yaml", suite)
    out = tmp_path / "suite"
    argv = ["run", "--suite", path, "--out", str(out), "--workers", "1", "--quiet"]
    argv += ["--seeds", "1", "--epochs", "2"]
    assert main(argv) == 0
    kept = out / "tasks" / "b" / "raw" / "oracle" / "seed_000.json"
    redone = out / "tasks" / "b" / "raw" / "random" / "seed_000.json"
    stamp, before = kept.stat().st_mtime_ns, redone.read_bytes()
    redone.unlink()  # as if the run had stopped before random's seed on task b
    assert main([*argv, "--systems", "random"]) == 0
    assert redone.read_bytes() == before and kept.stat().st_mtime_ns == stamp
    capsys.readouterr()
    assert main([*argv, "--systems", "random", "--set", "systems.random.actions=reach"]) == 2
    assert "holds another suite" in capsys.readouterr().err


def test_the_suite_table_has_every_change_s_drop_and_recovery(tiny_data: dict[str, Any]) -> None:
    import io

    from rich.console import Console

    from hgrail_bench.analysis.suite_report import suite_table
    from hgrail_bench.harness.config import parse_config
    from hgrail_bench.harness.suites import Suite

    schedule = [{"from_epoch": 0, "graph": "G1"}, {"from_epoch": 2, "graph": "G2"}]
    schedule.append({"from_epoch": 4, "graph": "G1"})
    twice = parse_config({**tiny_data, "world": {"schedule": schedule}})
    agg = {"mean": 0.25, "ci95": [0.2, 0.3]}
    metrics = {f"{key}@{c}": agg for key in ("drop", "recovery_epochs") for c in (2, 4)}
    summaries = {"twice": {"systems": {"oracle": {"seeds": 1, "task_competence": metrics}}}}
    table = suite_table(Suite("s", "a suite", {"twice": twice}), summaries)
    console = Console(file=io.StringIO(), width=400, color_system=None)
    console.print(table)
    text = console.file.getvalue()
    for header in ("drop @2", "recovery epochs @2", "drop @4", "recovery epochs @4"):
        assert header in text
    assert text.count("0.25 [0.20, 0.30]") == 2 and text.count("0 [0, 0]") == 2
