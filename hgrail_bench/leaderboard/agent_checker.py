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
  agent and its ``state_dict``;
- *does not read the graph*: no dependency graph, schedule or task is reachable from the
  agent after a run, nor any array equal to a graph's preconditions or ancestors (or their
  transposes, as bools, ints or floats) in the agent, its ``state_dict``, its classes or its
  module, unless it declares ``privileged = ("graph",)``. What this proves and what it
  cannot: ``docs/byo_agent.md``;
- *state_dict round-trips*: its ``state_dict`` fits a state file (``state_io.py``: no pickle)
  and a run resumed from a checkpoint equals an uninterrupted one.
"""

from __future__ import annotations

import json
import pickle
import sys
import tempfile
import traceback
import types
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from ..agents import registry
from ..agents.base import (
    PRIVILEGES,
    Agent,
    interface_problem,
    params_problem,
    perceived,
)
from ..envs.kinematic import KinematicWorld
from ..envs.task import TRIAL_STEPS, TRIALS_PER_EPOCH, ButtonTask, Graph, Schedule
from ..errors import UserError, one_line
from ..harness.config import RunConfig, parse_config
from ..harness.protocol import GoalOutOfRange, UnitRun, action_problem, build_agent
from ..harness.state_io import StateFileError
from ..harness.systems import resolve_system
from .tracks import (
    LEARNT,
    LEARNT_SKILL_BOUND,
    assign,
    deterministic_message,
    first_skill_competence,
    format_perception,
    format_scripted,
    identical_seeds,
    reason,
)

CONTRACTS = (
    "is an agent",
    "Params reject unknown keys",
    "declares what it reads",
    "actions for batches",
    "goals in range",
    "same seed, same records",
    "evaluation changes nothing",
    "picklable",
    "does not read the graph",
    "state_dict round-trips",  # last: a state file refuses what a cheat keeps (a Schedule)
)
NAME = "agent"  # the system's name in the checker's config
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


def _is_tensor(value: Any) -> bool:
    """Whether ``value`` is a torch tensor; without torch loaded none can exist, so that
    checking a NumPy system does not import it."""
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(value, torch.Tensor)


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
    if _is_tensor(a):
        return None if a.shape == b.shape and sys.modules["torch"].equal(a, b) else path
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


def graph_arrays(graphs: Iterable[Graph]) -> list[tuple[str, np.ndarray]]:
    """What no array of a learner may equal: each graph's preconditions and ancestors (its
    transitive closure) and their transposes, as ``(n, n)`` floats (so that bool, int and
    float copies all match). A graph without edges is left out: a zero matrix tells nothing.
    """
    derived: list[tuple[str, np.ndarray]] = []
    for graph in graphs:
        for name, matrix in (
            ("preconditions", graph.preconditions),
            ("ancestors", graph.ancestors()),
        ):
            if matrix.any():
                square = matrix.astype(np.float64)
                derived += [(name, square), (f"{name} transposed", square.T)]
    return derived


def _equal_to_graph(value: Any, derived: list[tuple[str, np.ndarray]]) -> str | None:
    """Which of ``derived`` the array (or tensor, or nested list) ``value`` equals, flat or
    square, or ``None``."""
    if _is_tensor(value):
        value = value.detach().cpu().numpy()
    try:
        array = np.asarray(value)
    except Exception:  # a ragged list, a list of tensors that need grad: not a matrix
        return None
    for name, matrix in derived:
        if array.dtype.kind not in "biuf" or array.size != matrix.size:
            continue
        if np.array_equal(array.reshape(matrix.shape).astype(np.float64), matrix):
            return name
    return None


def _agent_roots(agent: Agent) -> list[tuple[Any, str]]:
    """Where a learner could keep what it read: the agent, its ``state_dict()``, the
    attributes of its classes and the globals of their modules (outside this package)."""
    roots: list[tuple[Any, str]] = [(agent, "agent"), (agent.state_dict(), "agent.state_dict()")]
    for cls in type(agent).__mro__:
        if cls.__module__.startswith(("hgrail_bench.", "builtins", "abc")):
            continue
        roots.append((dict(vars(cls)), cls.__qualname__))
        module = sys.modules.get(cls.__module__)
        if module is not None:
            roots.append((dict(vars(module)), f"module {cls.__module__}"))
    return roots


def find_graph(
    agent: Agent, limit: int = 200_000, graphs: Iterable[Graph] | None = None
) -> str | None:
    """The attribute path by which a dependency graph, schedule or task is reachable from
    ``agent`` (through attributes, containers, bound methods and closures), or ``None``.

    :param graphs: when given, also an array (or tensor, or nested list) equal to anything
        :func:`graph_arrays` derives from them, anywhere in the agent, its ``state_dict()``,
        its classes and their modules' globals.
    """
    forbidden = (Graph, Schedule, ButtonTask)
    atoms = (str, bytes, int, float, complex, bool, type, types.ModuleType, np.generic)
    derived = graph_arrays(graphs) if graphs is not None else []
    sizes = {matrix.size for _, matrix in derived} | {matrix.shape[0] for _, matrix in derived}
    stack: list[tuple[Any, str]] = _agent_roots(agent)[::-1] if derived else [(agent, "agent")]
    seen: set[int] = set()
    while stack and len(seen) < limit:
        obj, path = stack.pop()
        if obj is None or isinstance(obj, atoms) or id(obj) in seen:
            continue
        seen.add(id(obj))
        if isinstance(obj, forbidden):
            return f"{path} (a {type(obj).__name__})"
        is_array = isinstance(obj, np.ndarray) or _is_tensor(obj)
        if derived and (is_array or (isinstance(obj, list | tuple) and len(obj) in sizes)):
            if (name := _equal_to_graph(obj, derived)) is not None:
                return f"{path} (an array equal to the graph's {name})"
        if is_array:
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
    if (problem := params_problem(cls)) is not None:
        raise AgentContractError("Params reject unknown keys", problem)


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
            if (problem := action_problem(actions, batch)) is not None:
                hint = (
                    ": a 'paper'-perception agent gets NaN wrist and offsets (declare "
                    "perception = 'vector' to read them)"
                    if cls.perception == "paper" and "NaN" in problem
                    else ""
                )
                raise AgentContractError("actions for batches", f"{call} {problem}{hint}")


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
        checkpoint = Path(folder) / "unit.npz"
        try:
            UnitRun(config, NAME, 0, checkpoint).run()  # leaves the checkpoint of epoch 2
            resumed = _records(UnitRun(config, NAME, 0, checkpoint).run())
        except StateFileError as error:  # state_dict() holds what a state file cannot keep
            raise AgentContractError("state_dict round-trips", str(error)) from None
    if (where := difference(straight, resumed, "records")) is not None:
        raise AgentContractError(
            "state_dict round-trips",
            f"a run resumed from its epoch-{TINY_PROTOCOL['checkpoint_every']} checkpoint "
            f"differs from an uninterrupted one at {where}: state_dict() must hold the whole "
            "state and load_state_dict() restore it",
        )


@contextmanager
def _guard(contract: str) -> Iterator[None]:
    """Checking ``contract``: an exception of the agent's own (not a :class:`UserError`)
    becomes one line naming the contract, the exception and the line that raised it; one
    raised while copying its state names the state instead (the default ``state_dict``
    deep-copies every attribute)."""
    try:
        yield
    except UserError:
        raise
    except Exception as error:
        frames = traceback.extract_tb(error.__traceback__)
        if any(Path(frame.filename).name == "copy.py" for frame in frames):
            raise AgentContractError(
                "picklable",
                f"its state cannot be copied ({one_line(error)}): state_dict() must hold "
                "plain data, arrays, tensors, generators or objects of the system's classes, "
                "not locks, files or open handles",
            ) from None
        raise AgentContractError(contract, f"the agent raised {one_line(error)}") from None


def check_agent(
    system: str | type[Agent],
    params: Mapping[str, Any] | None = None,
    on_ok: Callable[[str], None] | None = None,
) -> list[str]:
    """Check that ``system`` keeps the protocol's contracts, on a tiny budget.

    :param system: a system name, an import path ``package.module:Class``, or the class.
    :param params: its parameters (as under ``systems.<name>`` in a config); defaults if
        ``None``.
    :param on_ok: called with each contract as soon as it holds (``check-agent`` prints it:
        the checks take a minute, and on a failure the lines before it still show).
    :return: the contracts checked (all of :data:`CONTRACTS`), in order.
    :raises AgentContractError: (a :class:`UserError`) naming the first contract broken.
    """
    passed: list[str] = []

    def ok(contract: str) -> None:
        passed.append(contract)
        if on_ok is not None:
            on_ok(contract)

    spec = _class_spec(system)
    try:
        cls = resolve_system(spec, "type")
    except UserError as error:
        raise AgentContractError("is an agent", str(error)) from None
    if (problem := interface_problem(cls)) is not None:
        raise AgentContractError("is an agent", problem)
    ok("is an agent")
    _check_params(cls)
    ok("Params reject unknown keys")
    _check_declarations(cls)
    ok("declares what it reads")
    config = _config(spec, params or {})
    with _guard("actions for batches"):
        _check_actions(config, cls)
    ok("actions for batches")
    with _guard("goals in range"):
        straight, run = _check_goals(config)
    ok("goals in range")
    with _guard("same seed, same records"):
        _check_same_seed(config, straight)
    ok("same seed, same records")
    with _guard("evaluation changes nothing"):
        _check_evaluation(config)
    ok("evaluation changes nothing")
    _check_pickle(cls, run.agent)
    ok("picklable")
    graphs = [graph for _, graph in config.task().schedule.entries]
    if "graph" not in cls.privileged and (where := find_graph(run.agent, graphs=graphs)):
        raise AgentContractError(
            "does not read the graph",
            f"{where} is reachable from a learner: agents get a TaskView; only a system "
            "with privileged = ('graph',) is told the graph",
        )
    ok("does not read the graph")
    with _guard("state_dict round-trips"):
        _check_resume(config, straight)
    ok("state_dict round-trips")
    assert passed == list(CONTRACTS)  # every contract, in the documented order
    return passed


# -- the track the leaderboard will give it (hgrail_bench/leaderboard/tracks.py) -------------------

#: seeds of the short run that measures the skill competence at the first evaluation
TRACK_SEEDS = 5


def _track_config(spec: str, params: Mapping[str, Any]) -> RunConfig:
    """The first evaluation as the official protocols run it: K = 8 trials of T = 70 steps
    (the protocol's, ``envs/task.py``)."""
    config = _config(spec, params)
    epoch = {"trials_per_epoch": TRIALS_PER_EPOCH, "trial_steps": TRIAL_STEPS}
    protocol = config.protocol.model_copy(update={"epochs": 1, **epoch, "eval_every": 1})
    return config.model_copy(update={"protocol": protocol, "seeds": TRACK_SEEDS})


def track_report(system: str | type[Agent], params: Mapping[str, Any] | None = None) -> list[str]:
    """What decides the agent's leaderboard track, measured on a short run: its declarations,
    its skill competence at the first evaluation (epoch 0, before any training, over
    :data:`TRACK_SEEDS` seeds) and the track they give; then, if two seeds of the tiny run
    have identical records, the one line that says what to do.

    :param system: a system name, an import path ``package.module:Class``, or the class.
    :param params: its parameters; defaults if ``None``.
    :return: the report's lines.
    """
    spec = _class_spec(system)
    cls = resolve_system(spec, "type")
    scripted = bool(cls.scripted_motion)
    privileged = bool(cls.privileged)
    config = _track_config(spec, params or {})
    firsts = []
    for index in range(TRACK_SEEDS):
        run = UnitRun(config, NAME, index)
        run._evaluate(0)
        firsts.append(run.records)
    first = first_skill_competence(firsts)
    track = assign(privileged, scripted, first)
    lines = [
        f"track: declares scripted motion: {format_scripted(scripted)}; perception: "
        f"{format_perception(cls.perception)}; privileged: {', '.join(cls.privileged) or 'no'}",
        f"track: skill competence at the first evaluation (epoch 0, {TRACK_SEEDS} seeds, "
        f"T = {TRIAL_STEPS}): {first:.2f} (learnt skills admit at most {LEARNT_SKILL_BOUND:.2f})",
        f"track: the leaderboard will put it in {track} ({reason(track, scripted, first)})",
    ]
    if track == LEARNT and (":" in spec or spec not in registry.TARGETS):
        # an outside system's learnt skills are the motor-remap audit's to grant (tracks.py)
        lines[-1] += (
            "; as an outside system, once a listed verifier's motor-remap audit passes "
            "(given skills until then: docs/metrics.md, the motor-remap audit)"
        )
    tiny = _config(spec, params or {})
    pair = identical_seeds([_records(UnitRun(tiny, NAME, i).run()) for i in (0, 1)])
    if pair is not None:
        lines.append(f"seeds: {deterministic_message(_class_spec(system), pair)}")
    return lines
