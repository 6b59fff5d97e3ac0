"""A built-in seed's re-run has a wall-clock budget from its protocol (``leaderboard/budget.py``):
a submission whose records declare a costly config cannot hold a verifier for hours. A seed
that passes it stops with one line and no ledger line: no pass, and no verdict that would condemn
honest records re-run on a slow machine."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import pytest
from test_leaderboard import real_submission  # noqa: F401

from hgrail_bench.agents.hgrail import HGrail
from hgrail_bench.harness.config import load_config, parse_config
from hgrail_bench.leaderboard import budget, ledger
from hgrail_bench.leaderboard.schema import SubmissionError
from hgrail_bench.leaderboard.submissions import verify

REPO = Path(__file__).resolve().parents[1]


def _slow_trials(monkeypatch: pytest.MonkeyPatch, seconds: float) -> None:
    """Every trial of H-GRAIL costs ``seconds`` more: what huge declared parameters would do."""
    end_trial = HGrail.end_trial

    def slow(self: HGrail, *args: Any) -> None:
        time.sleep(seconds)
        end_trial(self, *args)

    monkeypatch.setattr(HGrail, "end_trial", slow)


def _no_line(path: Path) -> None:
    assert not ledger.ledger_path(path.parent).exists()


def test_a_seed_past_its_budget_is_stopped_within_an_epoch_and_fails(
    real_submission: tuple[Path, Path],  # noqa: F811
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Before the budget, this re-run took its whole 16 trials x 0.5 s and passed; now the
    timer stops it within its first epoch, with no verdict written."""
    path, official = real_submission
    _slow_trials(monkeypatch, 0.5)
    started = time.monotonic()
    with pytest.raises(SubmissionError, match=r"passed its budget of 1 s a seed") as error:
        verify(path, official, rerun=1, seed_budget_s=1)
    assert time.monotonic() - started < 5
    assert "\n" not in str(error.value) and "set by --seed-budget" in str(error.value)
    assert "nothing written" in str(error.value)
    _no_line(path)


def test_the_protocols_budget_applies_when_none_is_given(
    real_submission: tuple[Path, Path],  # noqa: F811
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    path, official = real_submission
    _slow_trials(monkeypatch, 0.5)
    monkeypatch.setattr(budget, "MIN_SEED_SECONDS", 1.0)  # under this tiny protocol's 6 s
    steps = r"\(240 training steps at 0.025 s a step on the twin\)"
    with pytest.raises(SubmissionError, match=rf"budget of 6 s a seed {steps}"):
        verify(path, official, rerun=1)  # 16 trials x 0.5 s
    _no_line(path)


def test_outside_the_main_thread_the_budget_is_checked_after_every_epoch(
    real_submission: tuple[Path, Path],  # noqa: F811
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """No timer off the main thread: the run stops at the end of the epoch that spent it."""
    path, official = real_submission
    _slow_trials(monkeypatch, 0.3)  # 4 trials an epoch: 1.2 s
    found: list[BaseException] = []

    def check() -> None:
        try:
            verify(path, official, rerun=1, seed_budget_s=1)
        except SubmissionError as error:
            found.append(error)

    thread = threading.Thread(target=check)
    thread.start()
    thread.join(timeout=60)
    (error,) = found
    assert "at the end of training epoch 1 of 4" in str(error)
    _no_line(path)


def test_an_honest_rerun_inside_its_budget_passes(
    real_submission: tuple[Path, Path],  # noqa: F811
) -> None:
    path, official = real_submission
    assert verify(path, official, rerun=1, seed_budget_s=600)["rerun"]["exp1"]
    assert ledger.read_ledger(ledger.ledger_path(path.parent))[-1]["passed"] is True


def test_the_budget_is_the_protocols_steps_at_the_backends_ceiling() -> None:
    exp1 = budget.seed_budget(load_config(REPO / "configs" / "exp1.yaml"))
    assert exp1.seconds == 500 * 8 * 70 * budget.STEP_SECONDS["twin"]
    robot = budget.seed_budget(load_config(REPO / "configs" / "exp1_robot.yaml"))
    assert robot.seconds == 300 * 8 * 70 * budget.STEP_SECONDS["robot"]
    tiny = parse_config({"protocol": {"epochs": 2}, "systems": {"random": {}}})
    assert budget.seed_budget(tiny).seconds == budget.MIN_SEED_SECONDS
    assert budget.seed_budget(tiny, 42).seconds == 42


def test_an_entry_runs_at_most_five_times_its_protocols_seeds() -> None:
    """Every seed of a new entry is re-run: an entry of 10,000 seeds (what a config allows)
    would hold the maintainers' CI for days, so more than 5x the official count is refused."""
    from hgrail_bench.leaderboard.schema import MAX_SEEDS_FACTOR, mismatch

    reference = load_config(REPO / "configs" / "exp1.yaml")
    data = reference.resolved()
    for seeds, refused in ((reference.seeds * MAX_SEEDS_FACTOR, False), (101, True)):
        config = parse_config({**data, "seeds": seeds})
        problem = mismatch(config, reference, "exp1")
        assert (problem is not None) == refused
    assert "at most 100 seeds (5x its 20), not 101" in str(problem)
