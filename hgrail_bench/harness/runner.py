"""The run harness: a run directory, seeds in parallel workers, resume after interruption.

Layout of a run directory::

    config.yaml              the resolved config (every default filled in)
    manifest.json            config hash, package versions, git commit, each system's code
    raw/<system>/seed_<kkk>.json   one finished seed's records (the benchmark's raw data)
    ckpt/<system>/seed_<kkk>.npz   the state of an unfinished seed (removed when it finishes)
    agents/<system>/seed_<kkk>.npz the final agent (re-evaluated by ``hgrail-bench evaluate``)
                             (both JSON and arrays, never pickles: ``state_io.py``)
    evaluations/<backend>/...    those re-evaluations, one JSON per seed
    timing/<system>/seed_<kkk>.json  wall time and control steps (training and evaluation) of
                             the unit, summed over the sessions it ran in (not part of
                             the results)
    tb/<system>/seed_<kkk>/    TensorBoard events, written from the records as the seed runs
    summary.json             every metric, recomputed from raw/
    plots/                   learning curves

``<kkk>`` is the seed index in three digits: ``seed_000.json`` is seed 0.
"""

from __future__ import annotations

import fcntl
import json
import os
import platform
import shlex
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass
from importlib import metadata
from multiprocessing import get_context
from multiprocessing.managers import SyncManager
from pathlib import Path
from typing import Any, cast

import yaml

from .. import kernels
from ..agents.seed_batch import BATCHER
from ..envs.backends import BACKENDS
from ..envs.calibration import CALIBRATION_KEY, backend_calibration, calibration_of
from ..errors import UserError, one_line
from ..records import RunRecord
from .config import RunConfig, first_difference, parse_config
from .isolated_batch import SandboxBatch
from .machine import cpu_identity
from .protocol import UnitRun, UnitStopped, single_threaded_torch, unit_seeds
from .state_io import load_state, save_state
from .storage import (
    atomic_write_json,
    atomic_write_text,
    load_json,
    make_output_dir,
    read_json,
)
from .systems import resolve_system
from .tensorboard_events import SeedEvents

PACKAGES = (
    "hgrail-bench",
    "numpy",
    "torch",
    "gymnasium",
    "stable-baselines3",
    "robosuite",
    "mujoco",
    "pydantic",
)


@dataclass(frozen=True)
class Unit:
    """One system on one seed: the unit of work, of storage and of resumption."""

    system: str
    seed_index: int

    @property
    def stem(self) -> str:
        return f"seed_{self.seed_index:03d}"


def package_versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "absent"
    return versions


def git_commit() -> str | None:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def only_systems(config: RunConfig, systems: Sequence[str]) -> RunConfig:
    """A copy of ``config`` with only ``systems`` (of its own), in its order."""
    kept = {name: entry for name, entry in config.systems.items() if name in systems}
    return config.model_copy(update={"systems": kept}, deep=True)


def is_subset(config: RunConfig, held: RunConfig) -> bool:
    """Whether ``config`` is ``held`` with fewer systems (each with the same settings)."""
    if not set(config.systems) <= set(held.systems):
        return False
    return only_systems(held, list(config.systems)).config_hash() == config.config_hash()


def with_seeds(config: RunConfig, seeds: int) -> RunConfig:
    """A copy of ``config`` with ``seeds`` seeds."""
    return config.model_copy(update={"seeds": seeds}, deep=True)


def runs_in(config: RunConfig, held: RunConfig) -> bool:
    """Whether ``config``'s units run in a directory holding ``held``: the very config, or a
    subset of its systems."""
    return config.config_hash() == held.config_hash() or is_subset(config, held)


def config_difference(config: RunConfig, held: RunConfig) -> str:
    """Where ``config`` differs from ``held`` other than in its seed count and in systems it
    leaves out: the first field path (``protocol.epochs``, ``systems.hgrail``)."""
    compared = held
    if set(config.systems) <= set(held.systems):
        compared = only_systems(held, list(config.systems))
    found = first_difference(compared.identity(), with_seeds(config, held.seeds).identity())
    return found or "seeds"


