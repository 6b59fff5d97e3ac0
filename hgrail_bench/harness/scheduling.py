"""Where a run's jobs run: its units planned as jobs (:func:`plan_jobs`), the jobs run in
this process, in a pool of worker processes (:func:`run_local`) or on a Ray cluster
(:func:`run_ray`), the progress the workers report, Ctrl-C and SIGTERM (the first stops after
the epochs in progress, the second at once), and the warning for a budget that would take days.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from multiprocessing import get_context
from multiprocessing.managers import SyncManager
from pathlib import Path
from typing import Any

from ..envs.backends import BACKENDS
from ..errors import UserError
from .config import RunConfig
from .jobs import SeedFailed, orphaned, remember_driver, run_job
from .progress import RunProgress
from .run_dir import Unit
from .systems import resolve_system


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


class _LocalProgress:
    """The queue interface of :func:`~.jobs.run_unit`, advancing the bar directly (one process)."""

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


def _ignore_interrupts() -> None:
    """Worker and manager processes: Ctrl-C (or a scheduler's SIGTERM) reaches the whole
    process group, and only the main process decides what it means. A worker remembers its
    driver (see :func:`~.jobs.orphaned`)."""
    for signum in _StopOnInterrupt.SIGNALS:
        signal.signal(signum, signal.SIG_IGN)
    remember_driver()


def _run_job_in_worker(*args: Any) -> list[Unit]:
    """:func:`run_job` in a pool's worker, which exits once an orphaned job has stopped
    (it is checkpointed, and nobody is left to hand the worker more work)."""
    stopped = run_job(*args)
    if stopped and orphaned():
        os._exit(0)
    return stopped


def _start_manager() -> None:
    """The manager process: as a worker, and it exits once its driver has died (it holds no
    state of its own; the workers check for an orphaned driver before they ask it)."""
    _ignore_interrupts()

    def exit_when_orphaned() -> None:
        while not orphaned():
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


def run_local(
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


def run_ray(
    config: RunConfig,
    units: Sequence[Unit],
    root: Path,
    progress: RunProgress,
    isolated: bool = False,
) -> list[Unit]:
    try:
        # ray is an optional extra and slow to import: only with --ray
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
