"""Wall time of whole benchmark runs: the commands of the speed table, run and timed as a
user runs them (a fresh run directory, the command line, its worker processes).

Each run is ``hgrail-bench run ...`` in a child process; its wall time is the child's, its
CPU time the child's and its workers' (user + sys, as ``time`` reports it). Beside each run,
the machine's load average before and after and the references of every bench
(:func:`~hgrail_bench.analysis.bench.reference_rates`, before the first run and after the
last), so that a reader can tell a slow machine from a slow run.
"""

from __future__ import annotations

import datetime
import os
import resource
import shlex
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .. import kernels
from ..errors import UserError
from ..harness.machine import cpu_identity
from .bench import reference_rates


@dataclass(frozen=True)
class TimedRun:
    """A benchmark whose whole run is timed.

    :param what: the row's description.
    :param arguments: ``hgrail-bench`` arguments, without ``--workers`` and ``--out``.
    :param goal_s: the wall time it should take on the 2-core machine (issue 29).
    :param references: what the run's records are checked against: ``PROTOCOL`` (the
        reference entries ``reference-PROTOCOL_SYSTEM``) or ``suite:NAME``.
    """

    what: str
    arguments: tuple[str, ...]
    goal_s: float
    references: str


#: the timed benchmarks, by name (``hgrail-bench bench --runs NAME,...``)
RUNS = {
    "exp1": TimedRun(
        "experiment 1, 3 systems x 20 seeds x 500 epochs",
        ("run", "configs/exp1.yaml"),
        180.0,
        "exp1",
    ),
    "exp2": TimedRun(
        "experiment 2, hgrail and mgrail x 20 seeds x 2000 epochs",
        ("run", "configs/exp2.yaml", "--systems", "hgrail,mgrail"),
        600.0,
        "exp2",
    ),
    "random-test": TimedRun(
        "the random-test suite, one system (hgrail: 10 tasks x 10 seeds x 500 epochs)",
        ("run", "--suite", "random-test", "--systems", "hgrail"),
        600.0,
        "suite:random-test",
    ),
}


def timed_runs(names: str) -> list[str]:
    """The names of ``--runs`` (comma-separated), checked."""
    chosen = [name for name in names.split(",") if name]
    unknown = [name for name in chosen if name not in RUNS]
    if unknown or not chosen:
        raise UserError(
            f"--runs: unknown benchmark {', '.join(unknown) or '(none)'} (known: {', '.join(RUNS)})"
        )
    return chosen


def command_line(run: TimedRun, workers: int) -> str:
    """The command as a user types it (the speed table shows it)."""
    return shlex.join(["hgrail-bench", *run.arguments, "--workers", str(workers)])


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def time_run(run: TimedRun, workers: int, out: Path) -> dict[str, Any]:
    """Run ``run`` into the fresh directory ``out`` and time it.

    :raises UserError: when the run fails (its last output lines in the message).
    """
    command = [sys.executable, "-m", "hgrail_bench", *run.arguments]
    command += ["--workers", str(workers), "--out", str(out), "--quiet"]
    load_before = os.getloadavg()
    cpu_before = _children_cpu_s()
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - start
    cpu = _children_cpu_s() - cpu_before
    if done.returncode != 0:
        tail = " | ".join((done.stderr or done.stdout).strip().splitlines()[-3:])
        raise UserError(f"bench --runs: `{command_line(run, workers)}` failed: {tail}")
    return {
        "what": run.what,
        "command": command_line(run, workers),
        "workers": workers,
        "wall_s": round(wall, 1),
        "cpu_s": round(cpu, 1),
        "goal_s": run.goal_s,
        "load_before": [round(x, 2) for x in load_before],
        "load_after": [round(x, 2) for x in os.getloadavg()],
        "run_dir": str(out),
        "references": run.references,
    }


def bench_runs(
    names: Sequence[str],
    workers: int,
    root: Path,
    check: Callable[[str, Path], dict[str, Any]] | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Time each benchmark of ``names`` (:data:`RUNS`) into ``root/NAME`` (which must not
    exist: a run directory resumes), with the references measured before the first and after
    the last.

    :param check: ``check(references, run_dir)``, what the run's records are compared with
        (the reference entries, by the leaderboard's replication rule), stored under
        ``matches``.
    :param progress: told the command before each run starts.
    """
    for name in names:
        if (root / name).exists():
            raise UserError(f"bench --runs: {root / name} exists (a run directory resumes)")
    before = reference_rates()
    runs = {}
    for name in names:
        run = RUNS[name]
        if progress is not None:
            progress(command_line(run, workers))
        runs[name] = time_run(run, workers, root / name)
        if check is not None:
            runs[name]["matches"] = check(run.references, root / name)
    return {
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "cpu": cpu_identity(),
        "cpus": os.cpu_count(),
        "kernels": kernels.active(),
        "runs": runs,
        "reference": {"before": before, "after": reference_rates()},
    }
