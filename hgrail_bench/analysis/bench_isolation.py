"""The cost of the sandbox: the same seed of an outside agent in this process and in
isolation (``harness/sandbox.py``), side by side in one run.

Two agents: a cheap scripted one that moves straight at a random goal using the offsets
(written to a temporary package here: the sandbox's cost shows most on a cheap agent), and
the worked example ``examples/novelty_agent`` (a learner on the GRAIL parts) when it is
importable. Each trains one seed under a short protocol (graph G1, K=8 trials of T=70 steps)
in this process, then sandboxed; the records of the two are compared byte for byte. Times
are wall-clock seconds of the whole seed, the sandbox's start included (its CPU runs in
another process, which ``time.thread_time`` here would not count); the start alone and the
cost of a round trip (the sandboxed seed less its start and the in-process seed, per reply
awaited) are given beside.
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
from ..harness.isolation import IsolatedAgent
from ..harness.protocol import UnitRun
from ..leaderboard.replicate import raw_bytes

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


def _timed_seed(config: RunConfig, system: str, isolated: bool) -> tuple[float, bytes, int]:
    """Seconds of the seed, its records' bytes, and its round trips (isolated)."""
    start = time.perf_counter()
    unit = UnitRun(config, system, 0, isolated=isolated)
    records = unit.run()
    seconds = time.perf_counter() - start
    return seconds, raw_bytes(records), getattr(unit.agent, "round_trips", 0)


def _start_seconds(config: RunConfig, system: str) -> float:
    """Seconds to start the sandbox and build the agent in it (declarations included)."""
    start = time.perf_counter()
    IsolatedAgent(config, system, 0).close()
    return time.perf_counter() - start


def bench_system(config: RunConfig, system: str) -> dict[str, Any]:
    """One seed of ``system`` in this process and sandboxed (after an untimed warm-up of
    each, which loads numba's kernels and the sandbox's files into the caches)."""
    warm = bench_config({system: config.system_type(system)}, 1)
    _timed_seed(warm, system, False)
    _timed_seed(warm, system, True)
    in_process, plain, _ = _timed_seed(config, system, False)
    sandboxed, isolated, trips = _timed_seed(config, system, True)
    start = _start_seconds(config, system)
    return {
        "type": config.system_type(system),
        "in_process_s": round(in_process, 2),
        "sandboxed_s": round(sandboxed, 2),
        "ratio": round(sandboxed / in_process, 2),
        "records_identical": plain == isolated,
        "sandbox_start_s": round(start, 2),
        "round_trips": trips,
        "us_per_round_trip": round((sandboxed - start - in_process) / max(trips, 1) * 1e6, 1),
    }


def bench_isolation(epochs: int = 10) -> dict[str, Any]:
    """Seconds of one seed in this process and sandboxed, and their ratio, for the scripted
    agent and the worked example.

    :param epochs: training epochs of the timed seed.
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
            results = {name: bench_system(config, name) for name in systems}
            if missing is not None:
                results["novelty"] = {"type": NOVELTY, "skipped": missing}
        finally:
            sys.path.remove(folder)
    return {
        "epochs": epochs,
        "protocol": "exp1's graph G1, K=8, T=70, one seed, an evaluation at the end",
        "clock": "wall-clock seconds of the whole seed, the sandbox's start included",
        "systems": results,
        "goal": {"ratio_at_most": GOAL_RATIO},
    }
