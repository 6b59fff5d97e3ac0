"""A job's work in one process: a unit (one system on one seed) run to its end and stored
(:func:`run_unit`), the seeds of one job run together as threads (:func:`run_job`), and the
one line that a seed's failure is (:class:`SeedFailed`). Where the jobs run is
``scheduling.py``'s; a worker knows here whether its driver has died (:func:`orphaned`).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..agents.seed_batch import BATCHER
from ..errors import UserError, one_line
from ..records import RunRecord
from .config import RunConfig, parse_config
from .isolated_batch import SandboxBatch
from .protocol import UnitRun, UnitStopped, single_threaded_torch, unit_seeds
from .run_dir import RunDir, Unit
from .state_io import save_state
from .storage import atomic_write_json
from .tensorboard_events import SeedEvents

ProgressQueue = Any  # a multiprocessing queue of (unit, epochs_done)
StopFlag = Any  # a threading or multiprocessing-manager Event: set means "stop after this epoch"


class SeedFailed(UserError):
    """One seed's run raised: one line naming the system, the seed and where (the epoch).
    Only that seed stops; the others run on (picklable: it crosses from a worker)."""

    def __init__(self, message: str, unit: Unit) -> None:
        super().__init__(message, unit)
        self.unit = unit

    def __str__(self) -> str:
        return str(self.args[0])

    @classmethod
    def of(cls, unit: Unit, at: str, error: Exception) -> SeedFailed:
        """The failure of ``unit`` in ``at`` (``training epoch 3``) with ``error``: a
        :class:`UserError` (a bad goal or action, an unstorable state) says what it is; any
        other exception names its type and the line of code that raised it."""
        what = " ".join(str(error).split()) if isinstance(error, UserError) else one_line(error)
        return cls(f"{unit.system} seed {unit.seed_index} failed in {at}: {what}", unit)


#: the process that started this worker (``None`` outside workers: :func:`remember_driver`)
_DRIVER_PID: int | None = None


def remember_driver() -> None:
    """In a worker (or manager) process: remember the process that started it, its driver
    (see :func:`orphaned`)."""
    global _DRIVER_PID
    _DRIVER_PID = os.getppid()


def orphaned() -> bool:
    """True in a worker whose driver has died (killed with SIGKILL, say)."""
    return _DRIVER_PID is not None and os.getppid() != _DRIVER_PID


def run_unit(
    config_data: dict[str, Any],
    unit: Unit,
    root: str,
    progress: ProgressQueue | None = None,
    stop: StopFlag | None = None,
    isolated: bool = False,
    batch: SandboxBatch | None = None,
) -> Unit:
    """Run one unit to the end in this process and store it (a worker's whole job).

    :param isolated: the agent runs in its own process (``isolation.py``).
    :param batch: with ``isolated``, the sandbox its agent shares with the job's other seeds.
    :raises UnitStopped: when ``stop`` is set; the unit is checkpointed at the end of its epoch.
    :raises SeedFailed: when the run raises (its last checkpoint is kept).
    """
    if stop is not None and stop.is_set():  # queued before the stop: do not start it
        raise UnitStopped(0)
    # isolated: the driver's resolved config, read without importing its systems (the agent
    # imports in its sandbox, torch included)
    config = parse_config(config_data, resolve_systems=not isolated)
    if not isolated:
        single_threaded_torch(config, unit.system)
    run_dir = RunDir(Path(root))
    checkpoint = run_dir.checkpoint(unit)

    def report(epochs_done: int) -> None:
        if progress is not None and not orphaned():
            progress.put((unit, epochs_done))

    def should_stop() -> bool:
        # An orphan (its driver killed) stops too: otherwise it runs its seed to the end
        # unseen, writing into a run directory that a resumed run may be writing as well.
        return orphaned() or (stop is not None and stop.is_set())

    unit_run: UnitRun | None = None
    events: SeedEvents | None = None
    try:
        unit_run = UnitRun(
            config, unit.system, unit.seed_index, checkpoint, isolated=isolated, batch=batch
        )
        # written as the seed runs (not at its end), so that TensorBoard shows it live
        events = SeedEvents(run_dir.tensorboard(unit), unit_run.records)
        unit_run.on_records = events.update
        records = unit_run.run(report, should_stop)
        unit_run.at = "storing its results"
        _store_unit(config, unit, run_dir, unit_run, records)
    except UnitStopped:
        raise
    except Exception as error:  # the agent's (or its state's): this seed stops, no other
        raise SeedFailed.of(unit, unit_run.at if unit_run else "its start", error) from None
    finally:
        if events is not None:
            events.close()
    return unit


def _store_unit(
    config: RunConfig, unit: Unit, run_dir: RunDir, unit_run: UnitRun, records: dict[str, Any]
) -> None:
    """Write a finished unit's timing, final agent and raw records, then drop its checkpoint
    (its TensorBoard events are written as it runs: :class:`SeedEvents`)."""
    checkpoint = run_dir.checkpoint(unit)
    elapsed = unit_run.elapsed()
    wall, steps = elapsed["wall_s"], elapsed["train_steps"] + elapsed["eval_steps"]
    atomic_write_json(
        run_dir.timing(unit),
        {
            "backend": config.backend,
            **elapsed,
            "steps_per_s": steps / wall if wall > 0 else None,
            "resumed_from_epoch": unit_run.resumed_from,
        },
    )
    # stored through the contract (hgrail_bench.records): a record of another shape fails here,
    # not in a reader
    stored = RunRecord.model_validate({**records, "config_hash": config.config_hash()}).as_json()
    if unit_run.final_state is not None:
        save_state(run_dir.final_agent(unit), unit_run.final_state, unit_run.state_modules)
    atomic_write_json(run_dir.raw(unit), stored)
    checkpoint.unlink(missing_ok=True)


class _EitherStop:
    """Set when either flag is: the run's stop, or a failure of a seed of the same job."""

    def __init__(self, *flags: StopFlag | None) -> None:
        self.flags = [f for f in flags if f is not None]

    def is_set(self) -> bool:
        return any(f.is_set() for f in self.flags)


def run_job(
    config_data: dict[str, Any],
    units: Sequence[Unit],
    root: str,
    progress: ProgressQueue | None = None,
    stop: StopFlag | None = None,
    isolated: bool = False,
) -> list[Unit]:
    """Run a job's units to the end in this process; return those stopped (checkpointed).

    One unit runs as :func:`run_unit`. Several (the seeds of a system that trains its seeds
    together, or of an isolated system) run as threads whose gradient steps are batched
    (``agents/seed_batch.py``), or whose agents share one sandbox and its messages
    (``isolated_batch.py``); the first failure stops the others at the end of their epoch,
    and is raised.
    """
    if len(units) == 1:
        try:
            run_unit(config_data, units[0], root, progress, stop, isolated)
        except UnitStopped:
            return list(units)
        return []
    failed = threading.Event()
    either = _EitherStop(stop, failed)
    stopped: list[Unit] = []
    errors: list[BaseException] = []
    batch, seeds = _sandbox_batch(config_data, units) if isolated else (None, {})

    def one(unit: Unit) -> None:
        with BATCHER.member():
            try:
                run_unit(config_data, unit, root, progress, either, isolated, batch)
            except UnitStopped:
                stopped.append(unit)
            except BaseException as error:
                errors.append(error)
                failed.set()
            finally:
                if batch is not None:  # the other seeds no longer wait for this one
                    batch.leave(seeds[unit])

    threads = [threading.Thread(target=one, args=(u,), name=u.stem) for u in units]
    try:
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
    finally:
        if batch is not None:
            batch.close()
    if errors:
        raise errors[0]
    return [u for u in units if u in stopped]


def _sandbox_batch(
    config_data: dict[str, Any], units: Sequence[Unit]
) -> tuple[SandboxBatch, dict[Unit, int]]:
    """One sandbox for the agents of ``units`` (seeds of one isolated system), and each
    unit's training seed."""
    config = parse_config(config_data, resolve_systems=False)
    (system,) = {u.system for u in units}
    seeds = {u: unit_seeds(config.seed, u.seed_index)[0] for u in units}
    return SandboxBatch(config, system, list(seeds.values())), seeds
