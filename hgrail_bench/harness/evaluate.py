"""Re-evaluate a run's final agents, on the same backend or another, without retraining.

Every finished unit of a run keeps its final agent (``agents/<system>/seed_<kkk>.npz``: the
agent's state and the evaluation stream just before the run's last evaluation). This module
loads it, puts it in a fresh evaluation world of the named backend, runs the protocol's
evaluation (:func:`~hgrail_bench.harness.protocol.evaluate`: task and skill competence, same
budgets, the graph in force at the end of the run) and stores the result beside the originals in
``evaluations/<backend>/<system>/seed_<kkk>.json``. On the run's own backend it reproduces the
run's last evaluation exactly; on the robot it measures whether what was learnt on the twin
holds there.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..envs.calibration import backend_calibration, calibration_of
from ..errors import UserError
from ..records import SeedEvaluation, StoredEvaluation
from .config import RunConfig, parse_config
from .isolation import IsolatedAgent, in_process_state
from .metrics import aggregate
from .progress import Progress
from .protocol import (
    evaluate,
    make_eval_world,
    set_torch_rng_state,
    set_world_noise_state,
    single_threaded_torch,
    start_agent,
    unit_seeds,
    world_options,
)
from .run_dir import RunDir, Unit
from .state_io import load_state, system_modules
from .storage import atomic_write_json, load_json
from .systems import resolve_system

if TYPE_CHECKING:
    from ..agents.base import Agent
    from .protocol import Evaluation


def _units(run_dir: RunDir, config: RunConfig, systems: list[str] | None) -> list[Unit]:
    wanted = list(config.systems) if not systems else systems
    unknown = [name for name in wanted if name not in config.systems]
    if unknown:
        raise UserError(
            f"--systems: {', '.join(unknown)} not in the run (it has: {', '.join(config.systems)})"
        )
    units = [Unit(system, k) for system in wanted for k in range(config.seeds)]
    for unit in units:
        _refuse_pickled(run_dir, unit)
    missing = [u for u in units if not run_dir.final_agent(u).exists()]
    if len(missing) == len(units):
        raise UserError(
            f"{run_dir.root} keeps no final agents (agents/): finish the run first, or rerun "
            "it with this version (older runs did not keep them)"
        )
    return [u for u in units if u not in missing]


def _refuse_pickled(run_dir: RunDir, unit: Unit) -> None:
    run_dir.refuse_pickled(
        run_dir.final_agent(unit),
        "a final agent",
        "rerun the run with this version into a new directory to keep its final agents "
        "(runs are deterministic: the same records)",
    )


def _restored(
    config: RunConfig, system: str, seed_index: int, state: dict[str, Any], isolated: bool
) -> Agent:
    """The final agent of ``system``'s seed ``seed_index`` rebuilt from its kept ``state`` (an
    isolated agent in its own process when ``isolated``)."""
    agent = start_agent(config, system, unit_seeds(config.seed, seed_index)[0], isolated)
    if not isolated:
        state = in_process_state(state, type(agent))  # that of an isolated run opens here too
    agent.load_state_dict(state["agent"])
    return agent


def _final_state(config: RunConfig, run_dir: RunDir, unit: Unit) -> dict[str, Any]:
    """What the run kept of ``unit``'s final agent (``agents/<system>/seed_<kkk>.npz``)."""
    cls = resolve_system(config.system_type(unit.system))
    return load_state(run_dir.final_agent(unit), system_modules(cls))


def load_final_agent(root: Path, system: str, seed_index: int = 0) -> Agent:
    """The final agent a finished run kept for ``system`` and seed ``seed_index`` (for
    example, to run its skills as options of ``ButtonOptions-v0``).

    :param root: the run directory.
    :param system: a system of the run.
    :param seed_index: which seed.
    """
    run_dir = RunDir(Path(root))
    config = run_dir.load_config()
    unit = Unit(system, seed_index)
    _refuse_pickled(run_dir, unit)
    if not run_dir.final_agent(unit).exists():
        raise UserError(f"{root} keeps no final agent of {system} seed {seed_index}")
    return _restored(config, system, seed_index, _final_state(config, run_dir, unit), False)


def evaluate_final(
    config: RunConfig,
    system: str,
    seed_index: int,
    final_state: dict[str, Any],
    backend: str,
    isolated: bool = False,
) -> tuple[int, Evaluation]:
    """The protocol's evaluation of a final agent (``final_state``: what
    :meth:`~hgrail_bench.harness.protocol.UnitRun.final_agent_state` keeps) in a fresh
    evaluation world of ``backend``: the epoch it was kept at and the result. ``isolated``: the
    state is an isolated agent's, which is rebuilt in its own process."""
    agent = _restored(config, system, seed_index, final_state, isolated)
    try:
        set_torch_rng_state(final_state["torch_rng"])
        task = config.task()
        epoch = int(final_state["epoch"])
        graph = task.schedule.graph_at(epoch)
        if agent.privileged:
            agent.observe_graph(graph)
        # world.perception's options are the config's backend's (the robot's camera)
        options = world_options(config, seed_index)[1] if backend == config.backend else {}
        world = make_eval_world(task, backend, **options)
        if options:  # the draws of a twin's camera model where the run's final evaluation was
            set_world_noise_state(world, final_state.get("eval_world_noise"))
        try:
            result = evaluate(
                agent, world, graph, config, final_state["eval_rng"], task.positions_at(epoch)
            )
        finally:
            world.close()
    finally:
        if isinstance(agent, IsolatedAgent):  # its own process
            agent.close()
    return epoch, result


