"""The cost of the sandbox: the same seeds of an outside agent in this process and in
isolation (``harness/sandbox.py``), side by side in one run.

Two agents: a cheap scripted one that moves straight at a random goal using the offsets
(written to a temporary package here: the sandbox's cost shows most on a cheap agent), and
the worked example ``examples/novelty_agent`` (a learner on the GRAIL parts) when it is
importable. Each trains K seeds under a short protocol (graph G1, K=8 trials of T=70 steps)
in this process one after the other, then the same K seeds batched in one sandbox
(``harness/isolated_batch.py``: one message a step for every seed, as ``run --isolated`` and
``verify --rerun`` run them), then seed 0 alone in a sandbox of its own; the records are
compared byte for byte. Times are wall-clock seconds, the sandbox's start included (its CPU
runs in another process, which ``time.thread_time`` here would not count). Beside them,
where the batched time went: the start, the wall time from each message sent to its reply
(of which the child's own seconds in the agents' calls, the rest the pipe and the wake-ups),
and this process's time outside the pipe (the worlds, packing, pickling, the seeds' threads
handing over), with this process's CPU seconds for each side (the machine's load shows as
wall time beyond them).
"""

from __future__ import annotations

import importlib.util
import sys
import tempfile
import textwrap
import time
from pathlib import Path
from typing import Any

from ..harness.config import RunConfig, parse_config
from ..harness.isolated_batch import run_seeds
from ..harness.protocol import UnitRun
from ..harness.storage import raw_bytes

#: the goal: a sandboxed seed costs at most this many times the same seed in this process
GOAL_RATIO = 1.5

#: the cheap outside agent (its module, written to a temporary package)
_SCRIPTED = '''
"""A scripted agent for the isolation bench: a random goal, straight at it."""

import numpy as np

from hgrail_bench.agents.base import Agent, reach


class StraightReach(Agent):
    uses_torch = False
    scripted_motion = True

    def select_goal(self, lit):
        return int(self.rng.integers(self.n))

    def act(self, goals, perception, explore, rng):
        return reach(perception.offsets[np.arange(len(goals)), goals], self.task.step_size)
'''
SCRIPTED_MODULE = "hgrail_bench_isolation_bench"
NOVELTY = "hgrail_novelty.agent:CountNovelty"


def bench_config(systems: dict[str, str], epochs: int) -> RunConfig:
    """Experiment 1's graph and trials, ``epochs`` epochs, one seed, an evaluation at the
    end; ``systems``: name -> type. Nothing is imported here (the types are outside code)."""
    return parse_config(
        {
            "name": "bench_isolation",
            "seeds": 1,
            "world": {"schedule": [{"from_epoch": 0, "graph": "G1"}]},
            "protocol": {
                "epochs": epochs,
                "trials_per_epoch": 8,
                "trial_steps": 70,
                "eval_every": epochs,
                "checkpoint_every": epochs,
            },
            "systems": {name: {"type": spec} for name, spec in systems.items()},
        },
        resolve_systems=False,
    )


def _novelty_available() -> str | None:
    """Why the worked example cannot run, or ``None`` (put on ``sys.path`` from a checkout)."""
    if importlib.util.find_spec("hgrail_novelty") is not None:
        return None
    example = Path(__file__).resolve().parents[2] / "examples" / "novelty_agent"
    if (example / "hgrail_novelty").is_dir():
        sys.path.insert(0, str(example))
        importlib.invalidate_caches()
        return None
    return "examples/novelty_agent is neither installed nor in a checkout beside the package"


def _timed_seeds(config: RunConfig, system: str, seeds: int) -> tuple[float, float, list[bytes]]:
    """Wall and CPU seconds of ``seeds`` seeds in this process one after the other, and
    their records' bytes."""
    wall, cpu = time.perf_counter(), time.process_time()
    records = [raw_bytes(UnitRun(config, system, i).run()) for i in range(seeds)]
    return time.perf_counter() - wall, time.process_time() - cpu, records


def _batched_seeds(
    config: RunConfig, system: str, seeds: int
) -> tuple[float, float, list[bytes | None], dict[str, float]]:
    """Wall and CPU (this process) seconds of ``seeds`` seeds batched in one sandbox, their
    records' bytes (``None``: the seed failed) and the batch's count of where time went."""
    stats: dict[str, float] = {}
    wall, cpu = time.perf_counter(), time.process_time()
    ran = run_seeds(config, system, list(range(seeds)), stats=stats)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    records = [None if isinstance(r, BaseException) else raw_bytes(r[0]) for r in ran.values()]
    return wall, cpu, records, stats


