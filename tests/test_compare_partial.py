"""``compare RUN --references PROTOCOL`` with a run of fewer seeds than the references: their
rows cut to the run's seeds (the same seeds), labelled partial; fewer epochs refused."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

from hgrail_bench.cli.main import main
from hgrail_bench.leaderboard import schema as leaderboard_schema
from hgrail_bench.leaderboard import submissions as leaderboard

#: a tiny official experiment 1 of three seeds, the references' protocol
TINY_EXP1: dict[str, Any] = {
    "name": "exp1",
    "seeds": 3,
    "world": {"schedule": [{"from_epoch": 0, "graph": "G1"}]},
    "protocol": {"epochs": 2, "trials_per_epoch": 4, "trial_steps": 40, "eval_every": 1},
    "metrics": {"bootstrap": 50},
    "systems": {"random": {}, "hgrail": {}},
}


@pytest.fixture
def sandbox(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A working directory whose official exp1 is :data:`TINY_EXP1`, its references those of
    a 3-seed run of random (whose numbers vary by seed)."""
    (tmp_path / "configs").mkdir()
    (tmp_path / "configs" / "exp1.yaml").write_text(yaml.safe_dump(TINY_EXP1))
    (tmp_path / "leaderboard" / "submissions").mkdir(parents=True)
    monkeypatch.setattr(leaderboard_schema, "DEFAULT_OFFICIAL_DIR", tmp_path / "configs")
    monkeypatch.setattr(
        leaderboard_schema, "DEFAULT_SUBMISSIONS_DIR", tmp_path / "leaderboard" / "submissions"
    )
    monkeypatch.chdir(tmp_path)
    argv = ["run", "configs/exp1.yaml", "--systems", "random", "--out", "runs/ref"]
    assert main([*argv, "--workers", "1", "--quiet"]) == 0
    leaderboard.submit(tmp_path / "runs" / "ref", "random", None, "reference-exp1")
    return tmp_path


def _cells(output: str, label: str) -> list[str]:
    line = next(line for line in output.splitlines() if line.startswith(f"│ {label} "))
    return [cell.strip() for cell in line.strip("│").split("│")]


def test_a_run_of_fewer_seeds_compares_with_the_same_seeds_of_the_references(
    sandbox: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["run", "configs/exp1.yaml", "--systems", "random", "--seeds", "2", "--out", "mine"]
    assert main([*argv, "--workers", "1", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["compare", "mine", "--references", "exp1"]) == 0
    output = capsys.readouterr().out
    mine, reference = _cells(output, "mine/random"), _cells(output, "reference-exp1/random")
    # label, track, seeds, then the figures
    assert mine[1] == reference[1] == "learnt skills"
    assert mine[2] == "2" and reference[2] == "2 of 3"
    # the same system on the same seeds: every number the same, CIs included
    assert mine[3:] == reference[3:]
    partial = "partial: a submitted row of 'k of n' seeds holds only the runs' 2 seeds"
    assert f"{partial} (seed indices 0-1), the same seeds as theirs" in output


def test_a_run_of_fewer_epochs_is_refused_in_one_line(
    sandbox: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["run", "configs/exp1.yaml", "--systems", "random", "--epochs", "1", "--out", "short"]
    assert main([*argv, "--seeds", "1", "--workers", "1", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["compare", "short", "--references", "exp1"]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("hgrail-bench compare: error: short ran 1 epochs, ")
    assert line.endswith(
        "2: a run of fewer epochs cannot be compared (its final numbers are of another "
        "budget); rerun it with --epochs 2"
    )