def seed_result(seed_index: int, epoch: int, result: Evaluation) -> dict[str, Any]:
    """One seed's evaluation of its final agent, as a stored evaluation and a submission's
    transfer block (:mod:`hgrail_bench.leaderboard.transfer`) hold it."""
    return SeedEvaluation(
        seed_index=seed_index,
        epoch=epoch,
        task=result.task.tolist(),
        skill=result.skill.tolist(),
        task_competence=float(result.task.mean()),
        skill_competence=float(result.skill.mean()),
    ).as_json()


def evaluate_unit(config_data: dict[str, Any], unit: Unit, root: str, backend: str) -> Unit:
    """Evaluate one final agent on ``backend`` and store the result (a worker's whole job)."""
    config = parse_config(config_data)
    single_threaded_torch(config, unit.system)
    run_dir = RunDir(Path(root))
    _refuse_pickled(run_dir, unit)
    state = _final_state(config, run_dir, unit)
    epoch, result = evaluate_final(config, unit.system, unit.seed_index, state, backend)
    original = load_json(run_dir.raw(unit))["evals"][-1]
    stored = StoredEvaluation(
        system=unit.system,
        **seed_result(unit.seed_index, epoch, result),
        trained_on=config.backend,
        backend=backend,
        calibration=backend_calibration(backend),
        trained_backend_task_competence=original["task_competence"],
        trained_backend_skill_competence=original["skill_competence"],
    )
    atomic_write_json(run_dir.evaluation(backend, unit), stored.as_json())
    return unit


def evaluate_run(
    root: Path,
    backend: str | None = None,
    systems: list[str] | None = None,
    workers: int = 1,
    show_progress: bool = False,
) -> dict[str, list[dict[str, Any]]]:
    """Evaluate every kept final agent of the run in ``root`` on ``backend`` (default: the
    run's own); returns the stored results by system. Results already stored are kept,
    unless they were made under another calibration of the backend (they are redone).
    ``show_progress``: a line on stderr as each seed's evaluation ends (seeds done, ETA)."""
    run_dir = RunDir(root)
    config = run_dir.load_config()
    backend = backend or config.backend
    units = _units(run_dir, config, systems)
    calibration = backend_calibration(backend)
    pending = [u for u in units if not _current(run_dir.evaluation(backend, u), calibration)]
    data = config.resolved()
    progress = Progress(
        f"evaluate {root} on {backend}",
        len(pending),
        "seeds",
        show_progress,
    )
    if pending and len(pending) < len(units):
        kept = len(units) - len(pending)
        progress.say(f"{kept} of {len(units)} seeds already evaluated on {backend} (kept)")
    if workers <= 1 or len(pending) <= 1:
        for unit in pending:
            evaluate_unit(data, unit, str(root), backend)
            progress.advance(f"{unit.system} seed {unit.seed_index}")
    else:
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            futures = {pool.submit(evaluate_unit, data, u, str(root), backend): u for u in pending}
            for future in as_completed(futures):
                future.result()
                unit = futures[future]
                progress.advance(f"{unit.system} seed {unit.seed_index}")
    results: dict[str, list[dict[str, Any]]] = {}
    for unit in units:
        results.setdefault(unit.system, []).append(load_json(run_dir.evaluation(backend, unit)))
    return results


def _current(path: Path, calibration: str) -> bool:
    """Whether ``path`` holds an evaluation made under ``calibration``."""
    if not path.exists():
        return False
    stored = load_json(path)
    return calibration_of(stored, stored["backend"]) == calibration


def retention_table(results: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """Per system: seeds, task and skill competence on the evaluation backend and on the
    training backend (the run's last evaluation), as :func:`~.metrics.aggregate` across
    seeds, and the share of task competence kept (ratio of the means)."""
    rows = []
    for system, seeds in results.items():
        trained = aggregate([s["trained_backend_task_competence"] for s in seeds])
        task = aggregate([s["task_competence"] for s in seeds])
        rows.append(
            {
                "system": system,
                "seeds": len(seeds),
                "backend": seeds[0]["backend"],
                "trained_on": seeds[0]["trained_on"],
                "task": task,
                "task_trained": trained,
                "task_kept": task["mean"] / trained["mean"] if trained["mean"] else None,
                "skill": aggregate([s["skill_competence"] for s in seeds]),
                "skill_trained": aggregate([s["trained_backend_skill_competence"] for s in seeds]),
            }
        )
    return rows
