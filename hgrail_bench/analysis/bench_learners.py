"""Speed of the built-in kinematic learners: the NumPy reference path beside the compiled
path (``hgrail_bench/kernels.py``), in the same run.

Each system trains one seed under experiment 1's protocol (graph G1, K=8 trials of T=70
steps) twice, once per path, the two runs alternating epoch by epoch so that a change of
the machine's load falls on both; then each is evaluated. A step's time is everything a
control step costs a run: the agent's calls, the world's step and the protocol's own work,
per world step (training epochs, then evaluations, per world of the evaluation batch). On
the compiled path a training trial runs as one compiled loop (``harness/compiled_trial.py``)
where the agent's and the world's work interleave, so the learner's share is not timed
apart. Times are the thread's CPU time (``time.thread_time``): on a shared machine wall
time also counts the waits for a core, which swing with the load (the training step's wall
time is given too).
"""

from __future__ import annotations

import time
from typing import Any

from .. import kernels
from ..harness.config import RunConfig, parse_config
from ..harness.protocol import UnitRun
from .bench import reference_rates

#: the built-in systems whose skills are utility models over a world model
LEARNERS = ("hgrail", "mgrail", "mgrail_chain", "bandit_mdb")
PATHS = ("numpy", "compiled")


def bench_config(systems: tuple[str, ...] = LEARNERS) -> RunConfig:
    """Experiment 1's protocol and graph, one seed of each of ``systems``."""
    return parse_config(
        {
            "name": "bench_learners",
            "seeds": 1,
            "world": {"schedule": [{"from_epoch": 0, "graph": "G1"}]},
            "protocol": {"epochs": 500, "trials_per_epoch": 8, "trial_steps": 70},
            "systems": {name: {} for name in systems},
        }
    )


def _per_step(seconds: float, steps: int) -> float:
    return seconds / max(steps, 1) * 1e6


def _side_by_side(numpy_us: float, compiled_us: float) -> dict[str, float]:
    return {
        "numpy_us_per_step": round(numpy_us, 1),
        "compiled_us_per_step": round(compiled_us, 1),
        "ratio": round(numpy_us / compiled_us, 2),
    }


def warm_up_compiled(config: RunConfig, system: str) -> None:
    """Compile every kernel the compiled path runs for ``system`` (or load it from numba's
    cache), on a throwaway seed: two training epochs and an evaluation, so that the
    benches time no compilation."""
    kernels.use("compiled")
    unit = UnitRun(config, system, 1)
    for epoch in range(2):
        unit.train_epoch(epoch)
    unit._evaluate(2)
    unit.close()


def bench_system(config: RunConfig, system: str, epochs: int, evaluations: int) -> dict[str, Any]:
    """One system's training and evaluation steps on both paths (see the module docstring).

    :param config: from :func:`bench_config`.
    :param system: a name under ``config.systems``.
    :param epochs: training epochs per path.
    :param evaluations: evaluations per path after training.
    """
    warm_up_compiled(config, system)  # compiling is not a step
    units: dict[str, UnitRun] = {}
    train = dict.fromkeys(PATHS, 0.0)
    train_wall = dict.fromkeys(PATHS, 0.0)
    for path in PATHS:
        kernels.use(path)
        units[path] = UnitRun(config, system, 0)
        units[path]._evaluate(0)
    for epoch in range(epochs):
        for path in PATHS:
            kernels.use(path)
            start, wall = time.thread_time(), time.perf_counter()
            units[path].train_epoch(epoch)
            train[path] += time.thread_time() - start
            train_wall[path] += time.perf_counter() - wall
    train_steps = {path: units[path].world.steps_taken for path in PATHS}
    evaluation = dict.fromkeys(PATHS, 0.0)
    eval_start = {path: units[path].eval_world.steps_taken for path in PATHS}
    for _ in range(evaluations):
        for path in PATHS:
            kernels.use(path)
            start = time.thread_time()
            units[path]._evaluate(epochs)
            evaluation[path] += time.thread_time() - start
    eval_steps = {path: units[path].eval_world.steps_taken - eval_start[path] for path in PATHS}
    for unit in units.values():
        unit.close()
    return {
        **_side_by_side(
            _per_step(train["numpy"], train_steps["numpy"]),
            _per_step(train["compiled"], train_steps["compiled"]),
        ),
        "train_steps": train_steps["numpy"],
        "train_step_wall": _side_by_side(
            _per_step(train_wall["numpy"], train_steps["numpy"]),
            _per_step(train_wall["compiled"], train_steps["compiled"]),
        ),
        "eval": _side_by_side(
            _per_step(evaluation["numpy"], eval_steps["numpy"]),
            _per_step(evaluation["compiled"], eval_steps["compiled"]),
        ),
        "eval_steps": eval_steps["numpy"],
    }


def _in_reference(us_per_step: float, reference: dict[str, Any]) -> dict[str, float]:
    """A step's time as the number of reference steps (calls) that take as long."""
    return {
        "in_cartpole_steps": round(us_per_step * reference["cartpole_v1_steps_per_s"] / 1e6, 3),
        "in_numpy_kernel_calls": round(
            us_per_step * reference["numpy_kernel_calls_per_s"] / 1e6, 3
        ),
    }


def bench_learners(
    epochs: int = 10, evaluations: int = 2, systems: tuple[str, ...] = LEARNERS
) -> dict[str, Any]:
    """µs per training and evaluation step of each learner on both paths, with the ratios,
    and each figure in units of the references measured in the same run
    (:func:`~hgrail_bench.analysis.bench.reference_rates`, before and after the systems;
    their mean).

    :param epochs: training epochs per system and path (from a fresh agent).
    :param evaluations: evaluations per system and path after training.
    :param systems: which learners.
    """
    before = reference_rates()
    config = bench_config(systems)
    chosen = kernels.active()
    try:
        results = {name: bench_system(config, name, epochs, evaluations) for name in systems}
    finally:
        kernels.use(chosen)
    after = reference_rates()
    reference = {
        **before,
        "cartpole_v1_steps_per_s": round(
            (before["cartpole_v1_steps_per_s"] + after["cartpole_v1_steps_per_s"]) / 2
        ),
        "numpy_kernel_calls_per_s": round(
            (before["numpy_kernel_calls_per_s"] + after["numpy_kernel_calls_per_s"]) / 2
        ),
        "before": before,
        "after": after,
    }
    for result in results.values():
        result["relative"] = {
            path: {
                "train": _in_reference(result[f"{path}_us_per_step"], reference),
                "eval": _in_reference(result["eval"][f"{path}_us_per_step"], reference),
            }
            for path in PATHS
        }
    return {
        "epochs": epochs,
        "evaluations": evaluations,
        "protocol": "exp1 (G1, K=8, T=70), one seed per system and path",
        "step": "a whole control step: the agent, the world and the protocol",
        "clock": "thread CPU time (time.thread_time), but train_step_wall",
        "systems": results,
        "reference": reference,
        "goal": {"ratio_at_least": 5},
    }
