"""Aggregates across the tasks of a suite (rliable): the numbers on known scores, and report
and compare of a tiny suite run end to end."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from scipy.stats import trim_mean

from hgrail_bench.analysis import aggregate
from hgrail_bench.cli.main import main


def test_iqm_and_mean_are_over_every_seed_and_task() -> None:
    rng = np.random.default_rng(0)
    scores = {"a": rng.random((5, 3)), "b": rng.random((5, 3))}
    found = aggregate.interval_estimates(scores, reps=200)
    for name, matrix in scores.items():
        iqm, mean = found[name]["IQM"], found[name]["mean"]
        assert iqm.point == pytest.approx(trim_mean(matrix.ravel(), 0.25))
        assert mean.point == pytest.approx(matrix.mean())
        assert iqm.lo <= iqm.point <= iqm.hi and mean.lo <= mean.point <= mean.hi


def test_the_resample_statistic_is_rliables_to_the_bit() -> None:
    # Committed leaderboard numbers were computed with rliable's own functions.
    from rliable import metrics

    rng = np.random.default_rng(1)
    for seeds, tasks in [(1, 1), (3, 1), (5, 3), (10, 10), (20, 7)]:
        for matrix in (rng.random((seeds, tasks)), rng.integers(0, 9, (seeds, tasks)) / 8):
            expected = [metrics.aggregate_iqm(matrix), metrics.aggregate_mean(matrix)]
            assert aggregate._iqm_and_mean(matrix).tolist() == expected


def test_the_bootstrap_is_deterministic_and_leaves_the_global_generator_alone() -> None:
    scores = {"a": np.random.default_rng(1).random((6, 4))}
    np.random.seed(123)
    expected_next = np.random.random()
    np.random.seed(123)
    first = aggregate.interval_estimates(scores, reps=300)
    assert np.random.random() == expected_next  # the global state was restored
    assert aggregate.interval_estimates(scores, reps=300) == first
    assert aggregate.interval_estimates(scores, reps=300, seed=1) != first


def test_a_systems_interval_does_not_depend_on_the_others_estimated_with_it() -> None:
    rng = np.random.default_rng(2)
    scores = {"a": rng.random((6, 4)), "b": rng.random((6, 4))}
    together = aggregate.interval_estimates(scores, reps=300)
    for name, matrix in scores.items():
        assert aggregate.interval_estimates({name: matrix}, reps=300)[name] == together[name]


def test_probability_of_improvement() -> None:
    low = np.zeros((4, 2))
    high = np.ones((4, 2))
    found = aggregate.probability_of_improvement(
        {"high": high, "low": low, "same": low.copy()}, ["high", "low", "same"], reps=100
    )
    assert list(found) == [("high", "low"), ("high", "same"), ("low", "same")]
    assert found[("high", "low")].point == 1.0
    assert found[("low", "same")].point == 0.5  # ties count half


def test_performance_profile_is_the_fraction_of_runs_above_tau() -> None:
    scores = {"a": np.array([[0.0, 0.5], [1.0, 1.0]])}
    profiles, bands = aggregate.performance_profiles(scores, reps=50)
    taus = aggregate.PROFILE_TAUS
    assert profiles["a"][0] == 0.75  # three of four runs above 0
    assert profiles["a"][np.searchsorted(taus, 0.5)] == 0.5  # strictly above 0.5: two
    assert bands["a"].shape == (2, len(taus))


def test_score_matrices_keep_complete_systems_and_the_fewest_seeds() -> None:
    per_seed = {
        "a": {"t1": [0.1, 0.2, 0.3], "t2": [0.4, 0.5]},
        "b": {"t1": [1.0, 1.0]},  # no t2: left out
    }
    scores = aggregate.score_matrices(per_seed, ["t1", "t2"])
    assert list(scores.matrices) == ["a"]
    assert scores.seeds == 2
    np.testing.assert_array_equal(scores.matrices["a"], [[0.1, 0.4], [0.2, 0.5]])


def _tiny_suite(tmp_path: Path, tiny_data: dict[str, Any]) -> str:
    defaults = {k: v for k, v in tiny_data.items() if k != "name"}
    suite = {
        "purpose": "a tiny suite for the aggregates",
        "defaults": defaults,
        "tasks": {
            "g1": {},
            "chain_1": {"world": {"schedule": [{"from_epoch": 0, "graph": {"green": ["red"]}}]}},
        },
    }
    path = tmp_path / "tiny_suite.yaml"
    path.write_text(yaml.safe_dump(suite))
    return str(path)


def test_a_suite_reports_its_aggregates_by_depth_and_writes_the_plots(
    tmp_path: Path, tiny_data: dict[str, Any], capsys: pytest.CaptureFixture[str]
) -> None:
    suite = _tiny_suite(tmp_path, tiny_data)
    out = tmp_path / "suite"
    argv = ["run", "--suite", suite, "--out", str(out), "--workers", "1", "--quiet"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    for words in (
        "across tasks and seeds",
        "task competence: IQM",
        "skill competence: mean",
        "2 tasks x 2 seeds",
        "depth 0 (2 tasks)",
        "depth 3 (1 tasks)",  # only G1 has a goal of depth 3
        "Probability of improvement",
        "final by depth 0/1/2/3",
    ):
        assert words in printed, words
    found = json.loads((out / "aggregate.json").read_text())
    oracle = found["final"]["task_competence"]["oracle"]
    assert oracle["IQM"]["value"] == 1.0 and oracle["mean"]["ci95"] == [1.0, 1.0]
    assert found["final_task_competence_by_depth"]["3"]["tasks"] == ["g1"]
    assert found["probability_of_improvement"][0]["x"] == "oracle"
    names = {p.name for p in (out / "plots").glob("*.png")}
    assert names == {
        "performance_profile_task_competence.png",
        "performance_profile_skill_competence.png",
        "aggregate_curve_task_competence.png",
        "probability_of_improvement.png",
    }
    # report again: the same numbers, byte for byte (the bootstrap's state is fixed)
    before = (out / "aggregate.json").read_bytes()
    assert main(["report", str(out)]) == 0
    assert (out / "aggregate.json").read_bytes() == before
    # two suites of the same tasks compare by their aggregates; a run directory does not mix in
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    assert main(["compare", str(out), str(copy)]) == 0
    printed = capsys.readouterr().out
    assert f"{out}/oracle" in printed and f"{copy}/random" in printed
    assert main(["compare", str(out), str(out / "tasks" / "g1")]) == 2
    assert "not a mix" in capsys.readouterr().err