def damaged_manifest(path: Path, error: Exception) -> UserError:
    """A ``manifest.json`` that cannot be read (truncated): what it held cannot be rebuilt."""
    return UserError(
        f"{path} is damaged ({type(error).__name__}): the raw records are kept, but not what "
        "ran them (versions, commit, code); rerun into a new --out (the same records)"
    )


class RunDir:
    """Paths and checks of a run directory.

    :param root: the directory.
    """

    def __init__(self, root: Path) -> None:
        self.root = root

    def raw(self, unit: Unit) -> Path:
        return self.root / "raw" / unit.system / f"{unit.stem}.json"

    def checkpoint(self, unit: Unit) -> Path:
        return self.root / "ckpt" / unit.system / f"{unit.stem}.npz"

    def final_agent(self, unit: Unit) -> Path:
        return self.root / "agents" / unit.system / f"{unit.stem}.npz"

    def refuse_pickled(self, path: Path, what: str, how: str) -> None:
        """A UserError when ``path``'s pickle of an older version (``.pkl``) is there: it is
        never opened, since unpickling a file can run any code (``docs/trust.md``)."""
        old = path.with_suffix(".pkl")
        if old.exists():
            raise UserError(
                f"{old} is {what} in the pickle format of older versions, which is never opened "
                f"(unpickling a file can run any code): {how}"
            )

    def timing(self, unit: Unit) -> Path:
        return self.root / "timing" / unit.system / f"{unit.stem}.json"

    def evaluation(self, backend: str, unit: Unit) -> Path:
        return self.root / "evaluations" / backend / unit.system / f"{unit.stem}.json"

    def tensorboard(self, unit: Unit) -> Path:
        return self.root / "tb" / unit.system / unit.stem

    @property
    def config_file(self) -> Path:
        return self.root / "config.yaml"

    def load_config(self, resolve_systems: bool = True) -> RunConfig:
        """The resolved config (``config.yaml``); missing or unreadable is a UserError.

        :param resolve_systems: import the systems it names (to run them); ``False`` to read
            results only (:func:`~hgrail_bench.harness.config.parse_config`).
        """
        path = self.config_file
        if self.root.exists() and not self.root.is_dir():
            raise UserError(f"{self.root} is a file, not a run directory")
        try:
            data = yaml.safe_load(path.read_text())
        except FileNotFoundError:
            raise UserError(f"{path} is missing: {self.root} is not a run directory") from None
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
            raise UserError(f"{path} is not readable YAML ({type(error).__name__})") from None
        if not isinstance(data, dict):
            raise UserError(f"{path} does not hold a config mapping")
        return parse_config(data, resolve_systems)

    def prepare(self, config: RunConfig, isolated: bool = False) -> RunConfig:
        """Create the directory, or check that it holds this very config, or a config of which
        ``config`` is a subset of the systems (``--systems``), to resume; a config asking for
        more seeds than the directory holds grows it (:meth:`grow`).

        :param isolated: the run is isolated: the directory's config, already resolved, is
            read without importing its systems.
        :return: the config the directory holds, under which its units run (a unit of a subset
            then gives the very records of a full run: same config, same hash).
        """
        if self.root.exists() and not self.root.is_dir():
            raise UserError(f"{self.root} is a file, not a directory: choose another --out")
        if self.config_file.exists():
            held = self.load_config(resolve_systems=not isolated)
            if not runs_in(config, held):
                self._refuse(config, held)
            self._check_calibration(config.backend)
            if config.seeds > held.seeds:
                held = self.grow(held, config.seeds)
            return config if config.config_hash() == held.config_hash() else held
        if self.root.exists() and any(self.root.iterdir()):
            raise UserError(f"{self.root} exists and is not a run directory: choose another --out")
        make_output_dir(self.root)
        atomic_write_text(self.config_file, yaml.safe_dump(config.resolved(), sort_keys=False))
        atomic_write_json(
            self.root / "manifest.json",
            {
                "config_hash": config.config_hash(),
                "versions": package_versions(),
                "git_commit": git_commit(),
                "cpu": cpu_identity(),  # which SIMD kernels computed the floats
                "kernels": kernels.active(),  # the learners' NumPy or compiled path
                "mkl_cbwr": os.environ.get("MKL_CBWR"),  # torch's MKL branch (docs/trust.md)
                CALIBRATION_KEY: backend_calibration(config.backend),
                # what code each system is (an outside system's distribution and commit)
                "systems": {
                    name: {"type": config.system_type(name), "code": config.system_code(name)}
                    for name in config.systems
                },
            },
        )
        return config

    def _refuse(self, config: RunConfig, held: RunConfig) -> None:
        """The one line refusing ``config`` in a directory holding ``held``: more seeds grow
        it, so what is left is fewer seeds or another field, named."""
        if runs_in(with_seeds(config, held.seeds), held):
            if config.seeds > held.seeds:
                return  # grown by prepare
            raise UserError(
                f"{self.root} holds {held.seeds} seeds of this config, this one {config.seeds}: "
                f"a run directory grows but does not shrink; rerun with --seeds {held.seeds} "
                "to resume it, or choose another --out"
            )
        raise UserError(
            f"{self.root} holds a different config (hash {held.config_hash()}, this one "
            f"{config.config_hash()}; they differ at {config_difference(config, held)}): "
            "choose another --out or delete it"
        )

    def grow(self, held: RunConfig, seeds: int) -> RunConfig:
        """The directory's config (``held``) raised to ``seeds`` seeds, every unit kept.

        A unit's identity is its system and seed index (its random numbers come from the base
        seed and the index, ``protocol.unit_seeds``), not the seed count, so a finished seed is
        already what a run at ``seeds`` seeds from the start stores; only the config hash its
        records carry names the count, and is rewritten to the grown config's: the records
        are then byte for byte those of that run. Records first, ``config.yaml`` last, so that
        a grow cut short is done again by the next run.
        """
        grown = with_seeds(held, seeds)
        old, new = held.config_hash(), grown.config_hash()
        with out_lock(self.root):
            for path in sorted((self.root / "raw").glob("*/seed_*.json")):
                try:
                    records = read_json(path)
                except (OSError, ValueError):
                    continue  # unreadable: not finished, so recomputed (:meth:`finished`)
                if isinstance(records, dict) and records.get("config_hash") in (old, new):
                    atomic_write_json(path, {**records, "config_hash": new})
            manifest_path = self.root / "manifest.json"
            if manifest_path.exists():
                try:
                    manifest = read_json(manifest_path)
                except (OSError, ValueError) as error:
                    raise damaged_manifest(manifest_path, error) from None
                atomic_write_json(manifest_path, {**manifest, "config_hash": new})
            # the file as written, its seed count raised (the systems' code as recorded)
            data = yaml.safe_load(self.config_file.read_text())
            data["seeds"] = seeds
            atomic_write_text(self.config_file, yaml.safe_dump(data, sort_keys=False))
        return grown

    def _check_calibration(self, backend: str) -> None:
        """A run is resumed only under the backend calibration it was started with."""
        try:
            manifest = read_json(self.root / "manifest.json")
        except FileNotFoundError:
            return  # no manifest to say otherwise (a run directory older than manifests)
        except (OSError, ValueError) as error:  # before any work, not at its end
            raise damaged_manifest(self.root / "manifest.json", error) from None
        held = calibration_of(manifest, backend)
        if held != backend_calibration(backend):
            raise UserError(
                f"{self.root} was run under the {backend} calibration {held!r}, this code has "
                f"{backend_calibration(backend)!r}: choose another --out (its results would mix)"
            )

    def finished(self, unit: Unit, config: RunConfig) -> bool:
        path = self.raw(unit)
        if not path.exists():
            return False
        try:
            records = read_json(path)
        except (OSError, json.JSONDecodeError):
            return False  # unreadable: recompute rather than trust it
        return bool(records.get("epochs_done") == config.protocol.epochs)

    def load_records(self, config: RunConfig) -> dict[str, list[dict[str, Any]]]:
        """Every stored seed's raw records, by system (``raw/<system>/seed_*.json``)."""
        return {
            system: [
                load_json(path) for path in sorted((self.root / "raw" / system).glob("seed_*.json"))
            ]
            for system in config.systems
        }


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


