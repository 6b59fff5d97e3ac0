"""The common protocol, identical for every system: epochs of K trials of at most T steps,
the reset rules, schedule changes (graphs, button moves), and frozen evaluations on a
separate world."""

from __future__ import annotations

import copy
import operator
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import kernels
from ..agents.base import Agent, TaskView, perceived
from ..agents.curriculum import edge_scores, implied_ancestors
from ..envs.backends import backend as backend_spec
from ..envs.gym_env import make_world
from ..envs.remap import Remap
from ..envs.task import ButtonTask, Graph
from ..envs.world import World
from ..errors import UserError
from ..records import EvalRecord, empty_record
from .config import RunConfig
from .isolation import IsolatedAgent, in_process_state
from .state_io import load_state, save_state, system_modules
from .systems import make_agent, resolve_system

if TYPE_CHECKING:
    from .isolated_batch import SandboxBatch

EpochCallback = Callable[[int], None]


def _load_compiled_trial() -> ModuleType:
    from . import compiled_trial as module  # late: imports numba

    return module


#: ``compiled_trial.py`` (a training trial as one compiled loop) on the compiled path
_compiled_trial = kernels.loader(_load_compiled_trial)


class UnitStopped(Exception):
    """A run asked to stop: its state is checkpointed after ``epochs_done`` epochs."""

    def __init__(self, epochs_done: int) -> None:
        super().__init__(epochs_done)
        self.epochs_done = epochs_done


class GoalOutOfRange(UserError):
    """A system chose a goal that is not one of the task's buttons."""


def checked_goal(goal: Any, n_goals: int, system: str, method: str) -> Any:
    """``goal`` unchanged if it is a button index in ``0 .. n_goals - 1``; otherwise a one-line
    :class:`GoalOutOfRange` naming the system and the value (not an IndexError deep in a step).
    """
    try:
        index = operator.index(goal)
    except TypeError:
        index = None
    if index is None or isinstance(goal, bool) or not 0 <= index < n_goals:
        raise GoalOutOfRange(
            f"system {system!r}: {method} returned {goal!r}, not a goal index in "
            f"0..{n_goals - 1} (one per button)"
        )
    return goal


class BadActions(UserError):
    """A system's ``act`` returned what the world cannot step: the wrong shape, NaN or
    infinite values, or values outside ``[-1, 1]``."""


def action_problem(actions: Any, batch: int, rows: np.ndarray | None = None) -> str | None:
    """What is wrong with ``act``'s answer for a batch of ``batch`` worlds, or ``None``: it must
    be ``(batch, 3)``, finite and in ``[-1, 1]`` (``rows``: the worlds whose actions are used;
    an idle world's are discarded). Shared by the protocol and ``check-agent``."""
    array = np.asarray(actions)
    if array.shape != (batch, 3):
        return f"returned shape {array.shape}, expected ({batch}, 3)"
    used = array if rows is None else array[rows]
    if used.dtype.kind not in "biuf":
        return f"returned values of dtype {used.dtype}, not numbers"
    if not np.isfinite(used).all():
        return "returned NaN or infinite values"
    if used.size and np.abs(used).max() > 1.0:
        return f"returned {np.abs(used).max():.3g}, outside [-1, 1]"
    return None


def checked_actions(actions: Any, batch: int, system: str, rows: np.ndarray | None = None) -> Any:
    """``actions`` unchanged if :func:`action_problem` finds nothing; otherwise a one-line
    :class:`BadActions` naming the system (not a reshape error deep in a world's step)."""
    if (problem := action_problem(actions, batch, rows)) is not None:
        raise BadActions(f"system {system!r}: act {problem}")
    return actions


def unit_seeds(base_seed: int, seed_index: int) -> tuple[int, int]:
    """(training seed, evaluation seed) of run ``seed_index``. Every system gets the same
    pair for the same index (common random numbers), whatever the worker it lands on."""
    agent_seq, eval_seq = np.random.SeedSequence([base_seed, seed_index]).spawn(2)
    return int(agent_seq.generate_state(1)[0]), int(eval_seq.generate_state(1)[0])


