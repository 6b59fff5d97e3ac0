"""The record contract (``hgrail_bench/records``): every committed submission and a fresh
run's raw records are what the models declare, read and dumped back unchanged (ints stay
ints, floats floats); a forged record is refused in one line naming the field path."""

from __future__ import annotations

import copy
import gzip
import json
from pathlib import Path
from typing import Any

import pytest
from pydantic import ValidationError

from hgrail_bench.errors import UserError
from hgrail_bench.harness.config import RunConfig, parse_config
from hgrail_bench.harness.runner import run
from hgrail_bench.leaderboard.schema import SubmissionError, checked_submission
from hgrail_bench.records import (
    RECORDS_VERSION,
    SUBMISSION_FORMAT,
    RunRecord,
    TransferBlock,
    first_problem,
    submission_model,
)

ROOT = Path(__file__).resolve().parents[1]
SUBMISSIONS = sorted((ROOT / "leaderboard" / "submissions").glob("*.json.gz"))
SMALLEST = min(SUBMISSIONS, key=lambda path: path.stat().st_size)


def _exact(data: Any) -> str:
    """JSON that tells 1 from 1.0 from true (Python's == does not)."""
    return json.dumps(data, sort_keys=True)


def _load(path: Path) -> dict[str, Any]:
    return json.loads(gzip.decompress(path.read_bytes()))


def test_the_versions_are_declared() -> None:
    assert RECORDS_VERSION == 1
    assert SUBMISSION_FORMAT == max(_load(path)["format"] for path in SUBMISSIONS)


@pytest.mark.parametrize("path", SUBMISSIONS, ids=lambda path: path.name)
def test_every_committed_submission_round_trips(path: Path) -> None:
    data = _load(path)
    model = submission_model(data)
    assert _exact(model.model_validate(data).as_json()) == _exact(data)


@pytest.fixture(scope="module")
def fresh_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    data = {
        "seeds": 2,
        "protocol": {"epochs": 4, "eval_every": 2, "trials_per_epoch": 3},
        "metrics": {"bootstrap": 50},
        "systems": {"random": {}, "hgrail": {}},
    }
    out = tmp_path_factory.mktemp("records") / "run"
    run(parse_config(data), out, workers=1, show_progress=False)
    return out


def test_a_fresh_runs_raw_records_round_trip_byte_for_byte(fresh_run: Path) -> None:
    paths = sorted((fresh_run / "raw").rglob("seed_*.json"))
    assert len(paths) == 4
    for path in paths:
        text = path.read_text()
        record = RunRecord.model_validate(json.loads(text))
        assert json.dumps(record.as_json(), indent=1, sort_keys=True) + "\n" == text
        assert record.epochs_done == 4 and [e.epoch for e in record.evals] == [0, 2, 4]


def _record(fresh_run: Path) -> dict[str, Any]:
    return json.loads((fresh_run / "raw" / "hgrail" / "seed_001.json").read_text())


@pytest.mark.parametrize(
    ("change", "line"),
    [
        (lambda r: r.update(nonce=1), "has an unknown key 'nonce'"),
        (lambda r: r["evals"][1].update(nonce=1), "evals.1 has an unknown key 'nonce'"),
        (lambda r: r.update(seed_index=1.0), "seed_index is 1.0: seed_index is not a seed index"),
        (
            lambda r: r["train"]["steps"][2].__setitem__(1, 3.0),
            "train.steps.2.1 is 3.0: train.steps holds values other than integers 1..<trial_steps>",
        ),
        (
            lambda r: r["train"]["success"][0].__setitem__(2, True),
            "train.success.0.2 is True: train.success holds values other than the integers 0/1",
        ),
        (
            lambda r: r["train"]["success"][0].__setitem__(2, 2),
            "train.success.0.2 is 2: train.success holds values other than the integers 0/1",
        ),
        (
            lambda r: r["evals"][2]["task"].__setitem__(0, False),
            "evals.2.task.0 is False: evals.task is not <goals> outcomes of 0/1",
        ),
        (lambda r: r["train"].pop("target"), "train.target is missing"),
        (lambda r: r["evals"][0].pop("skill_competence"), "evals.0.skill_competence is missing"),
        (lambda r: r.update(epochs_done=3), "train has 4 epochs, but epochs_done is 3"),
    ],
)
def test_a_forged_record_is_refused_naming_the_field(
    fresh_run: Path, change: Any, line: str
) -> None:
    record = _record(fresh_run)
    change(record)
    with pytest.raises(ValidationError) as refused:
        RunRecord.model_validate(record)
    problem = first_problem(refused.value, RunRecord)
    assert line in problem.line()


def _submission() -> dict[str, Any]:
    return _load(SMALLEST)


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        (lambda d: d.update(nonce=1), "unknown key 'nonce' (a submission holds only "),
        (
            lambda d: _runs(d)[3]["train"]["success"][2].__setitem__(1, True),
            "seed 3 train.success holds values other than the integers 0/1 "
            "(runs.3.train.success.2.1 is True)",
        ),
        (
            lambda d: _runs(d)[1]["train"]["goal"][0].__setitem__(0, 1.0),
            "seed 1 train.goal holds values other than goal indices 0..5 "
            "(runs.1.train.goal.0.0 is 1.0)",
        ),
        (
            lambda d: _runs(d)[0]["evals"][1]["skill"].__setitem__(0, 0.5),
            "seed 0 evals at epoch 10: skill is not 6 outcomes of 0/1 (runs.0.evals.1.skill.0",
        ),
        (lambda d: _runs(d)[2].pop("evals"), "seed 2 'evals' is missing"),
        (lambda d: d.update(name=7), "name is not a string (name is 7)"),
    ],
)
def test_a_forged_submission_is_one_line_naming_the_path(change: Any, reason: str) -> None:
    data = _submission()
    change(data)
    with pytest.raises(SubmissionError) as refused:
        checked_submission(Path("entry.json.gz"), data)
    message = str(refused.value)
    assert isinstance(refused.value, UserError) and "\n" not in message
    assert message.startswith("entry.json.gz: ") and reason in message


def _runs(data: dict[str, Any]) -> list[dict[str, Any]]:
    """The seeds of a protocol entry, or of a suite entry's first task."""
    if "runs" in data:
        return data["runs"]
    return next(iter(data["tasks"].values()))["runs"]


def test_a_transfer_block_is_declared(fresh_run: Path) -> None:
    block = {
        "backend": "robosuite",
        "calibration": "fingers",
        "seeds": [
            {
                "seed_index": 0,
                "epoch": 4,
                "task": [1.0, 0.0],
                "skill": [1, 0],
                "task_competence": 0.5,
                "skill_competence": 0.5,
            }
        ],
    }
    assert _exact(TransferBlock.model_validate(block).as_json()) == _exact(block)
    forged = copy.deepcopy(block)
    forged["seeds"][0]["epoch"] = True
    with pytest.raises(ValidationError) as refused:
        TransferBlock.model_validate(forged)
    assert first_problem(refused.value, TransferBlock).path == "seeds.0.epoch"


def test_the_protocol_writes_what_the_model_reads(tiny_config: RunConfig) -> None:
    from hgrail_bench.harness.protocol import UnitRun

    records = UnitRun(tiny_config, "random", 0).run()
    assert _exact(RunRecord.model_validate(records).as_json()) == _exact(records)
