"""The agent checker: does a system keep what the protocol relies on? On a tiny budget (a few
epochs of short trials), as ``gymnasium.utils.env_checker.check_env`` does for environments.

``check_agent("my_pkg.agents:MyAgent")`` (or ``hgrail-bench check-agent TYPE``) returns the
contracts it checked, in order, and raises :class:`AgentContractError` naming the first one
broken. The contracts, each a name in :data:`CONTRACTS`:

- *is an agent*: the type resolves to a concrete subclass of ``Agent``;
- *Params reject unknown keys*: a typo in a config is an error, not a silent default;
- *declares what it reads*: ``privileged`` names only known extras, ``perception`` a mode;
- *actions for batches*: ``act`` returns ``(B, 3)`` finite values in ``[-1, 1]`` for batches
  of worlds, in training and in evaluation (a ``paper``-perception agent that reads the
  wrist or offsets, NaN for it, fails here);
- *goals in range*: ``select_goal`` (in training) and ``next_subgoal`` (in evaluation) return
  a button index in ``0 .. n - 1``;
- *same seed, same records*: two runs with one seed give identical raw records;
- *evaluation changes nothing*: ``state_dict`` is identical before and after an evaluation,
  and training after an evaluation is training without one;
- *picklable*: the class pickles by reference (worker processes import it) and so do the
  agent and its ``state_dict`` (checkpoints);
- *state_dict round-trips*: a run resumed from a checkpoint equals an uninterrupted one;
- *does not read the graph*: no dependency graph, schedule or task is reachable from the
  agent after a run, unless it declares ``privileged = ("graph",)``.
"""

from __future__ import annotations

import json
import pickle
import tempfile
import types
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from pydantic import ValidationError

from .agents.base import PRIVILEGES, Agent, perceived
from .config import RunConfig, parse_config
from .envs.kinematic import KinematicWorld
from .envs.task import ButtonTask, Graph, Schedule
from .errors import UserError
from .protocol import GoalOutOfRange, UnitRun, build_agent
from .systems import resolve_system

CONTRACTS = (
    "is an agent",
    "Params reject unknown keys",
    "declares what it reads",
    "actions for batches",
    "goals in range",
    "same seed, same records",
    "evaluation changes nothing",
    "picklable",
    "state_dict round-trips",
    "does not read the graph",
)
NAME = "agent"  # the system's name in the checker's config
UNKNOWN_KEY = "surely_not_a_parameter"
#: the budget: 3 epochs of 3 trials of 12 steps, evaluated after every epoch.
TINY_PROTOCOL = {
    "epochs": 3,
    "trials_per_epoch": 3,
    "trial_steps": 12,
    "eval_every": 1,
    "checkpoint_every": 2,
}


class AgentContractError(UserError):
    """A broken contract: ``str()`` is one line, ``contract: what happened``.

    :param contract: one of :data:`CONTRACTS`.
    :param message: what the checker saw, and what the protocol needs instead.
    """

    def __init__(self, contract: str, message: str) -> None:
        super().__init__(f"{contract}: {message}")
        self.contract = contract


def _class_spec(system: str | type[Agent]) -> str:
    if isinstance(system, str):
        return system
    return f"{system.__module__}:{system.__qualname__}"


def difference(a: Any, b: Any, path: str = "state") -> str | None:
    """Where two agent states (or records) first differ, or ``None``: dicts, sequences,
    arrays (NaN equal to NaN), tensors, generators and plain objects are compared by value."""
    if type(a) is not type(b):
        return f"{path} ({type(a).__name__} vs {type(b).__name__})"
    if isinstance(a, dict | list | tuple):
        return _container_difference(a, b, path)
    if isinstance(a, np.ndarray):
        nan_equal = a.dtype.kind in "fc"
        same = a.shape == b.shape and np.array_equal(a, b, equal_nan=nan_equal)
        return None if same else path
    if isinstance(a, torch.Tensor):
        return None if a.shape == b.shape and torch.equal(a, b) else path
    if isinstance(a, np.random.Generator):
        return difference(a.bit_generator.state, b.bit_generator.state, f"{path}.state")
    if isinstance(a, float) and np.isnan(a) and np.isnan(b):
        return None
    if hasattr(a, "__dict__") and not isinstance(a, type | types.FunctionType):
        return difference(vars(a), vars(b), path)
    try:
        return None if bool(a == b) else path
    except Exception:  # objects without a usable ==: compare what they pickle to
        return None if pickle.dumps(a) == pickle.dumps(b) else path