def world_seeds(base_seed: int, seed_index: int) -> tuple[int, int]:
    """(training world's seed, evaluation world's seed) of run ``seed_index``: the draws of a
    world that perceives with noise (``world.perception: camera_model``). The third and
    fourth children of the sequence :func:`unit_seeds` spawns two of, so those stay."""
    *_, train_seq, eval_seq = np.random.SeedSequence([base_seed, seed_index]).spawn(4)
    return int(train_seq.generate_state(1)[0]), int(eval_seq.generate_state(1)[0])


def world_options(config: RunConfig, seed_index: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """The backend options of the training world and of the evaluation world of run
    ``seed_index``: ``world.perception``'s, and the seeds of a world that draws."""
    options = config.world_options()
    if config.world.perception != "camera_model":
        return options, options
    train_seed, eval_seed = world_seeds(config.seed, seed_index)
    return {**options, "seed": train_seed}, {**options, "seed": eval_seed}


def world_noise_state(world: World) -> Any:
    """What the perceptions of ``world`` (one that perceives with noise: ``camera_model``)
    depend on beside its geometry, or ``None``."""
    state = getattr(world, "noise_state", None)
    return None if state is None else state()


def set_world_noise_state(world: World, state: Any) -> None:
    """Put back what :func:`world_noise_state` gave (``None``: nothing)."""
    if state is not None:
        world.set_noise_state(state)  # type: ignore[attr-defined]


def build_agent(config: RunConfig, system: str, seed: int) -> Agent:
    """System ``system`` of ``config``, told only its :class:`TaskView` of the task."""
    cls = resolve_system(config.system_type(system), f"systems.{system}.type")
    return make_agent(
        cls, config.system_params(system), TaskView.of(config.task(), cls.perception), seed
    )


def start_agent(
    config: RunConfig, system: str, seed: int, isolated: bool, batch: SandboxBatch | None = None
) -> Agent:
    """:func:`build_agent`, or, when ``isolated``, the same agent in its own process
    (:class:`~hgrail_bench.harness.isolation.IsolatedAgent`), or in ``batch``'s when given
    (:class:`~hgrail_bench.harness.isolated_batch.SandboxBatch`, built for ``seed``)."""
    if batch is not None:
        return batch.agent(seed)
    return IsolatedAgent(config, system, seed) if isolated else build_agent(config, system, seed)


def curriculum_scalars(agent: Agent, graph: Graph) -> dict[str, float]:
    """``curriculum_precision`` and ``curriculum_recall`` of the curriculum that a system
    which stores one (:attr:`Agent.stores_curriculum`) implies through its greedy
    ``next_subgoal``, scored here against ``graph``, which the agent never sees."""
    if not agent.stores_curriculum:
        return {}
    implied = implied_ancestors(agent.next_subgoal, agent.n)
    precision, recall = edge_scores(implied, graph.ancestors())
    return {"curriculum_precision": precision, "curriculum_recall": recall}


def _torch() -> ModuleType:
    import torch  # late: only a system that uses torch pays for its import (seconds)

    return torch


def torch_rng_state(agent: Agent) -> Any:
    """torch's generator state if ``agent`` uses torch (:attr:`Agent.uses_torch`), else
    ``None`` (and torch is not imported)."""
    return _torch().get_rng_state() if agent.uses_torch else None


def set_torch_rng_state(state: Any) -> None:
    """Restore what :func:`torch_rng_state` returned (``None``: nothing to restore)."""
    if state is not None:
        _torch().set_rng_state(state)


def single_threaded_torch(config: RunConfig, system: str) -> None:
    """One torch thread in this process when ``system`` uses torch (seeds are the
    parallelism; it also keeps numbers reproducible); torch is not imported otherwise."""
    cls = resolve_system(config.system_type(system), f"systems.{system}.type")
    if cls.uses_torch:
        _torch().set_num_threads(1)


@dataclass
class Evaluation:
    """One frozen evaluation: per-goal task and skill competence (0/1 each), and, per goal,
    what its task-competence trials did: the goal executed in each trial (``subgoals``) and
    the buttons in the order they first lit (``lit_order``), for the executed-curriculum
    readout (``agents/curriculum.py``)."""

    task: np.ndarray
    skill: np.ndarray
    subgoals: list[list[int]]
    lit_order: list[list[int]]


@dataclass
class _ChainTrace:
    """What a batch of task-competence trials did, world by world (see :class:`Evaluation`)."""

    subgoals: list[list[int]]
    lit_order: list[list[int]]


def _run_trials(
    world: World,
    agent: Agent,
    targets: np.ndarray,
    initial_lit: np.ndarray,
    trials: int,
    steps: int,
    chain: bool,
    rng: np.random.Generator,
    trace: _ChainTrace | None = None,
) -> np.ndarray:
    """Pursue ``targets`` (one per world of the batch) with learning frozen.

    Each world gets ``trials`` trials of at most ``steps`` steps; a trial ends when the goal
    it executes is achieved. With ``chain`` the agent picks each trial's goal through
    ``next_subgoal`` (its own sequencing); otherwise the target's skill alone runs.
    Returns the ``(B,)`` bool success: target achieved within the budget. ``trace``, when
    given, receives each world's executed goals and the order in which buttons lit.
    """
    batch = len(targets)
    rows = np.arange(batch)
    perception = world.reset(initial_lit)
    achieved = np.zeros(batch, dtype=bool)
    done = np.zeros(batch, dtype=bool)
    trial = np.zeros(batch, dtype=int)
    clock = np.zeros(batch, dtype=int)
    goals = targets.copy()

    def choose(which: np.ndarray, lit: np.ndarray) -> None:
        for b in which:
            if chain:
                subgoal = agent.next_subgoal(int(targets[b]), lit[b])
                n_goals = lit.shape[1]
                goals[b] = checked_goal(subgoal, n_goals, type(agent).__name__, "next_subgoal")
            if trace is not None:
                trace.subgoals[b].append(int(goals[b]))

    choose(rows, perception.lit)
    if (fused := _compiled_trial()) is not None and fused.evaluates(agent, world):
        lit_order = None if trace is None else trace.lit_order  # the same steps, compiled
        return fused.evaluation_trials(
            agent, world, goals, targets, (steps, trials), rng, choose, lit_order
        )
    while not done.all():
        seen = perceived(perception, agent.perception)
        # finished worlds' actions are discarded: a system may skip them (same draws)
        acted = agent.act_skipping_idle(goals, seen, False, rng, done)
        checked_actions(acted, batch, type(agent).__name__, ~done)
        actions = np.array(acted, dtype=np.float64)
        actions[done] = 0.0  # finished worlds wait: no motion, so no press
        lit_before = perception.lit.copy()
        perception, activated = world.step(actions)
        if trace is not None:
            newly_lit = perception.lit & ~lit_before & ~done[:, None]
            for b, button in np.argwhere(newly_lit):
                trace.lit_order[b].append(int(button))
        achieved |= activated[rows, targets] & ~done
        clock += 1
        ended = ~done & (activated[rows, goals] | (clock >= steps))
        trial[ended] += 1
        clock[ended] = 0
        done |= achieved | (trial >= trials)
        choose(np.flatnonzero(ended & ~done), perception.lit)
    return achieved


def evaluate(
    agent: Agent,
    world: World,
    graph: Graph,
    config: RunConfig,
    rng: np.random.Generator,
    positions: np.ndarray | None = None,
) -> Evaluation:
    """Task competence (asked for g from a reset world, one epoch's budget, the agent's own
    sequencing) and skill competence (g's preconditions lit, g's skill alone, T steps), in
    the world of ``graph`` and the ``(n, 3)`` cap ``positions`` (default: where the world
    has them)."""
    protocol = config.protocol
    n = world.task.n
    context = graph.ancestors() if protocol.skill_context == "ancestors" else graph.preconditions
    world.set_graph(graph)
    if positions is not None:
        world.set_positions(positions)
    task = np.zeros(n)
    skill = np.zeros(n)
    subgoals: list[list[int]] = []
    lit_order: list[list[int]] = []
    for start in range(0, n, world.batch_size):
        goals = np.arange(start, min(n, start + world.batch_size))
        pad = world.batch_size - len(goals)
        targets = np.concatenate([goals, np.full(pad, goals[-1])])
        nothing_lit = np.zeros((world.batch_size, n), dtype=bool)
        trace = _ChainTrace([[] for _ in targets], [[] for _ in targets])
        reached = _run_trials(
            world,
            agent,
            targets,
            nothing_lit,
            protocol.trials_per_epoch,
            protocol.trial_steps,
            True,
            rng,
            trace,
        )
        task[goals] = reached[: len(goals)]
        subgoals += trace.subgoals[: len(goals)]
        lit_order += trace.lit_order[: len(goals)]
        skilled = _run_trials(
            world, agent, targets, context[targets], 1, protocol.trial_steps, False, rng
        )
        skill[goals] = skilled[: len(goals)]
    return Evaluation(task, skill, subgoals, lit_order)


def make_eval_world(task: ButtonTask, backend: str, **options: Any) -> World:
    """The separate evaluation world: every goal at once on the kinematic backend, one world
    on the robot."""
    return make_world(task, backend, task.n if backend_spec(backend).batched else 1, **options)


def _empty_records(config: RunConfig, system: str, seed_index: int) -> dict[str, Any]:
    # a dict (the models' JSON form): the unit appends to it epoch by epoch, and a
    # checkpoint pickles it as plain data
    buttons = list(config.world.buttons)
    return empty_record(system, config.system_type(system), seed_index, buttons).as_json()


def _eval_record(epoch: int, result: Evaluation, scalars: dict[str, float]) -> dict[str, Any]:
    return EvalRecord(
        epoch=epoch,
        task=result.task.tolist(),
        skill=result.skill.tolist(),
        task_competence=float(result.task.mean()),
        skill_competence=float(result.skill.mean()),
        scalars={k: float(v) for k, v in sorted(scalars.items())},
        task_subgoals=result.subgoals,
        task_lit_order=result.lit_order,
    ).as_json()


_NOTHING_ELAPSED = {"wall_s": 0.0, "train_steps": 0, "eval_steps": 0, "sessions": 0}


class UnitRun:
    """One system on one seed, from epoch 0 (or a checkpoint) to the end.

    :param config: the validated run config.
    :param system: a name under ``config.systems``.
    :param seed_index: which repetition.
    :param checkpoint: where to keep the state of an unfinished run, or ``None``.
    :param world_kwargs: backend options of the training world (e.g. rendering).
    :param isolated: run the agent in its own process, where only what its
        :class:`TaskView` allows crosses (``isolation.py``); the records are the same.
    :param batch: with ``isolated``, the sandbox that hosts this seed's agent beside other
        seeds' (``isolated_batch.py``), their calls batched; the records are the same.
    :param action_remap: the motor-remap audit's hidden remap of the action axes
        (``envs/remap.py``), applied by the training and the evaluation world alike; the
        agent, the config and the records never hold it. ``None``: actions as given. An
        internal option of the verifier (``leaderboard/audit.py``), not a config key.
    """

    #: called with the training world after every training step (recording a video)
    on_step: Callable[[World], None] | None = None
    #: called with the records after the first evaluation and after every epoch (its
    #: evaluation included), before its checkpoint: the live TensorBoard events
    on_records: Callable[[dict[str, Any]], None] | None = None

    def __init__(
        self,
        config: RunConfig,
        system: str,
        seed_index: int,
        checkpoint: Path | None = None,
        world_kwargs: dict[str, Any] | None = None,
        isolated: bool = False,
        batch: SandboxBatch | None = None,
        action_remap: Remap | None = None,
    ) -> None:
        self.config = config
        self.system = system
        self.seed_index = seed_index
        self.checkpoint = checkpoint
        self.task: ButtonTask = config.task()
        agent_seed, eval_seed = unit_seeds(config.seed, seed_index)
        if checkpoint is not None and checkpoint.exists():
            self.agent = start_agent(config, system, agent_seed, isolated, batch)
            state = load_state(checkpoint, self.state_modules)
            if not isolated:  # a checkpoint of an isolated run opens here too
                state = in_process_state(state, type(self.agent))
            self.agent.load_state_dict(state["agent"])
            self.eval_rng: np.random.Generator = state["eval_rng"]
            self.records: dict[str, Any] = state["records"]
            set_torch_rng_state(state["torch_rng"])
            # wall time and steps of the sessions before this one (absent in older checkpoints)
            self.earlier: dict[str, float] = dict(state.get("elapsed", _NOTHING_ELAPSED))
            worlds_noise = state.get("world_noise")  # the worlds' draws (camera_model)
        else:
            worlds_noise = None
            self.agent = start_agent(config, system, agent_seed, isolated, batch)
            self.eval_rng = np.random.default_rng(eval_seed)
            self.records = _empty_records(config, system, seed_index)
            self.earlier = dict(_NOTHING_ELAPSED)
        train_options, eval_options = world_options(config, seed_index)  # world.perception's
        self.world = make_world(
            self.task, config.backend, 1, **train_options, **(world_kwargs or {})
        )
        self.eval_world = make_eval_world(self.task, config.backend, **eval_options)
        if worlds_noise is not None:
            set_world_noise_state(self.world, worlds_noise["train"])
            set_world_noise_state(self.eval_world, worlds_noise["eval"])
        # set on the worlds, which only this side holds (an isolated agent is another process)
        self.world.action_remap = self.eval_world.action_remap = action_remap
        self.resumed_from = int(self.records["epochs_done"])
        #: the agent and the evaluation stream just before the last evaluation (set at the
        #: end of training): what ``hgrail-bench evaluate`` re-evaluates on any backend
        self.final_state: dict[str, Any] | None = None
        self._session_start = time.perf_counter()
        #: what the run is doing, for a failure's message (``training epoch 3``)
        self.at = f"training epoch {self.resumed_from}"

    def elapsed(self) -> dict[str, float]:
        """Wall time and control steps of this seed so far, over every session it ran in."""
        return {
            "wall_s": self.earlier["wall_s"] + time.perf_counter() - self._session_start,
            "train_steps": self.earlier["train_steps"] + self.world.steps_taken,
            "eval_steps": self.earlier["eval_steps"] + self.eval_world.steps_taken,
            "sessions": self.earlier["sessions"] + 1,
        }

    @property
    def state_modules(self) -> frozenset[str]:
        """The modules whose classes this run's state files (checkpoint, final agent) may
        hold, beside the package's agents (``state_io.py``)."""
        return system_modules(type(self.agent))

    def _save_checkpoint(self) -> None:
        if self.checkpoint is None:
            return
        state = {
            "agent": self.agent.state_dict(),
            "eval_rng": self.eval_rng,
            "records": self.records,
            "torch_rng": torch_rng_state(self.agent),
            "elapsed": self.elapsed(),
        }
        if (train := world_noise_state(self.world)) is not None:
            state["world_noise"] = {"train": train, "eval": world_noise_state(self.eval_world)}
        save_state(self.checkpoint, state, self.state_modules)

    def final_agent_state(self) -> dict[str, Any]:
        """What a later evaluation needs to redo this one exactly: the agent's state, the
        evaluation stream and torch's generator, copied."""
        return copy.deepcopy(
            {
                "agent": self.agent.state_dict(),
                "eval_rng": self.eval_rng,
                "torch_rng": torch_rng_state(self.agent),
                "epoch": self.records["epochs_done"],
            }
            | (
                {}
                if (drawn := world_noise_state(self.eval_world)) is None
                else {"eval_world_noise": drawn}
            )
        )

    def _evaluate(self, epoch: int) -> None:
        graph = self.task.schedule.graph_at(epoch)
        if "graph" in self.agent.privileged:
            self.agent.observe_graph(graph)
        positions = self.task.positions_at(epoch)
        result = evaluate(self.agent, self.eval_world, graph, self.config, self.eval_rng, positions)
        scalars = {**self.agent.scalars(), **curriculum_scalars(self.agent, graph)}
        self.records["evals"].append(_eval_record(epoch, result, scalars))

    def train_epoch(self, epoch: int) -> None:
        """One training epoch: reset, K trials, each until its goal lights or T steps."""
        protocol = self.config.protocol
        agent, world = self.agent, self.world
        graph = world.enter_epoch(epoch)  # the graph and the button positions of this epoch
        if "graph" in agent.privileged:
            agent.observe_graph(graph)
        perception = world.reset()
        agent.begin_epoch(epoch)
        goals, targets, successes, steps = [], [], [], []
        for _ in range(protocol.trials_per_epoch):
            lit_before = perception.lit[0].copy()
            goal = checked_goal(
                agent.select_goal(lit_before), self.task.n, self.system, "select_goal"
            )
            goal_batch = np.array([goal])
            success, t = False, 0
            fused = _compiled_trial() if self.on_step is None else None
            if fused is not None and fused.runs(agent, world, goal):  # the same steps, one call
                t, success = fused.trial(agent, world, goal, protocol.trial_steps)
                perception = world.perceive()
            while t < protocol.trial_steps and not success:
                seen = perceived(perception, agent.perception)
                action = checked_actions(
                    agent.act(goal_batch, seen, True, agent.rng), 1, self.system
                )[0]
                next_perception, activated = world.step(action[None])
                seen_next = perceived(next_perception, agent.perception)
                agent.observe(goal, seen, action, seen_next, activated[0])
                perception = next_perception
                if self.on_step is not None:
                    self.on_step(world)
                success = bool(activated[0, goal])
                t += 1
            agent.end_trial(goal, success, lit_before, perception.lit[0].copy())
            target = agent.current_target()
            goals.append(goal)
            targets.append(goal if target is None else target)
            successes.append(success)
            steps.append(t)
        agent.end_epoch(epoch)
        train = self.records["train"]
        for key, values in (("goal", goals), ("target", targets), ("success", successes)):
            train[key].append([int(v) for v in values])
        train["steps"].append(steps)
        self.records["epochs_done"] = epoch + 1

    def run(
        self, on_epoch: EpochCallback | None = None, should_stop: Callable[[], bool] | None = None
    ) -> dict[str, Any]:
        """Train and evaluate to the end; returns the raw records.

        :param on_epoch: called with the number of epochs done after each epoch.
        :param should_stop: asked after each epoch; when true, the state is checkpointed and
            :class:`UnitStopped` raised (a rerun continues from there, as after a checkpoint).
        """
        protocol = self.config.protocol
        self._session_start = time.perf_counter()
        start = self.records["epochs_done"]
        if start == 0 and not self.records["evals"]:
            self.at = "the evaluation at epoch 0"
            self._evaluate(0)
            self._records_changed()
        for epoch in range(start, protocol.epochs):
            self.at = f"training epoch {epoch}"
            self.train_epoch(epoch)
            done = epoch + 1
            if done == protocol.epochs:
                self.final_state = self.final_agent_state()
            if done % protocol.eval_every == 0 or done == protocol.epochs:
                self.at = f"the evaluation at epoch {done}"
                self._evaluate(done)
            self._records_changed()
            self.at = f"the checkpoint after epoch {done}"
            if done % protocol.checkpoint_every == 0 and done < protocol.epochs:
                self._save_checkpoint()
            if on_epoch is not None:
                on_epoch(done)
            if should_stop is not None and done < protocol.epochs and should_stop():
                self._save_checkpoint()
                self.close()
                raise UnitStopped(done)
        self.close()
        return self.records

    def _records_changed(self) -> None:
        if self.on_records is not None:
            self.on_records(self.records)

    def close(self) -> None:
        self.world.close()
        self.eval_world.close()
        if isinstance(self.agent, IsolatedAgent):
            self.agent.close()