class RunInterrupted(KeyboardInterrupt):
    """The user stopped a run and some of its units are unfinished (their state is kept)."""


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
        if progress is not None and not _orphaned():
            progress.put((unit, epochs_done))

    def should_stop() -> bool:
        # An orphan (its driver killed) stops too: otherwise it runs its seed to the end
        # unseen, writing into a run directory that a resumed run may be writing as well.
        return _orphaned() or (stop is not None and stop.is_set())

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


def plan_jobs(
    config: RunConfig, units: Sequence[Unit], workers: int, isolated: bool
) -> list[tuple[Unit, ...]]:
    """The units as jobs: each unit alone, except the seeds of a system that trains its
    seeds together (:attr:`~agents.base.Agent.trains_seeds_together`) or of any isolated
    system (one sandbox hosts a job's agents, ``isolated_batch.py``), dealt round-robin into
    one job per worker."""
    jobs: list[tuple[Unit, ...]] = []
    for system in dict.fromkeys(u.system for u in units):
        mine = [u for u in units if u.system == system]
        # isolated: nothing of the system is imported here
        together = (
            isolated
            or resolve_system(
                config.system_type(system), f"systems.{system}.type"
            ).trains_seeds_together
        )
        if together and len(mine) > 1:
            groups = min(workers, len(mine))
            jobs += [tuple(mine[i::groups]) for i in range(groups)]
        else:
            jobs += [(u,) for u in mine]
    return jobs


