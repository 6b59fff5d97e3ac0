"""What a newcomer gets wrong (issue 44), one small test each: every mistake ends in one line
on stderr and exit code 2, never a traceback or a silently wrong number, and whatever was
finished before it is kept."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest
import yaml

from hgrail_bench.agents import registry
from hgrail_bench.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
SUBMISSIONS = ROOT / "leaderboard" / "submissions"


def one_line_error(capsys: pytest.CaptureFixture[str], code: int) -> str:
    """The single stderr line of a refused command (asserting exit code 2 and no traceback)."""
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    return lines[0]


# -- the plain install (no torchrl extra) ---------------------------------------------------


def test_declarations_table_is_the_classes() -> None:
    """The registry's static declarations (read where an extra is missing) are the classes'."""
    for name in registry.TARGETS:
        if registry.missing_extra(name):
            continue  # cannot be imported here; its entry is checked where the extra is
        cls = registry.load(name)
        found = registry.declaration(name)
        assert found.scripted_motion == bool(cls.scripted_motion), name
        assert found.perception == cls.perception, name
        assert found.privileged == tuple(cls.privileged), name
    assert set(registry.DECLARATIONS) == set(registry.TARGETS)


def test_leaderboard_without_the_torchrl_extra(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The README's install has no tensordict: hgrail_torchrl's reference is listed with its
    numbers (from its records) and the missing extra named, not a ModuleNotFoundError."""
    for module in ("tensordict", "torchrl"):
        monkeypatch.setitem(sys.modules, module, None)  # what an absent module imports as
    folder = tmp_path / "submissions"
    folder.mkdir()
    shutil.copy(SUBMISSIONS / "reference-exp1_hgrail_torchrl.json.gz", folder)
    out = tmp_path / "README.md"
    assert main(["leaderboard", "--submissions", str(folder), "--out", str(out)]) == 0
    row = next(line for line in out.read_text().splitlines() if "hgrail\\_torchrl" in line)
    assert "needs the torchrl extra" in row and "0.89 [0.86, 0.92]" in row, row
    capsys.readouterr()


# -- run enforces what check-agent checks ---------------------------------------------------

#: a newcomer's agents, each with one mistake (written to a module of the test's own)
MISTAKES = """
import os

import numpy as np
from pydantic import BaseModel

from hgrail_bench.agents.baselines import RandomAgent


class Crash(RandomAgent):
    def begin_epoch(self, epoch):
        if epoch == 3 and not os.environ.get("MISTAKES_FIXED"):
            raise RuntimeError("boom")


class NaNs(RandomAgent):
    def act(self, goals, perception, explore, rng):
        return np.full((len(goals), 3), np.nan)


class TooFar(RandomAgent):
    def act(self, goals, perception, explore, rng):
        return np.full((len(goals), 3), 2.0)


class Shape(RandomAgent):
    def act(self, goals, perception, explore, rng):
        return np.zeros((len(goals), 4))


class BadGoal(RandomAgent):
    def select_goal(self, lit):
        return 99


class LooseParams(BaseModel):
    rate: float = 0.1


class Loose(RandomAgent):
    Params = LooseParams


class TwoArgs(RandomAgent):
    def __init__(self, task, params):
        super().__init__(task, params, 0)


class Unstorable(RandomAgent):
    def __init__(self, task, params, seed):
        super().__init__(task, params, seed)
        self.hook = lambda: None
"""

TINY_RUN = {
    "name": "tiny",
    "seeds": 2,
    "protocol": {
        "epochs": 6,
        "trials_per_epoch": 2,
        "trial_steps": 10,
        "eval_every": 2,
        "checkpoint_every": 1,
    },
    "metrics": {"bootstrap": 50},
    "systems": {"random": {}, "mine": {"type": "mistakes:Crash"}},
}


@pytest.fixture
def workdir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A working directory with the mistakes' module importable and a tiny config."""
    (tmp_path / "mistakes.py").write_text(MISTAKES)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MISTAKES_FIXED", raising=False)
    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump(TINY_RUN))
    return tmp_path


def run_mine(kind: str, *extra: str) -> int:
    command = ["run", "tiny.yaml", "--out", "runs/a", "--quiet", "--workers", "1"]
    return main([*command, "--set", f"systems.mine.type=mistakes:{kind}", *extra])


def random_seeds_kept(root: Path) -> bool:
    return all(
        (root / "runs" / "a" / "raw" / "random" / f"seed_00{k}.json").exists() for k in (0, 1)
    )


@pytest.mark.parametrize(
    ("kind", "at", "says"),
    [
        ("NaNs", "the evaluation at epoch 0", "act returned NaN or infinite values"),
        ("TooFar", "the evaluation at epoch 0", "act returned 2, outside [-1, 1]"),
        ("Shape", "the evaluation at epoch 0", "act returned shape (6, 4), expected (6, 3)"),
        ("BadGoal", "training epoch 0", "select_goal returned 99, not a goal index in 0..5"),
        ("Crash", "training epoch 3", "RuntimeError: boom (mistakes.py:"),
        ("Unstorable", "the checkpoint after epoch 1", "cannot be kept in a state file"),
    ],
)
def test_run_stops_a_bad_seed_in_one_line(
    workdir: Path, capsys: pytest.CaptureFixture[str], kind: str, at: str, says: str
) -> None:
    """What check-agent refuses, run refuses too, where it happens: system, seed, epoch; the
    other system's seeds finish and are kept, with a summary of them."""
    line = one_line_error(capsys, run_mine(kind))
    assert f"mine seed 0 failed in {at}: " in line and says in line, line
    assert "(and 1 more seeds failed); 2 of 4 runs finished and kept" in line, line
    assert "rerun the same command to resume" in line
    assert random_seeds_kept(workdir)
    assert "random" in json.loads((workdir / "runs" / "a" / "summary.json").read_text())["systems"]


@pytest.mark.parametrize(
    ("kind", "says"),
    [
        ("Loose", "Loose.Params accepts the unknown key 'surely_not_a_parameter'"),
        ("TwoArgs", "TwoArgs.__init__ takes (task, params): the protocol calls it as (task"),
    ],
)
def test_run_refuses_a_bad_class_before_it_starts(
    workdir: Path, capsys: pytest.CaptureFixture[str], kind: str, says: str
) -> None:
    """A non-strict plain-pydantic Params (a mistyped key would be dropped) and a wrong
    ``__init__`` are config errors, named by field."""
    line = one_line_error(capsys, run_mine(kind))
    assert line.startswith("hgrail-bench run: error: systems.mine.type: ") and says in line, line


def test_a_crash_keeps_every_other_seed_and_resumes(
    workdir: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """In two worker processes, a seed that raises stops only itself (the other workers were
    killed, losing their seeds); fixed, the rerun keeps the finished seeds and continues the
    failed ones from their checkpoints."""
    command = ["run", "tiny.yaml", "--out", "runs/a", "--quiet", "--workers", "2"]
    line = one_line_error(capsys, main(command))
    assert "mine seed " in line and "failed in training epoch 3: RuntimeError: boom" in line
    assert "2 of 4 runs finished and kept" in line and random_seeds_kept(workdir)
    monkeypatch.setenv("MISTAKES_FIXED", "1")  # the agent fixed
    assert main([*command[:-1], "1"]) == 0
    err = capsys.readouterr().err
    assert "2 of 4 runs finished (kept), 2 continued from epoch 3" in err, err
