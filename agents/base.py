"""The agent interface: what every system implements to run under the common protocol."""

from __future__ import annotations

import copy
import inspect
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar, Literal, get_args

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    SerializerFunctionWrapHandler,
    ValidationError,
    model_serializer,
)

from ..envs.task import ButtonTask, Graph
from ..envs.world import ObsMode, Perception

#: what a privileged system may be told beyond a learner's view (``Agent.privileged``).
Privilege = Literal["graph"]
PRIVILEGES: tuple[str, ...] = get_args(Privilege)


@dataclass(frozen=True)
class TaskView:
    """What an agent is told about the task: never the dependency graphs or the schedule.

    :param names: button names, in perception order.
    :param step_size: metres per unit of action, per axis.
    :param press_radius: the kinematic twin's press distance (how close "on a cap" is).
    :param perception: what each :class:`Perception` holds for this agent: ``paper`` is
        the paper's ``(d, s)`` (distances and lit state; ``wrist`` and ``offsets`` are NaN),
        ``vector`` adds the wrist position and the 3-D offsets to each button.
    """

    names: tuple[str, ...]
    step_size: float
    press_radius: float
    perception: ObsMode

    @property
    def n(self) -> int:
        return len(self.names)

    @classmethod
    def of(cls, task: ButtonTask, perception: ObsMode) -> TaskView:
        return cls(task.names, task.step_size, task.press_radius, perception)


#: NaN arrays by shape, read-only and shared: the fields a ``paper`` agent must not read
#: (one array per shape, not two new ones a step)
_HIDDEN: dict[tuple[int, ...], np.ndarray] = {}


def _hidden(like: np.ndarray) -> np.ndarray:
    if (nan := _HIDDEN.get(like.shape)) is None:
        nan = np.full(like.shape, np.nan)
        nan.flags.writeable = False
        _HIDDEN[like.shape] = nan
    return nan


def perceived(perception: Perception, mode: ObsMode) -> Perception:
    """``perception`` as an agent of perception ``mode`` gets it: in ``paper`` mode only the
    distances and the lit state, the rest NaN (so that reading it cannot go unnoticed; the
    NaN arrays are read-only, so that writing to them cannot either)."""
    if mode == "vector":
        return perception
    return Perception(
        _hidden(perception.wrist), _hidden(perception.offsets), perception.distances, perception.lit
    )


def vector_observation(perception: Perception, length_scale: float, sees_lit: bool) -> np.ndarray:
    """The learnt skills' policy input without the goal (SB3's and TorchRL's alike),
    ``(B, 5n)`` float32: distances, the lit vector (``sees_lit``; else ``(B, 4n)``) and the
    3-D offsets, lengths in ``length_scale`` units."""
    parts = [perception.distances / length_scale]
    if sees_lit:
        parts.append(perception.lit)
    parts.append(perception.offsets.reshape(len(perception.distances), -1) / length_scale)
    return np.concatenate(parts, axis=1, dtype=np.float32)


def with_goal_onehot(observation: np.ndarray, goals: np.ndarray, n: int) -> np.ndarray:
    """``observation`` ``(B, k)`` followed by the one-hot of ``goals`` among ``n``."""
    onehot = np.eye(n, dtype=np.float32)[np.asarray(goals, dtype=int)]
    return np.concatenate([observation, onehot], axis=1)


#: a field's ``json_schema_extra`` that leaves it out of the resolved parameters while it
#: holds its default: a field added after runs were recorded (an ablation switch) then
#: changes no recorded config nor its hash, and a config that sets it shows it.
LEFT_OUT_AT_DEFAULT: dict[str, Any] = {"left_out_at_default": True}
#: the largest value of a parameter that a step's or a trial's cost grows with (a width, a
#: batch, gradient steps, candidates, a window): 10x and more above every default and
#: committed config (at most 1,000 there), so that a config cannot make one trial cost without
#: bound; a re-run's wall-clock budget bounds the rest (``hgrail_bench/leaderboard/budget.py``)
MAX_SIZE = 10_000