def _container_difference(a: Any, b: Any, path: str) -> str | None:
    if isinstance(a, dict):
        if list(a) != list(b):
            return f"{path} (keys)"
        pairs = [(a[k], b[k], f"{path}[{k!r}]") for k in a]
    else:
        if len(a) != len(b):
            return f"{path} (length)"
        pairs = [(x, y, f"{path}[{i}]") for i, (x, y) in enumerate(zip(a, b, strict=True))]
    for x, y, where in pairs:
        if (found := difference(x, y, where)) is not None:
            return found
    return None


def _records(records: dict[str, Any]) -> Any:
    return json.loads(json.dumps(records))  # the form raw records are stored in


def find_graph(agent: Agent, limit: int = 200_000) -> str | None:
    """The attribute path by which a dependency graph, schedule or task is reachable from
    ``agent`` (through attributes, containers, bound methods and closures), or ``None``."""
    forbidden = (Graph, Schedule, ButtonTask)
    atoms = (str, bytes, int, float, complex, bool, type, types.ModuleType, np.ndarray, np.generic)
    stack: list[tuple[Any, str]] = [(agent, "agent")]
    seen: set[int] = set()
    while stack and len(seen) < limit:
        obj, path = stack.pop()
        if obj is None or isinstance(obj, atoms) or id(obj) in seen:
            continue
        seen.add(id(obj))
        if isinstance(obj, forbidden):
            return f"{path} (a {type(obj).__name__})"
        if isinstance(obj, torch.Tensor):
            continue
        if isinstance(obj, Mapping):
            stack.extend((v, f"{path}[{k!r}]") for k, v in obj.items())
        elif isinstance(obj, list | tuple | set | frozenset):
            stack.extend((v, f"{path}[{i}]") for i, v in enumerate(obj))
        elif isinstance(obj, types.MethodType):
            stack.append((obj.__self__, f"{path}.__self__"))
        elif isinstance(obj, types.FunctionType):
            cells = obj.__closure__ or ()
            stack.extend((c.cell_contents, f"{path}.<closure>") for c in cells if c is not None)
        else:
            for key, value in getattr(obj, "__dict__", {}).items():
                stack.append((value, f"{path}.{key}"))
    return None


def _config(spec: str, params: Mapping[str, Any]) -> RunConfig:
    try:
        return parse_config(
            {
                "name": "check-agent",
                "seeds": 1,
                "protocol": TINY_PROTOCOL,
                "systems": {NAME: {"type": spec, **params}},
            }
        )
    except UserError as error:  # bad parameters are the caller's error, not a contract's
        raise UserError(f"params: {str(error).removeprefix(f'systems.{NAME}.')}") from None


def _check_params(cls: type[Agent]) -> None:
    try:
        cls.Params.model_validate({**cls.Params().model_dump(), UNKNOWN_KEY: 1})
    except ValidationError:
        return
    raise AgentContractError(
        "Params reject unknown keys",
        f"{cls.__name__}.Params accepts the unknown key {UNKNOWN_KEY!r}: derive it from "
        "hgrail_bench.agents.base.Params (extra='forbid')",
    )


def _check_declarations(cls: type[Agent]) -> None:
    unknown = [p for p in cls.privileged if p not in PRIVILEGES]
    if not isinstance(cls.privileged, tuple) or unknown:
        raise AgentContractError(
            "declares what it reads",
            f"privileged = {cls.privileged!r}: a tuple of {', '.join(PRIVILEGES)} (or ())",
        )
    if cls.perception not in ("paper", "vector"):
        raise AgentContractError(
            "declares what it reads", f"perception = {cls.perception!r}: 'paper' or 'vector'"
        )


def _check_actions(config: RunConfig, cls: type[Agent]) -> None:
    agent = build_agent(config, NAME, 0)
    task = config.task()
    rng = np.random.default_rng(0)
    for batch in (1, 5):
        world = KinematicWorld(task, batch)
        perception = world.reset()
        for _ in range(3):  # away from home, so that the perceptions differ across the batch
            perception, _ = world.step(rng.uniform(-1, 1, (batch, 3)))
        for explore in (True, False):
            goals = rng.integers(task.n, size=batch)
            seen = perceived(perception, cls.perception)
            actions = np.asarray(agent.act(goals, seen, explore, np.random.default_rng(1)))
            call = f"act(goals of shape ({batch},), explore={explore})"
            if actions.shape != (batch, 3):
                raise AgentContractError(
                    "actions for batches",
                    f"{call} returned shape {actions.shape}, expected ({batch}, 3)",
                )
            if not np.isfinite(actions).all():
                hint = (
                    ": a 'paper'-perception agent gets NaN wrist and offsets (declare "
                    "perception = 'vector' to read them)"
                    if cls.perception == "paper"
                    else ""
                )
                raise AgentContractError("actions for batches", f"{call} returned NaN{hint}")
            if np.abs(actions).max() > 1.0:
                raise AgentContractError(
                    "actions for batches",
                    f"{call} returned {np.abs(actions).max():.3g}, outside [-1, 1]",
                )