def _alone_seed(config: RunConfig, system: str) -> tuple[float, bytes, int]:
    """Seconds of seed 0 alone in a sandbox of its own, its records' bytes, its round trips."""
    start = time.perf_counter()
    unit = UnitRun(config, system, 0, isolated=True)
    records = unit.run()
    return time.perf_counter() - start, raw_bytes(records), getattr(unit.agent, "round_trips", 0)


def bench_system(config: RunConfig, system: str, seeds: int) -> dict[str, Any]:
    """``seeds`` seeds of ``system`` in this process and batched in a sandbox, and seed 0
    alone sandboxed (after an untimed warm-up of each, which loads numba's kernels and the
    sandbox's files into the caches)."""
    warm = bench_config({system: config.system_type(system)}, 1)
    UnitRun(warm, system, 0).run()
    run_seeds(warm, system, [0, 1])
    in_process, in_cpu, plain = _timed_seeds(config, system, seeds)
    batched, batched_cpu, together, stats = _batched_seeds(config, system, seeds)
    alone, alone_records, trips = _alone_seed(config, system)
    one_in_process = in_process / seeds
    outside_pipe = batched - stats["start_s"] - stats["exchange_s"]
    pipe = stats["exchange_s"] - stats["child_agent_s"]
    return {
        "type": config.system_type(system),
        "seeds": seeds,
        "in_process_s": round(in_process, 2),
        "batched_s": round(batched, 2),
        "per_seed_in_process_s": round(one_in_process, 3),
        "per_seed_batched_s": round(batched / seeds, 3),
        "ratio": round(batched / in_process, 2),
        "ratio_without_start": round((batched - stats["start_s"]) / in_process, 2),
        "records_identical": together == plain,
        "where_batched_time_went": {
            "sandbox_start_s": round(stats["start_s"], 2),
            "child_agents_s": round(stats["child_agent_s"], 2),
            "pipe_and_wakeups_s": round(pipe, 2),
            "parent_outside_pipe_s": round(outside_pipe, 2),
            "parent_cpu_s": round(batched_cpu, 2),
            "in_process_cpu_s": round(in_cpu, 2),
            "exchanges": int(stats["exchanges"]),
            "calls_per_exchange": round(stats["calls"] / max(stats["exchanges"], 1), 2),
            "us_per_exchange_in_pipe": round(pipe / max(stats["exchanges"], 1) * 1e6, 1),
            "us_per_seed_step_in_process": round(in_process / max(stats["calls"], 1) * 1e6, 1),
        },
        "alone": {
            "sandboxed_s": round(alone, 2),
            "ratio": round(alone / one_in_process, 2),
            "round_trips": trips,
            "records_identical": alone_records == plain[0],
        },
    }


def bench_isolation(epochs: int = 20, seeds: int = 10) -> dict[str, Any]:
    """Seconds of ``seeds`` seeds in this process and batched in a sandbox, and their
    ratio (the same per seed), for the scripted agent and the worked example.

    :param epochs: training epochs of each timed seed.
    :param seeds: seeds timed each way.
    """
    results: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="hgrail-bench-isolation-") as folder:
        package = Path(folder) / SCRIPTED_MODULE
        package.mkdir()
        (package / "__init__.py").write_text(textwrap.dedent(_SCRIPTED))
        sys.path.insert(0, folder)
        importlib.invalidate_caches()
        try:
            systems = {"scripted": f"{SCRIPTED_MODULE}:StraightReach"}
            missing = _novelty_available()
            if missing is None:
                systems["novelty"] = NOVELTY
            config = bench_config(systems, epochs)
            results = {name: bench_system(config, name, seeds) for name in systems}
            if missing is not None:
                results["novelty"] = {"type": NOVELTY, "skipped": missing}
        finally:
            sys.path.remove(folder)
    return {
        "epochs": epochs,
        "seeds": seeds,
        "protocol": "exp1's graph G1, K=8, T=70, an evaluation at the end",
        "clock": "wall-clock seconds of all the seeds, the sandbox's start included",
        "systems": results,
        "goal": {"ratio_at_most": GOAL_RATIO},
    }
