"""``bench --runs``: whole runs timed as a user runs them, and their records checked against
the reference entries by the replication rule."""

from __future__ import annotations

import copy
import gzip
import json
from pathlib import Path
from typing import Any

import pytest
import yaml

from hgrail_bench.analysis import bench_runs
from hgrail_bench.analysis.bench_runs import TimedRun, timed_runs
from hgrail_bench.errors import UserError
from hgrail_bench.harness.config import parse_config
from hgrail_bench.leaderboard.replicate import raw_bytes
from hgrail_bench.leaderboard.results_docs import render
from hgrail_bench.leaderboard.submissions import compare_with_references

ROOT = Path(__file__).resolve().parents[1]
ENTRY = ROOT / "leaderboard" / "submissions" / "reference-exp1_random.json.gz"


def test_unknown_benchmarks_are_refused_with_the_known_ones() -> None:
    assert timed_runs("exp1,random-test") == ["exp1", "random-test"]
    with pytest.raises(UserError, match=r"unknown benchmark exp9 .*known: exp1, exp2, random-test"):
        timed_runs("exp1,exp9")


def _run_dir_of_entry(root: Path, seeds: int = 2) -> tuple[Path, dict[str, Any]]:
    """A run directory holding an entry's first seeds as a run of today's code writes them:
    the config resolved (here with a second system), the records with the run's hash."""
    entry = json.loads(gzip.decompress(ENTRY.read_bytes()))
    config = parse_config(entry["config"]).resolved()
    config["systems"]["oracle"] = {"type": "oracle"}  # a run of two systems hashes otherwise
    (root / "raw" / "random").mkdir(parents=True)
    (root / "config.yaml").write_text(yaml.safe_dump(config))
    for submitted in entry["runs"][:seeds]:
        records = {**copy.deepcopy(submitted), "config_hash": "0123456789abcdef"}
        path = root / "raw" / "random" / f"seed_{submitted['seed_index']:03d}.json"
        path.write_bytes(raw_bytes(records))
    return root, entry


def test_a_run_of_the_entrys_experiment_matches_it_and_a_changed_outcome_is_found(
    tmp_path: Path,
) -> None:
    run_dir, entry = _run_dir_of_entry(tmp_path)
    found = compare_with_references("exp1", run_dir)
    assert set(found) == {"random"}  # no reference-exp1_oracle seed in the directory
    assert found["random"]["seeds_compared"] == 2
    assert found["random"]["diverging_seeds"] == 0
    path = run_dir / "raw" / "random" / "seed_001.json"
    records = json.loads(path.read_text())
    records["train"]["success"][7][3] = not records["train"]["success"][7][3]
    path.write_text(json.dumps(records))
    found = compare_with_references("exp1", run_dir)["random"]
    assert found["diverging_seeds"] == 1
    assert found["diverging"][0].startswith(f"seed {entry['runs'][1]['seed_index']}: outcome")
    assert "train.success.7.3" in found["diverging"][0]


def test_a_run_of_another_experiment_does_not_match(tmp_path: Path) -> None:
    run_dir, _ = _run_dir_of_entry(tmp_path, seeds=1)
    config = yaml.safe_load((run_dir / "config.yaml").read_text())
    config["protocol"]["trial_steps"] = 35
    (run_dir / "config.yaml").write_text(yaml.safe_dump(config))
    found = compare_with_references("exp1", run_dir)["random"]
    assert found["diverging_seeds"] == 1
    assert "config_hash" in found["diverging"][0]


def test_a_tiny_run_is_timed_checked_and_its_directory_never_reused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    tiny = TimedRun(
        "two epochs", ("run", "quickstart", "--epochs", "2", "--seeds", "1"), 60.0, "exp1"
    )
    monkeypatch.setitem(bench_runs.RUNS, "tiny", tiny)
    told: list[str] = []
    result = bench_runs.bench_runs(["tiny"], 1, tmp_path, compare_with_references, told.append)
    assert told == ["hgrail-bench run quickstart --epochs 2 --seeds 1 --workers 1"]
    timed = result["runs"]["tiny"]
    assert timed["command"] == told[0]
    assert timed["wall_s"] > 0 and timed["cpu_s"] > 0  # the child's and its workers' CPU
    assert (tmp_path / "tiny" / "raw" / "random" / "seed_000.json").is_file()
    # the quickstart is not exp1: its seeds are compared, and every one differs
    assert {m["seeds_compared"] for m in timed["matches"].values()} == {1}
    assert {m["diverging_seeds"] for m in timed["matches"].values()} == {1}
    assert result["reference"]["before"]["cartpole_v1_steps_per_s"] > 0
    with pytest.raises(UserError, match="exists"):
        bench_runs.bench_runs(["tiny"], 1, tmp_path)


def test_a_failing_run_is_a_one_line_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    broken = TimedRun("no such config", ("run", str(tmp_path / "none.yaml")), 60.0, "exp1")
    monkeypatch.setitem(bench_runs.RUNS, "broken", broken)
    with pytest.raises(UserError, match=r"failed: .*none\.yaml"):
        bench_runs.time_run(broken, 1, tmp_path / "out")


def test_the_runs_block_shows_median_range_references_and_the_check(tmp_path: Path) -> None:
    def bench(
        wall: float, cpu: float, cartpole: int, diverging: int, gap: float = 9.1e-15
    ) -> dict[str, Any]:
        rates = {"cartpole_v1_steps_per_s": cartpole}
        match = {
            "seeds_compared": 20,
            "diverging_seeds": diverging,
            "largest_relative_diagnostic_gap": gap,
        }
        run = {
            "what": "experiment 1",
            "command": "hgrail-bench run configs/exp1.yaml --workers 2",
            "wall_s": wall,
            "cpu_s": cpu,
            "goal_s": 180.0,
            "matches": {"hgrail": match, "mgrail": match},
        }
        return {
            "date": "2026-12-24T01:00:00+00:00",
            "runs": {"exp1": run},
            "reference": {"before": rates, "after": rates},
        }

    (tmp_path / "runs.json").write_text(
        json.dumps([bench(173.4, 330.0, 60000, 0), bench(219.1, 424.0, 36000, 0)])
    )
    text = "<!-- results:runs file=runs.json -->\n<!-- /results -->\n"
    row = render(Path("doc.md"), text, {"entries": []}, tmp_path).splitlines()[3]
    assert row == (
        "| experiment 1 (2 timed, 2026-12-24) | `hgrail-bench run configs/exp1.yaml --workers 2` "
        "| **196 s (173-219)** | 377 s (330-424) | 48,000 (36,000-60,000) | all 40 seeds "
        "identical in every outcome, in each of the 2 timings (diagnostics within 9.1e-15) "
        "| 180 s |"
    )
    (tmp_path / "runs.json").write_text(json.dumps(bench(173.4, 330.0, 60000, 3)))
    row = render(Path("doc.md"), text, {"entries": []}, tmp_path).splitlines()[3]
    assert "6 of 40 seeds differ in an outcome |" in row and "**173 s**" in row
    (tmp_path / "runs.json").write_text(json.dumps(bench(85.4, 163.5, 142865, 0, gap=0.0)))
    row = render(Path("doc.md"), text, {"entries": []}, tmp_path).splitlines()[3]
    assert "all 40 seeds identical in every outcome (diagnostics bit for bit) |" in row
