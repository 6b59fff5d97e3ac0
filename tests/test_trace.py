"""The goal-selection trace, checked against the raw records of a tiny run."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hgrail_bench.analysis.trace import selection_trace, trace_run, window_shares
from hgrail_bench.cli.main import main
from hgrail_bench.errors import UserError
from hgrail_bench.harness.config import parse_config
from hgrail_bench.harness.runner import run
from hgrail_bench.harness.storage import read_json


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two seeds of random and oracle, 7 epochs (so the last window of 3 is short), with a
    graph change at epoch 4."""
    data: dict[str, Any] = {
        "name": "trace",
        "seeds": 2,
        "world": {"schedule": [{"from_epoch": 0, "graph": "G1"}, {"from_epoch": 4, "graph": "G2"}]},
        "protocol": {"epochs": 7, "eval_every": 3, "trial_steps": 30},
        "metrics": {"bootstrap": 50},
        "systems": {"random": {}, "oracle": {}},
    }
    out = tmp_path_factory.mktemp("trace") / "run"
    run(parse_config(data), out, workers=1, show_progress=False)
    return out


def _share_by_hand(records: list[dict[str, Any]], key: str, first: int, last: int, b: int) -> float:
    """Mean over seeds of the fraction of trials in epochs [first, last) whose value is b."""
    shares = []
    for r in records:
        trials = [value for epoch in r["train"][key][first:last] for value in epoch]
        shares.append(trials.count(b) / len(trials))
    return float(np.mean(shares))


def test_window_shares_count_each_trial_once() -> None:
    trials = [[0, 0, 1, 2], [2, 2, 2, 2], [1, 1, 0, 0]]
    shares = window_shares(trials, n=3, window=2)
    np.testing.assert_allclose(shares, [[2 / 8, 1 / 8, 5 / 8], [2 / 4, 2 / 4, 0.0]])
    np.testing.assert_allclose(shares.sum(axis=1), 1.0)


@pytest.mark.parametrize("system", ["random", "oracle"])
def test_trace_matches_the_records(tiny_run: Path, system: str) -> None:
    trace, path = trace_run(tiny_run, system)
    records = [read_json(tiny_run / "raw" / system / f"seed_{k:03d}.json") for k in range(2)]
    assert path == tiny_run / "plots" / f"trace_{system}.png" and path.stat().st_size > 0
    assert trace.seeds == (0, 1) and trace.window == 3 and trace.changes == (4,)
    assert trace.starts.tolist() == [0, 3, 6] and trace.ends.tolist() == [3, 6, 7]
    for key, shares in trace.shares.items():
        for w, (first, last) in enumerate(zip(trace.starts, trace.ends, strict=True)):
            for b in range(len(trace.buttons)):
                expected = _share_by_hand(records, key, first, last, b)
                assert shares[w, b] == pytest.approx(expected)
    # the oracle plans towards a target of its own; random only executes goals
    assert set(trace.shares) == ({"goal", "target"} if system == "oracle" else {"goal"})


def test_one_seed_and_a_window(tiny_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "one.png"
    trace, path = trace_run(tiny_run, "oracle", seed=1, window=7, out=out)
    records = read_json(tiny_run / "raw" / "oracle" / "seed_001.json")
    assert path == out and out.stat().st_size > 0 and trace.seeds == (1,)
    for b in range(len(trace.buttons)):
        assert trace.shares["target"][0, b] == pytest.approx(
            _share_by_hand([records], "target", 0, 7, b)
        )


def test_the_executed_goal_is_the_target_when_a_system_has_none() -> None:
    records = {"buttons": ["a", "b"], "train": {"goal": [[0, 1]], "target": [[0, 1]]}}
    assert set(selection_trace([records], "s", window=1).shares) == {"goal"}
    with pytest.raises(UserError, match="no raw records"):
        selection_trace([], "s", window=1)


def test_trace_command(tiny_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["trace", str(tiny_run), "--system", "oracle"]) == 0
    line = capsys.readouterr().out
    assert "goal and target" in line and "n=2 seeds" in line


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--system", "nosuch"], "not in the run"),
        (["--system", "oracle", "--seed", "5"], "no stored seed 5"),
        (["--system", "oracle", "--out", "trace.svg"], "must end in .png"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    tiny_run: Path, argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["trace", str(tiny_run), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_trace_of_a_directory_that_is_not_a_run(tmp_path: Path) -> None:
    assert main(["trace", str(tmp_path), "--system", "oracle"]) == 2
