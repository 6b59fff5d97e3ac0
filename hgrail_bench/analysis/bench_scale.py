"""How the cost of an epoch grows with the number of buttons: the world and each built-in
learner on generated worlds of 6, 8, 10 and 12 buttons (the ``scale`` suite's graph family),
beside the paper's six-button world, in one run.

Each (world, system) pair trains one fresh seed for ``epochs`` epochs and then evaluates it
``evaluations`` times; an epoch's cost is its training time plus an evaluation's time divided
by the protocol's ``eval_every`` (what a run pays per epoch). The *world* is the ``random``
system: a trivial agent, so its cost is the world's step and the protocol's own work. Times
are the thread's CPU time (``time.thread_time``). The growth with ``n`` is the slope of
log(cost) against log(n) over the generated sizes (1: linear, 2: quadratic).
"""

from __future__ import annotations

import io
import time
from pathlib import Path
from typing import Any

import numpy as np

from .. import kernels
from ..envs.families import family_tasks
from ..harness.config import RunConfig, parse_config
from ..harness.protocol import UnitRun
from ..harness.storage import atomic_write_bytes
from ..harness.suites import _family_task_data
from .bench_learners import LEARNERS, warm_up_compiled
from .styles import line_styles

SIZES = (6, 8, 10, 12)
#: the ``scale`` suite's family (configs/suites/scale.yaml): depth 3, fan-in up to 3
SCALE_DEPTH, SCALE_FAN_IN = 3, 3
WORLD = "random"  # the world's cost: a system whose agent does nearly nothing
#: the goals of issue 48: the world's cost linear in n, a learner's at most quadratic
GOALS = {"world_exponent_at_most": 1.0, "learner_exponent_at_most": 2.0}
PROTOCOL = {"epochs": 300, "trials_per_epoch": 8, "trial_steps": 70, "eval_every": 25}


def scale_config(n: int | None, systems: tuple[str, ...]) -> RunConfig:
    """The first test task of the scale family at ``n`` buttons (``None``: the paper's world,
    graph G1), with one seed of each of ``systems``."""
    world: dict[str, Any] = {"schedule": [{"from_epoch": 0, "graph": "G1"}]}
    if n is not None:
        task = family_tasks("test", n, SCALE_DEPTH, 1, SCALE_FAN_IN)[0]
        world = _family_task_data(task)["world"]
    return parse_config(
        {
            "name": f"bench_scale_{n or 'paper'}",
            "seeds": 1,
            "world": world,
            "protocol": PROTOCOL,
            "systems": {name: {} for name in systems},
        }
    )


def _epoch_cost(config: RunConfig, system: str, epochs: int, evaluations: int) -> dict[str, float]:
    unit = UnitRun(config, system, 0)
    start = time.thread_time()
    for epoch in range(epochs):
        unit.train_epoch(epoch)
    train = (time.thread_time() - start) / epochs
    start = time.thread_time()
    for _ in range(evaluations):
        unit._evaluate(epochs)
    evaluation = (time.thread_time() - start) / evaluations
    unit.close()
    per_epoch = train + evaluation / config.protocol.eval_every
    return {
        "train_ms_per_epoch": round(1e3 * train, 2),
        "eval_ms": round(1e3 * evaluation, 2),
        "ms_per_epoch": round(1e3 * per_epoch, 2),
    }


def growth_exponent(sizes: tuple[int, ...], costs: list[float]) -> float:
    """The slope of log(cost) against log(n): cost ~ n ** slope."""
    slope = np.polyfit(np.log(np.array(sizes, dtype=float)), np.log(np.array(costs)), 1)[0]
    return round(float(slope), 2)


def bench_scale(
    epochs: int = 20,
    evaluations: int = 2,
    sizes: tuple[int, ...] = SIZES,
    systems: tuple[str, ...] = (WORLD, *LEARNERS),
) -> dict[str, Any]:
    """Each system's cost per epoch on the paper's world and at each size, and its growth.

    :param epochs: training epochs per (world, system), from a fresh agent.
    :param evaluations: evaluations per (world, system) after training.
    """
    configs = {"paper": scale_config(None, systems)} | {
        str(n): scale_config(n, systems) for n in sizes
    }
    if kernels.active() == "compiled":
        for system in systems:
            if system != WORLD:
                warm_up_compiled(configs["paper"], system)  # compiling is not an epoch
    results: dict[str, dict[str, Any]] = {}
    for system in systems:
        rows = {
            where: _epoch_cost(config, system, epochs, evaluations)
            for where, config in configs.items()
        }
        costs = [rows[str(n)]["ms_per_epoch"] for n in sizes]
        goal = GOALS["world_exponent_at_most" if system == WORLD else "learner_exponent_at_most"]
        exponent = growth_exponent(sizes, costs)
        results[system] = {
            "worlds": rows,
            "exponent": exponent,
            "goal_exponent_at_most": goal,
            "meets_goal": exponent <= goal,
            "ratio_12_to_paper": round(
                rows[str(max(sizes))]["ms_per_epoch"] / rows["paper"]["ms_per_epoch"], 2
            ),
        }
    return {
        "epochs": epochs,
        "evaluations": evaluations,
        "sizes": list(sizes),
        "family": f"scale suite: depth {SCALE_DEPTH}, fan-in up to {SCALE_FAN_IN}, test split",
        "protocol": PROTOCOL,
        "kernels": kernels.active(),
        "clock": "thread CPU time (time.thread_time)",
        "world": f"the {WORLD} system: the world's step and the protocol's work",
        "systems": results,
        "goals": GOALS,
    }


def cost_figure(result: dict[str, Any]) -> Any:
    """The cost of an epoch against the world's number of buttons, one line per system with its
    growth exponent, the paper's world as a hollow marker at 6."""
    # matplotlib is slow to import: only where a figure is drawn
    from matplotlib.figure import Figure

    figure = Figure(figsize=(8, 4), layout="constrained")
    axes = figure.add_subplot()
    sizes = result["sizes"]
    styles = line_styles(result["systems"])
    for system, timed in result["systems"].items():
        style = styles[system]
        costs = [timed["worlds"][str(n)]["ms_per_epoch"] for n in sizes]
        label = f"{system} (n^{timed['exponent']})"
        axes.plot(
            sizes, costs, marker="o", label=label, color=style.color, linestyle=style.linestyle
        )
        paper = timed["worlds"]["paper"]["ms_per_epoch"]
        axes.plot([6], [paper], marker="o", fillstyle="none", color=style.color)
    axes.set_ylim(bottom=0)
    axes.set_xticks(sizes, [str(n) for n in sizes])
    axes.set_xlabel("buttons in the world")
    axes.set_ylabel("ms per epoch (CPU, evaluation amortised)")
    axes.set_title("Epoch cost against world size (hollow: the paper's six)")
    figure.legend(loc="outside right upper", fontsize="small")
    return figure


def write_cost_figure(result: dict[str, Any], path: Path) -> None:
    # matplotlib is slow to import: only where a figure is drawn
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    figure = cost_figure(result)
    FigureCanvasAgg(figure)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=100)
    atomic_write_bytes(path, buffer.getvalue())