def _resumed_epochs(run_dir: RunDir, unit: Unit) -> int:
    """Epochs already done by an unfinished unit, for the progress bar; a checkpoint that
    cannot be read (truncated by a full disk, say) is refused before any work starts."""
    path = run_dir.checkpoint(unit)
    if not path.exists():
        return 0
    try:
        return int(load_state(path, part="records")["epochs_done"])
    except (UserError, KeyError, TypeError, ValueError) as error:
        problem = str(error) if isinstance(error, UserError) else f"{path} is damaged"
        raise UserError(
            f"{problem}: delete it to rerun {unit.system} seed {unit.seed_index} from the "
            "start (runs are deterministic: the same records; finished seeds are kept)"
        ) from None


class RunProgress:
    """The progress of a run: epochs of all its units, units done, elapsed and remaining time,
    labelled with the run directory; also where the run's messages go (stderr).

    :param label: the run directory.
    :param units: how many units (system x seed) the run has.
    :param units_done: how many of them are finished already.
    :param epochs: epochs per unit.
    :param epochs_done: epochs already done over all units (finished and checkpointed).
    :param show: draw the bar (messages are printed either way). When stderr is not a
        terminal (a log file, a batch job), a plain line every ``log_every_s`` seconds and at
        every finished unit stands in for the bar, which would show nothing there.
    :param log_every_s: seconds between those lines.
    """

    def __init__(
        self,
        label: str,
        units: int,
        units_done: int,
        epochs: int,
        epochs_done: int,
        show: bool,
        log_every_s: float = 600.0,
    ) -> None:
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self.console = Console(stderr=True)
        self.epochs = epochs
        self.bar = Progress(
            TextColumn("{task.description}"),
            BarColumn(bar_width=20),
            TextColumn("{task.completed:.0f}/{task.total:.0f} epochs of all runs,"),
            TextColumn("{task.fields[units_done]}/{task.fields[units]} runs done,"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            console=self.console,
            disable=not show,
            speed_estimate_period=1800,  # a robot epoch can take minutes
        )
        self.task = self.bar.add_task(
            label,
            total=units * epochs,
            completed=epochs_done,
            units=units,
            units_done=units_done,
        )
        self.units_done = units_done
        self.log_lines = show and not self.console.is_terminal
        self.log_every_s = log_every_s
        self._started = self._last_line = time.monotonic()
        self._epochs_at_start = epochs_done

    def __enter__(self) -> RunProgress:
        self.bar.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.bar.stop()

    def advance(self, epochs: int) -> None:
        self.bar.advance(self.task, epochs)
        if self.log_lines and time.monotonic() - self._last_line >= self.log_every_s:
            self.say(self.status_line())

    def unit_finished(self) -> None:
        self.units_done += 1
        # A unit reported only at its end (Ray) brings its epochs with it.
        completed = max(self.units_done * self.epochs, self.bar.tasks[0].completed)
        self.bar.update(self.task, units_done=self.units_done, completed=completed)
        if self.log_lines:
            self.say(self.status_line())

    def status_line(self) -> str:
        """The bar as one plain line, for a log."""
        task = self.bar.tasks[0]
        elapsed = time.monotonic() - self._started
        rate = (task.completed - self._epochs_at_start) / elapsed if elapsed > 0 else 0.0
        total = cast(float, task.total)  # the bar is made with a total
        eta = _clock((total - task.completed) / rate) if rate > 0 else "unknown"
        return (
            f"{task.description}: {task.completed:.0f}/{task.total:.0f} epochs of all runs, "
            f"{self.units_done}/{task.fields['units']} runs done, "
            f"{_clock(elapsed)} elapsed, ETA {eta}"
        )

    def say(self, message: str) -> None:
        self.console.print(message, highlight=False, soft_wrap=True)  # one line, unwrapped
        self._last_line = time.monotonic()


def _clock(seconds: float) -> str:
    minutes, secs = divmod(int(seconds), 60)
    return f"{minutes // 60}:{minutes % 60:02d}:{secs:02d}"


class _LocalProgress:
    """The queue interface of :func:`run_unit`, advancing the bar directly (one process)."""

    def __init__(self, progress: RunProgress) -> None:
        self.progress = progress
        self.last: dict[Unit, int] = {}

    def put(self, item: tuple[Unit, int]) -> None:
        unit, epochs = item
        self.progress.advance(epochs - self.last.get(unit, epochs - 1))
        self.last[unit] = epochs


STOPPING = (
    "stopping: finishing the epochs in progress; rerun the same command to resume "
    "(Ctrl-C again stops at once, losing the epochs since each run's last checkpoint)"
)


class _StopOnInterrupt:
    """While a run goes on, the first Ctrl-C (SIGINT) or ``kill`` (SIGTERM, what batch
    schedulers send) sets ``stop`` and says what happens, the second raises
    :class:`KeyboardInterrupt` at once."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, stop: threading.Event, progress: RunProgress) -> None:
        self.stop = stop
        self.progress = progress
        self.previous: dict[int, Any] = {}

    def _handle(self, signum: int, frame: Any) -> None:
        if self.stop.is_set():
            raise KeyboardInterrupt
        self.stop.set()
        self.progress.say(STOPPING)

    def __enter__(self) -> _StopOnInterrupt:
        if threading.current_thread() is threading.main_thread():
            self.previous = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        return self

    def __exit__(self, *exc: object) -> None:
        for signum, handler in self.previous.items():
            signal.signal(signum, handler)


#: the process that started this worker (``None`` outside workers)
_DRIVER_PID: int | None = None


def _ignore_interrupts() -> None:
    """Worker and manager processes: Ctrl-C (or a scheduler's SIGTERM) reaches the whole
    process group, and only the main process decides what it means. A worker remembers its
    driver (see :func:`_orphaned`)."""
    global _DRIVER_PID
    for signum in _StopOnInterrupt.SIGNALS:
        signal.signal(signum, signal.SIG_IGN)
    _DRIVER_PID = os.getppid()


def _orphaned() -> bool:
    """True in a worker whose driver has died (killed with SIGKILL, say)."""
    return _DRIVER_PID is not None and os.getppid() != _DRIVER_PID


def _run_job_in_worker(*args: Any) -> list[Unit]:
    """:func:`run_job` in a pool's worker, which exits once an orphaned job has stopped
    (it is checkpointed, and nobody is left to hand the worker more work)."""
    stopped = run_job(*args)
    if stopped and _orphaned():
        os._exit(0)
    return stopped


def _start_manager() -> None:
    """The manager process: as a worker, and it exits once its driver has died (it holds no
    state of its own; the workers check for an orphaned driver before they ask it)."""
    _ignore_interrupts()

    def exit_when_orphaned() -> None:
        while not _orphaned():
            time.sleep(1.0)
        os._exit(0)

    threading.Thread(target=exit_when_orphaned, daemon=True).start()


def _run_sequential(
    data: dict[str, Any],
    jobs: Sequence[tuple[Unit, ...]],
    root: Path,
    progress: RunProgress,
    isolated: bool = False,
    failures: list[SeedFailed] | None = None,
) -> list[Unit]:
    stop = threading.Event()
    with _StopOnInterrupt(stop, progress):
        for i, job in enumerate(jobs):
            try:
                stopped = run_job(data, job, str(root), _LocalProgress(progress), stop, isolated)
            except SeedFailed as failure:
                if failures is None:
                    raise
                failures.append(failure)  # the next jobs run all the same
                continue
            for _ in range(len(job) - len(stopped)):
                progress.unit_finished()
            if stopped or stop.is_set():
                return [*stopped, *(u for later in jobs[i + 1 :] for u in later)]
    return []


def _job_result(future: Future[list[Unit]], failures: list[SeedFailed] | None) -> list[Unit] | None:
    """A finished job's stopped units, or ``None`` for a seed that failed (added to
    ``failures``; raised without it). Any other exception of a worker's is raised."""
    try:
        return future.result()  # a worker's exception surfaces here
    except SeedFailed as failure:
        if failures is None:
            raise
        # only that seed stops: killing the other workers, as before, lost their seeds'
        # work since their last checkpoint (from scratch on resume, for a seed without one)
        failures.append(failure)
        return None


def _run_local(
    config: RunConfig,
    units: Sequence[Unit],
    root: Path,
    workers: int,
    progress: RunProgress,
    isolated: bool = False,
    failures: list[SeedFailed] | None = None,
) -> list[Unit]:
    """Run ``units`` in ``workers`` processes; return those left unfinished by a Ctrl-C.

    :param failures: receives each seed that failed (:class:`SeedFailed`), while the others
        run on; without it the first failure is raised (and the other workers killed).
    """
    data = config.resolved()
    jobs = plan_jobs(config, units, workers, isolated)
    if workers <= 1 or len(jobs) == 1:
        return _run_sequential(data, jobs, root, progress, isolated, failures)
    context = get_context("spawn")  # no torch or MuJoCo state inherited by a fork
    manager = SyncManager(ctx=context)
    manager.start(_start_manager)
    asked = threading.Event()  # set by the signal handler, which must not talk to the manager
    unfinished: list[Unit] = []
    with manager, _StopOnInterrupt(asked, progress):
        queue, stop = manager.Queue(), manager.Event()
        pool = ProcessPoolExecutor(workers, mp_context=context, initializer=_ignore_interrupts)
        try:
            futures = {
                pool.submit(_run_job_in_worker, data, job, str(root), queue, stop, isolated): job
                for job in jobs
            }
            pending: set[Future[list[Unit]]] = set(futures)
            last: dict[Unit, int] = {}
            while pending:
                if asked.is_set() and not stop.is_set():
                    stop.set()
                    for future in pending:
                        future.cancel()  # jobs not started yet stay unstarted
                done, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                while not queue.empty():
                    unit, epochs = queue.get()
                    progress.advance(epochs - last.get(unit, epochs - 1))
                    last[unit] = epochs
                for future in done:
                    job = futures[future]
                    if future.cancelled():
                        unfinished += job
                        continue
                    stopped = _job_result(future, failures)
                    if stopped is None:
                        continue
                    unfinished += stopped
                    for _ in range(len(job) - len(stopped)):
                        progress.unit_finished()
        except BaseException:
            # A second Ctrl-C (or a worker's error): stop the other workers now, not after
            # their runs; their checkpoints are written atomically, so none is half-written.
            for process in list(getattr(pool, "_processes", {}).values()):
                process.kill()  # they ignore SIGTERM
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
    return unfinished


def _run_ray(
    config: RunConfig,
    units: Sequence[Unit],
    root: Path,
    progress: RunProgress,
    isolated: bool = False,
) -> list[Unit]:
    try:
        import ray
    except ImportError:
        raise UserError("--ray needs Ray: pip install 'hgrail-bench[ray]'") from None
    if not ray.is_initialized():
        ray.init(address=os.environ.get("RAY_ADDRESS"), ignore_reinit_error=True)
    remote = ray.remote(num_cpus=1)(run_job)
    data = config.resolved()
    jobs = plan_jobs(config, units, len(units), isolated)  # a job per seed or per batch
    pending = {remote.remote(data, job, str(root), None, None, isolated): job for job in jobs}
    waiting = list(pending)
    while waiting:
        done, waiting = ray.wait(waiting, num_returns=1)
        ray.get(done)
        for _ in pending[done[0]]:
            progress.unit_finished()
    return []


#: world steps per second of one worker, whole protocol (training and evaluation), by backend
#: (``envs/backends.py`` says where each figure comes from). A rough figure: systems differ
#: (SB3 skills are slower), and so do machines.
STATED_STEPS_PER_S = {name: spec.steps_per_s for name, spec in BACKENDS.items()}
#: a budget estimated above this many hours gets a warning before it starts
WARN_ABOVE_HOURS = 24.0


def budget_warning(configs: Sequence[RunConfig], workers: int | None) -> str | None:
    """A warning when ``configs`` would take more than :data:`WARN_ABOVE_HOURS`: the training
    steps they can take (every trial to its timeout) at :data:`STATED_STEPS_PER_S`, shared by
    the workers; ``None`` for an ordinary budget."""
    steps = hours = 0.0
    units = 0
    for config in configs:
        protocol = config.protocol
        unit_steps = protocol.epochs * protocol.trials_per_epoch * protocol.trial_steps
        config_units = len(config.systems) * config.seeds
        steps += config_units * unit_steps
        units += config_units
        hours += config_units * unit_steps / STATED_STEPS_PER_S[config.backend] / 3600
    parallel = max(1, min(workers or os.cpu_count() or 1, units))
    hours /= parallel
    if hours <= WARN_ABOVE_HOURS:
        return None
    span = f"{hours / 24:,.0f} days" if hours < 24 * 365 else f"{hours / (24 * 365):,.0f} years"
    return (
        f"warning: this budget is up to {steps:,.0f} world steps of training ({units} runs, "
        f"every trial to its timeout); at about {STATED_STEPS_PER_S[configs[0].backend]:,.0f} "
        f"steps/s per worker on {parallel} workers that is roughly {span} (a rough figure: "
        "systems and machines differ); Ctrl-C stops it, and a rerun resumes"
    )


def _resume_message(root: Path, units: int, kept: int, continued: Sequence[int]) -> str | None:
    """What a rerun resumes: finished units kept, unfinished ones continued from epoch N."""
    if not kept and not continued:
        return None
    parts = [f"{kept} of {units} runs finished (kept)"]
    for epoch, count in sorted(Counter(continued).items()):
        parts.append(f"{count} continued from epoch {epoch}")
    fresh = units - kept - len(continued)
    if fresh:
        parts.append(f"{fresh} from the start")
    return f"resuming {root}: " + ", ".join(parts)


#: in a run directory while a run writes it: who holds it (pid, start, command)
LOCK_FILE = ".lock"


@contextmanager
def out_lock(root: Path) -> Iterator[None]:
    """Hold ``root``'s lock for a run (``fcntl.flock``, released when the process ends,
    however it ends): a second run into the same ``--out`` at once is refused in one line
    naming the first, rather than doing all the work twice."""
    path = root / LOCK_FILE
    handle = path.open("a+")
    try:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = " ".join(handle.read().split()) or "another process"
            raise UserError(
                f"{root} is being written by another run ({holder}): wait for it to finish "
                "or stop it, then rerun to resume; or choose another --out"
            ) from None
        except OSError:  # a file system without locks (some network mounts): run unlocked
            yield
            return
        handle.seek(0)
        handle.truncate()
        started = time.strftime("%Y-%m-%d %H:%M:%S")
        handle.write(f"pid {os.getpid()}, started {started}: {shlex.join(sys.argv)}\n")
        handle.flush()
        yield
    finally:
        handle.close()  # releases the lock


def run(
    config: RunConfig,
    out: Path,
    workers: int | None = None,
    use_ray: bool = False,
    show_progress: bool = True,
    isolated: bool = False,
) -> dict[str, Any]:
    """Run (or resume) every system on every seed, then write ``summary.json``.

    With ``isolated`` each agent runs in its own process, where only what its ``TaskView``
    allows reaches it (``isolation.py``); the records are the same.

    The first Ctrl-C lets the units in progress finish their epoch and checkpoint (and starts
    no new one), the second stops at once; either way :class:`RunInterrupted` is raised when a
    unit is left unfinished, and a rerun resumes.
    """
    run_dir = RunDir(out)
    wanted = list(config.systems)
    # a subset of systems runs under the directory's config
    config = run_dir.prepare(config, isolated)
    with out_lock(run_dir.root):
        return _run_locked(run_dir, config, wanted, workers, use_ray, show_progress, isolated)


def _run_locked(
    run_dir: RunDir,
    config: RunConfig,
    wanted: Sequence[str],
    workers: int | None,
    use_ray: bool,
    show_progress: bool,
    isolated: bool,
) -> dict[str, Any]:
    """:func:`run`'s work, under the run directory's lock."""
    out = run_dir.root
    units = [Unit(s, k) for s in wanted for k in range(config.seeds)]
    pending = [unit for unit in units if not run_dir.finished(unit, config)]
    for unit in pending:
        run_dir.refuse_pickled(
            run_dir.checkpoint(unit),
            "a checkpoint",
            f"delete it to rerun {unit.system} seed {unit.seed_index} from the start (runs are "
            "deterministic: the same records; finished seeds are kept)",
        )
    epochs = config.protocol.epochs
    workers = workers or os.cpu_count() or 1
    resumed = [_resumed_epochs(run_dir, unit) for unit in pending]
    kept = len(units) - len(pending)
    progress = RunProgress(
        str(out), len(units), kept, epochs, kept * epochs + sum(resumed), show_progress
    )
    message = _resume_message(out, len(units), kept, [e for e in resumed if e])
    if message:
        progress.say(message)
    failures: list[SeedFailed] = []
    with progress:
        if use_ray:
            unfinished = _run_ray(config, pending, out, progress, isolated)
        else:
            workers = workers if len(pending) > 1 else 1
            unfinished = _run_local(config, pending, out, workers, progress, isolated, failures)
    if failures:
        raise _failed(run_dir, config, units, failures, unfinished)
    if unfinished:
        raise RunInterrupted(
            f"interrupted: {len(unfinished)} of {len(units)} runs unfinished (finished runs "
            "and checkpoints are kept); rerun the same command to resume"
        )
    return write_summary(run_dir, config)


def _failed(
    run_dir: RunDir,
    config: RunConfig,
    units: Sequence[Unit],
    failures: Sequence[SeedFailed],
    unfinished: Sequence[Unit],
) -> UserError:
    """The one line a run with failed seeds ends on (``summary.json`` written first for the
    systems whose seeds all finished): the first failure, how many more, what is kept and how
    to resume."""
    complete = [
        name
        for name in config.systems
        if all(run_dir.finished(Unit(name, k), config) for k in range(config.seeds))
    ]
    if complete:
        write_summary(run_dir, config)  # the systems whose seeds all finished
    finished = sum(run_dir.finished(unit, config) for unit in units)
    more = f" (and {len(failures) - 1} more seeds failed)" if len(failures) > 1 else ""
    left = f", {len(unfinished)} interrupted" if unfinished else ""
    return UserError(
        f"{failures[0]}{more}; {finished} of {len(units)} runs finished and kept{left}: fix "
        "the agent and rerun the same command to resume (each unfinished seed continues from "
        "its last checkpoint)"
    )


def write_summary(run_dir: RunDir, config: RunConfig) -> dict[str, Any]:
    """Recompute every metric from the raw records and store ``summary.json``: every system of
    ``config`` whose seeds are all finished (a run of a subset of its systems leaves the others
    out until they are run)."""
    from .metrics import summarize

    path = run_dir.root / "manifest.json"
    try:
        manifest = read_json(path)
    except (OSError, ValueError) as error:  # JSONDecodeError is a ValueError
        raise damaged_manifest(path, error) from None
    finished = [
        name
        for name in config.systems
        if all(run_dir.raw(Unit(name, k)).exists() for k in range(config.seeds))
    ]
    summarized = only_systems(config, finished)
    summary = {
        "config_hash": config.config_hash(),
        "versions": manifest["versions"],
        "systems": summarize(summarized, run_dir.load_records(summarized)),
    }
    atomic_write_json(run_dir.root / "summary.json", summary)
    return summary