def _check_goals(config: RunConfig) -> tuple[dict[str, Any], UnitRun]:
    """A whole tiny run, whose goals the protocol checks; its records and the run."""
    run = UnitRun(config, NAME, 0)
    try:
        return _records(run.run()), run
    except GoalOutOfRange as error:
        raise AgentContractError("goals in range", str(error)) from None


def _check_same_seed(config: RunConfig, one: dict[str, Any]) -> None:
    two = _records(UnitRun(config, NAME, 0).run())
    if (where := difference(one, two, "records")) is not None:
        raise AgentContractError(
            "same seed, same records",
            f"two runs with seed 0 differ at {where}: draw every random number from self.rng "
            "(training) or the rng passed to act (evaluation), never a global generator",
        )


def _check_evaluation(config: RunConfig) -> None:
    run = UnitRun(config, NAME, 0)
    run.train_epoch(0)
    before = run.agent.state_dict()
    run._evaluate(1)
    where = difference(before, run.agent.state_dict())
    if where is not None:
        raise AgentContractError(
            "evaluation changes nothing",
            f"an evaluation changed {where}: learning must be frozen in next_subgoal, act "
            "with explore=False and scalars, and use only the rng they are given",
        )
    run.train_epoch(1)
    plain = UnitRun(config, NAME, 0)
    plain.train_epoch(0)
    plain.train_epoch(1)
    where = difference(_records(plain.records["train"]), _records(run.records["train"]), "train")
    if where is not None:
        raise AgentContractError(
            "evaluation changes nothing",
            f"training after an evaluation differs from training without one at {where} "
            "(state outside state_dict, or a global generator, changed in evaluation)",
        )


def _check_pickle(cls: type[Agent], agent: Agent) -> None:
    try:
        same_class = pickle.loads(pickle.dumps(cls)) is cls
    except Exception as error:
        same_class, why = False, f" ({type(error).__name__})"
    else:
        why = ""
    if not same_class:
        raise AgentContractError(
            "picklable",
            f"{cls.__qualname__} does not pickle by reference{why}: define it at the top "
            "level of an importable module (worker processes import it)",
        )
    for what, obj in (("the agent", agent), ("its state_dict()", agent.state_dict())):
        try:
            pickle.loads(pickle.dumps(obj))
        except Exception as error:
            raise AgentContractError(
                "picklable", f"{what} does not pickle ({type(error).__name__}: {error})"
            ) from None


def _check_resume(config: RunConfig, straight: dict[str, Any]) -> None:
    with tempfile.TemporaryDirectory() as folder:
        checkpoint = Path(folder) / "unit.pkl"
        UnitRun(config, NAME, 0, checkpoint).run()  # leaves the checkpoint of epoch 2
        resumed = _records(UnitRun(config, NAME, 0, checkpoint).run())
    if (where := difference(straight, resumed, "records")) is not None:
        raise AgentContractError(
            "state_dict round-trips",
            f"a run resumed from its epoch-{TINY_PROTOCOL['checkpoint_every']} checkpoint "
            f"differs from an uninterrupted one at {where}: state_dict() must hold the whole "
            "state and load_state_dict() restore it",
        )


def check_agent(system: str | type[Agent], params: Mapping[str, Any] | None = None) -> list[str]:
    """Check that ``system`` keeps the protocol's contracts, on a tiny budget.

    :param system: a system name, an import path ``package.module:Class``, or the class.
    :param params: its parameters (as under ``systems.<name>`` in a config); defaults if
        ``None``.
    :return: the contracts checked (all of :data:`CONTRACTS`), in order.
    :raises AgentContractError: (a :class:`UserError`) naming the first contract broken.
    """
    spec = _class_spec(system)
    try:
        cls = resolve_system(spec, "type")
    except UserError as error:
        raise AgentContractError("is an agent", str(error)) from None
    _check_params(cls)
    _check_declarations(cls)
    config = _config(spec, params or {})
    _check_actions(config, cls)
    straight, run = _check_goals(config)
    _check_same_seed(config, straight)
    _check_evaluation(config)
    _check_pickle(cls, run.agent)
    _check_resume(config, straight)
    if "graph" not in cls.privileged and (where := find_graph(run.agent)) is not None:
        raise AgentContractError(
            "does not read the graph",
            f"{where} is reachable from a learner: agents get a TaskView; only a system "
            "with privileged = ('graph',) is told the graph",
        )
    return list(CONTRACTS)