class Params(BaseModel):
    """Base of every system's parameters (strict: unknown keys are config errors)."""

    model_config = ConfigDict(extra="forbid")

    @model_serializer(mode="wrap")
    def _leave_out_defaults(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        data: dict[str, Any] = handler(self)
        for name, info in type(self).model_fields.items():
            marked = info.json_schema_extra == LEFT_OUT_AT_DEFAULT
            if marked and name in data and data[name] == info.default:
                del data[name]
        return data


#: :class:`Params` by a name that the class attribute ``Agent.Params`` does not shadow (mypy).
_BaseParams = Params


class Agent(ABC):
    """A system: it picks which goal to practise each trial and drives the wrist.

    The protocol owns the loop (see ``hgrail_bench/harness/protocol.py``). In training it calls, per
    epoch, ``begin_epoch``; per trial ``select_goal`` then, per step, ``act`` and ``observe``,
    then ``end_trial``; and ``end_epoch``. In evaluation learning is frozen: it calls only
    ``next_subgoal`` (how the system pursues a target on demand) and ``act`` with
    ``explore=False`` and the evaluation's own random generator, so that evaluating never
    changes the course of training.

    The agent is built from a :class:`TaskView` (names, step size, what its perception
    holds), never from the task itself: a learner cannot reach the dependency graph.
    ``hgrail_bench.leaderboard.agent_checker.check_agent`` verifies this contract on a tiny budget.

    :param task: what the agent is told of the task (never the dependency graph).
    :param params: the system's validated :attr:`Params`.
    :param seed: seeds every random number the agent draws in training.
    """

    Params: ClassVar[type[Params]] = Params
    #: what extra a privileged system reads (the oracle: ``("graph",)``, told the graph in
    #: force through :meth:`observe_graph`); learners read nothing beyond their view.
    privileged: ClassVar[tuple[Privilege, ...]] = ()
    #: what its perceptions hold: ``vector`` (everything) or the paper's ``(d, s)``.
    perception: ClassVar[ObsMode] = "vector"
    #: whether its motion is scripted (e.g. :func:`reach`) rather than learnt: such a system
    #: solves goal discovery and practice allocation only, and the leaderboard puts it in the
    #: *given skills* track (``hgrail_bench/leaderboard/tracks.py``; measured as well as declared).
    scripted_motion: ClassVar[bool] = False
    #: whether it draws from torch's generator (networks): the protocol seeds torch, and
    #: checkpoints its state, only for such systems, so that a NumPy system never imports
    #: torch. True unless a system says otherwise, which keeps any system's numbers.
    uses_torch: ClassVar[bool] = True
    #: whether :meth:`next_subgoal` holds a stored curriculum (H-GRAIL's sub-goal policy):
    #: the protocol then scores the curriculum it implies against the graph in force and
    #: logs ``curriculum_precision`` and ``curriculum_recall`` (the agent never sees the graph).
    stores_curriculum: ClassVar[bool] = False
    #: whether its seeds may train as a batch: the runner then runs the seeds of one worker
    #: as threads of one process whose gradient steps are batched (``agents/seed_batch.py``);
    #: a seed's numbers are the same alone and in a batch.
    trains_seeds_together: ClassVar[bool] = False

    def __init__(self, task: TaskView, params: _BaseParams, seed: int) -> None:
        self.task = task
        self.params = params
        self.n = task.n
        self.rng = np.random.default_rng(seed)

    def observe_graph(self, graph: Graph) -> None:
        """Told the graph in force at each epoch, only when :attr:`privileged` holds
        ``"graph"``."""

    def begin_epoch(self, epoch: int) -> None:
        """An epoch starts: the world was reset (arm home, every button off)."""

    @abstractmethod
    def select_goal(self, lit: np.ndarray) -> int:
        """The goal whose skill runs this training trial, given the ``(n,)`` lit state."""

    @abstractmethod
    def act(
        self,
        goals: np.ndarray,
        perception: Perception,
        explore: bool,
        rng: np.random.Generator,
    ) -> np.ndarray:
        """Actions ``(B, 3)`` in ``[-1, 1]`` of the skills ``goals`` (``(B,)`` int)."""

    def act_skipping_idle(
        self,
        goals: np.ndarray,
        perception: Perception,
        explore: bool,
        rng: np.random.Generator,
        idle: np.ndarray,
    ) -> np.ndarray:
        """:meth:`act` where the protocol discards the actions of the ``idle`` worlds
        (``(B,)`` bool: evaluation worlds whose trials are over). A system may skip computing
        them, provided it draws the same random numbers as :meth:`act` would, so that its
        records do not depend on which worlds were idle. By default, :meth:`act`."""
        return self.act(goals, perception, explore, rng)

    def observe(
        self,
        goal: int,
        perception: Perception,
        action: np.ndarray,
        next_perception: Perception,
        activated: np.ndarray,
    ) -> None:
        """One training transition of goal ``goal``'s skill (batch of one world)."""

    def end_trial(self, goal: int, success: bool, lit_before: np.ndarray, lit: np.ndarray) -> None:
        """A training trial ended; ``success`` when ``goal`` was achieved."""

    def end_epoch(self, epoch: int) -> None:
        """A training epoch ended."""

    def next_subgoal(self, target: int, lit: np.ndarray) -> int:
        """Asked for ``target`` on demand, the goal to execute next. Systems without stored
        curricula can only run the target's own skill."""
        return target

    def current_target(self) -> int | None:
        """The target the system is pursuing when it differs from the executed goal."""
        return None

    def scalars(self) -> dict[str, float]:
        """Numbers to log at each evaluation (values, motivations, losses...). No graph is
        given: the protocol scores a stored curriculum itself (:attr:`stores_curriculum`)."""
        return {}

    def state_dict(self) -> dict[str, Any]:
        """The agent's whole state (tables, networks, optimisers, buffers, generators)."""
        return copy.deepcopy({k: v for k, v in vars(self).items() if k not in ("task", "params")})

    def load_state_dict(self, state: dict[str, Any]) -> None:
        vars(self).update(copy.deepcopy(state))


def interface_problem(cls: type[Agent]) -> str | None:
    """Why ``cls`` does not fit the current interface, or ``None``: today, a ``scalars``
    that still wants the graph (the signature before the graph stopped reaching learners)."""
    try:
        inspect.signature(cls.scalars).bind(None)  # self only
    except TypeError:
        return (
            f"{cls.__qualname__}.scalars takes a graph: scalars(self) takes none now, since "
            "no learner is handed the graph (declare stores_curriculum = True and the "
            "protocol scores the curriculum of next_subgoal itself)"
        )
    except ValueError:  # no signature to read (a builtin): nothing to say
        return None
    try:
        # the protocol builds every agent as cls(task, params, seed) (harness/systems.py)
        inspect.signature(cls).bind(None, None, 0)
    except TypeError:
        return (
            f"{cls.__qualname__}.__init__ takes {inspect.signature(cls)}: the protocol calls "
            "it as (task, params, seed)"
        )
    except ValueError:
        return None
    return None


#: a key no system's ``Params`` has: :func:`params_problem` offers it
UNKNOWN_KEY = "surely_not_a_parameter"


def params_problem(cls: type[Agent]) -> str | None:
    """Why ``cls.Params`` is not strict enough, or ``None``: a ``Params`` that accepts an
    unknown key drops a mistyped one silently (a plain pydantic model does). Checked by the
    config (``run``) and by ``check-agent``."""
    try:
        defaults = cls.Params().model_dump()
    except ValidationError:  # required fields: what the model says is all there is to read
        strict = cls.Params.model_config.get("extra") == "forbid"
    else:
        try:
            cls.Params.model_validate({**defaults, UNKNOWN_KEY: 1})
        except ValidationError:
            strict = True
        else:
            strict = False
    if strict:
        return None
    return (
        f"{cls.__name__}.Params accepts the unknown key {UNKNOWN_KEY!r} (a mistyped key "
        "would be dropped silently): derive it from hgrail_bench.agents.base.Params "
        "(extra='forbid')"
    )


def reach(offsets: np.ndarray, step_size: float) -> np.ndarray:
    """Scripted straight-line reaching: the action that moves the wrist onto a target at
    ``offsets`` (``(B, 3)``), one step of at most ``step_size`` per axis at a time."""
    return np.clip(offsets / step_size, -1.0, 1.0)


def press(goals: np.ndarray, perception: Perception, task: TaskView) -> np.ndarray:
    """Scripted pressing of ``goals`` (``(B,)``): :func:`reach` onto each goal's cap, and,
    resting on a lit goal's cap, a lift off so that the next contact is a new press (unlit
    goals are never lifted from: on the robot contact comes only at the cap)."""
    rows = np.arange(len(goals))
    action = reach(perception.offsets[rows, goals], task.step_size)
    on_cap = perception.distances[rows, goals] < 0.5 * task.press_radius
    resting = on_cap & perception.lit[rows, goals]
    action[resting] = (0.0, 0.0, 1.0)
    return action
