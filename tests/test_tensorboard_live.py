"""TensorBoard events written as a seed runs (every epoch and evaluation, at its wall time),
and a resumed seed shown without a duplicate event."""

from __future__ import annotations

import shutil
import time
from pathlib import Path
from typing import Any

import pytest

from hgrail_bench.harness.config import RunConfig
from hgrail_bench.harness.jobs import run_unit
from hgrail_bench.harness.protocol import UnitStopped
from hgrail_bench.harness.run_dir import RunDir, Unit

UNIT = Unit("random", 0)


class StopAfter:
    """A stop flag set once ``epochs`` epochs are done (it is asked once before the first
    epoch, then after each)."""

    def __init__(self, epochs: int) -> None:
        self.epochs, self.asked = epochs, 0

    def is_set(self) -> bool:
        self.asked += 1
        return self.asked > self.epochs


def _scalars(folder: Path) -> dict[str, list[tuple[int, float, float]]]:
    """Every tag's (step, value, wall time) as TensorBoard reads the folder (its files in
    order, what a session after a checkpoint purges dropped)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(folder), size_guidance={"scalars": 0})
    events.Reload()
    return {
        tag: [(e.step, e.value, e.wall_time) for e in events.Scalars(tag)]
        for tag in events.Tags()["scalars"]
    }


def _steps_and_values(scalars: dict[str, list[tuple[int, float, float]]]) -> dict[str, Any]:
    return {tag: [(step, value) for step, value, _ in points] for tag, points in scalars.items()}


def _run(config: RunConfig, root: Path, stop_after: int | None = None) -> None:
    stop = None if stop_after is None else StopAfter(stop_after)
    if stop is None:
        run_unit(config.resolved(), UNIT, str(root))
        return
    with pytest.raises(UnitStopped):
        run_unit(config.resolved(), UNIT, str(root), stop=stop)


def test_events_are_written_at_every_evaluation_with_its_wall_time(
    tiny_config: RunConfig, tmp_path: Path
) -> None:
    root = tmp_path / "run"
    RunDir(root).prepare(tiny_config)
    started = time.time()
    _run(tiny_config, root, stop_after=4)  # unfinished: no raw records yet, events already
    assert not RunDir(root).raw(UNIT).exists()
    live = _scalars(RunDir(root).tensorboard(UNIT))
    assert [step for step, _, _ in live["competence/task"]] == [0, 2, 4]
    assert [step for step, _, _ in live["charts/train_success"]] == [1, 2, 3, 4]
    times = [wall for _, _, wall in live["competence/task"]]
    assert started <= times[0] <= times[1] <= times[2] <= time.time()


def test_a_resumed_seed_shows_each_event_once_as_an_uninterrupted_one(
    tiny_config: RunConfig, tmp_path: Path
) -> None:
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    for root in (whole, cut):
        RunDir(root).prepare(tiny_config)
    _run(tiny_config, whole)
    _run(tiny_config, cut, stop_after=2)  # checkpointed after epoch 2
    checkpoint = RunDir(cut).checkpoint(UNIT)
    shutil.copy(checkpoint, tmp_path / "after_2.npz")
    _run(tiny_config, cut, stop_after=2)  # epochs 3 and 4 written, checkpointed after 4
    # as if killed after epoch 4 with its last checkpoint at epoch 2: epochs 3 and 4 again
    shutil.copy(tmp_path / "after_2.npz", checkpoint)
    _run(tiny_config, cut)
    folder = RunDir(cut).tensorboard(UNIT)
    assert len(list(folder.glob("events.out.tfevents.*"))) == 3  # one file per session
    expected = _steps_and_values(_scalars(RunDir(whole).tensorboard(UNIT)))
    assert _steps_and_values(_scalars(folder)) == expected
    assert RunDir(cut).raw(UNIT).read_bytes() == RunDir(whole).raw(UNIT).read_bytes()
