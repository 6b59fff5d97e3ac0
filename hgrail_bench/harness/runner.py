"""The run harness's entry: :func:`run` runs (or resumes) every system of a config on every
seed into a run directory, then writes its summary, and ends on one line when seeds failed or
the run was interrupted.

Its parts are modules of their own: the run directory's layout, manifest and lock
(``run_dir.py``), one job's work in a process (``jobs.py``), where the jobs run, in worker
processes or on Ray, and what Ctrl-C does (``scheduling.py``), the progress bar
(``progress.py``), ``summary.json`` (``summary.py``); TensorBoard's events are written as each
seed runs (``tensorboard_events.py``).
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import UserError
from .config import RunConfig
from .jobs import SeedFailed
from .progress import RunProgress
from .run_dir import RunDir, Unit, out_lock
from .scheduling import run_local, run_ray
from .state_io import load_state
from .summary import write_summary


class RunInterrupted(KeyboardInterrupt):
    """The user stopped a run and some of its units are unfinished (their state is kept)."""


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
            unfinished = run_ray(config, pending, out, progress, isolated)
        else:
            workers = workers if len(pending) > 1 else 1
            unfinished = run_local(config, pending, out, workers, progress, isolated, failures)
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
