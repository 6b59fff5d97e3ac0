"""Re-evaluating a run's final agents: same numbers on the same backend, clear errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hgrail_bench.cli.main import main
from hgrail_bench.errors import UserError
from hgrail_bench.harness.config import parse_config
from hgrail_bench.harness.evaluate import evaluate_run, retention_table
from hgrail_bench.harness.runner import run

TINY = {
    "name": "tiny",
    "seeds": 2,
    "protocol": {"epochs": 6, "eval_every": 3, "trials_per_epoch": 4, "trial_steps": 30},
    "systems": {"hgrail": {}, "bandit_mdb": {}, "oracle": {}},
}


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "tiny"
    run(parse_config(TINY), out, workers=1, show_progress=False)
    return out


def test_final_agents_and_timings_are_kept(tiny_run: Path) -> None:
    for system in TINY["systems"]:
        assert sorted(p.name for p in (tiny_run / "agents" / system).iterdir()) == [
            "seed_000.npz",
            "seed_001.npz",
        ]
        timing = json.loads((tiny_run / "timing" / system / "seed_000.json").read_text())
        raw = json.loads((tiny_run / "raw" / system / "seed_000.json").read_text())
        assert timing["train_steps"] == sum(map(sum, raw["train"]["steps"]))
        assert timing["eval_steps"] > 0 and timing["wall_s"] > 0


def test_evaluate_on_the_same_backend_repeats_the_last_evaluation(tiny_run: Path) -> None:
    results = evaluate_run(tiny_run)
    for system, seeds in results.items():
        for result in seeds:
            raw = json.loads(
                (tiny_run / "raw" / system / f"seed_{result['seed_index']:03d}.json").read_text()
            )
            last = raw["evals"][-1]
            assert result["task"] == last["task"] and result["skill"] == last["skill"]
            assert result["epoch"] == last["epoch"] == 6
    stored = tiny_run / "evaluations" / "kinematic" / "hgrail" / "seed_001.json"
    assert json.loads(stored.read_text())["backend"] == "kinematic"
    rows = {row["system"]: row for row in retention_table(results)}
    assert rows["oracle"]["task"]["mean"] == 1.0 and rows["oracle"]["task_kept"] == 1.0


def test_results_of_another_calibration_are_redone(tiny_run: Path) -> None:
    stored = tiny_run / "evaluations" / "kinematic" / "oracle" / "seed_000.json"
    evaluate_run(tiny_run, systems=["oracle"])
    kept = json.loads(stored.read_text())
    stale = {**kept, "calibration": "older", "task": [0.0] * len(kept["task"])}
    stored.write_text(json.dumps(stale))
    evaluate_run(tiny_run, systems=["oracle"])  # redone under the current calibration
    assert json.loads(stored.read_text()) == kept


def test_evaluate_command_prints_the_table(tiny_run: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["evaluate", str(tiny_run), "--systems", "oracle"]) == 0
    out = capsys.readouterr().out
    assert "evaluated on kinematic" in out and "oracle" in out


def test_evaluate_errors(tiny_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(UserError, match="not in the run"):
        evaluate_run(tiny_run, systems=["nope"])
    assert main(["evaluate", str(tmp_path)]) == 2
    assert "not a run directory" in capsys.readouterr().err
    bare = tmp_path / "bare"
    bare.mkdir()
    (bare / "config.yaml").write_text((tiny_run / "config.yaml").read_text())
    with pytest.raises(UserError, match="keeps no final agents"):
        evaluate_run(bare)


def test_evaluate_says_its_progress_per_seed(tiny_run: Path, capsys: pytest.CaptureFixture) -> None:
    for path in (tiny_run / "evaluations").rglob("oracle/*.json"):
        path.unlink()  # evaluated afresh, so that there is progress to report
    assert main(["evaluate", str(tiny_run), "--systems", "oracle"]) == 0
    lines = capsys.readouterr().err.splitlines()
    label = f"evaluate {tiny_run} on kinematic"
    assert [line.split(",")[0] for line in lines] == [
        f"{label}: 1/2 seeds done",
        f"{label}: 2/2 seeds done",
    ]
    assert lines[0].endswith("(oracle seed 0)") and "ETA" in lines[0]
