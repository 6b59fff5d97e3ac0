"""Isolated mode: the agent runs in a sandbox, and only what its ``TaskView`` allows
crosses.

In this process an agent shares memory with the protocol: a learner that walks the call
stack, or the garbage collector's objects, reaches the dependency graph that
``UnitRun._evaluate`` and ``train_epoch`` hold. An :class:`IsolatedAgent` stands in for it
here; the real agent lives in a child interpreter under bubblewrap (``sandbox.py``: its own
namespaces, no network, a clean environment, a file system of only what Python needs),
built from its type string, its parameters, its :class:`TaskView` and its seed, never from
the run config (which holds the graph). This process never imports the agent's module: the
child resolves the class and replies its declarations as data (``sandbox_child.py``). Every
call the protocol makes (``begin_epoch``, ``select_goal``, ``act``, ``observe``,
``end_trial``, ``end_epoch``, ``next_subgoal``, ``current_target``, ``scalars``,
``state_dict``, ``load_state_dict``; ``observe_graph`` for a privileged system only) goes
over a pipe with what the call carries: goals, perceptions as the agent may see them,
actions, outcomes. The calls without a reply wait and cross with the next that has one.
Several seeds of one system can share a sandbox, their calls crossing together, one message
a step for all of them (``isolated_batch.py``).

The evaluation's random generator stays in step: each ``act`` sends its state, the child
draws from a copy, and the parent takes the state back, so the draws are the ones the agent
would have made in this process and the records are byte-identical.

Replies are read with an unpickler that accepts only numbers, strings, containers and
NumPy arrays, so the child cannot make this process run code. The agent's own state (for
checkpoints) crosses as the bytes of a state file (``state_io.py``: JSON and arrays, no
pickle), opaque here, that only the child reads. ``docs/trust.md`` says what the sandbox
hides and what it cannot.
"""

from __future__ import annotations

import contextlib
import io
import pickle
import pickletools
import sys
import weakref
from collections.abc import Iterator, Mapping
from typing import TYPE_CHECKING, Any, get_args

import numpy as np

from ..agents.base import PRIVILEGES, Agent, Params, TaskView
from ..envs.world import ObsMode, Perception
from ..errors import UserError
from .sandbox import Sandbox, SandboxLimitError, SandboxLimits, stop
from .sandbox_child import (
    ISOLATED_STATE,
    SAME_PERCEPTION,
    Packed,
    pack,
    pack_perception,
    unpack,
)
from .state_io import state_from_bytes, system_modules

if TYPE_CHECKING:
    from ..envs.task import Graph
    from .config import RunConfig

__all__ = [
    "ISOLATED_STATE",
    "IsolatedAgent",
    "IsolatedAgentError",
    "SandboxLimitError",
    "SandboxLimits",
    "checked_declarations",
    "declarations_pinned",
    "in_process_state",
    "sandbox_declarations",
]

#: the only globals a reply may name: NumPy arrays, scalars and dtypes (an object array
#: holds only what the same rules let through)
_REPLY_GLOBALS = frozenset(
    (f"numpy.{core}.{module}", name)
    for core in ("core", "_core")  # NumPy 1 and 2
    for module, name in (
        ("multiarray", "_reconstruct"),
        ("multiarray", "scalar"),
        ("numeric", "_frombuffer"),
    )
) | {("numpy", "ndarray"), ("numpy", "dtype")}


class IsolatedAgentError(RuntimeError):
    """The agent failed in its own process (its exception, re-raised here as text)."""


class _ReplyUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if (module, name) not in _REPLY_GLOBALS:
            raise pickle.UnpicklingError(
                f"the isolated agent sent a {module}.{name}: only numbers, strings, "
                "containers and arrays cross"
            )
        return super().find_class(module, name)


def _failure(value: Any, system: str) -> Exception:
    """The exception a child's ``("error", (kind, message, traceback))`` reply stands for."""
    kind, message, where = value
    error: Exception
    if kind == "user":
        error = UserError(message)
    elif kind == "limit":
        error = SandboxLimitError(f"{system}: {message}")
    else:
        error = IsolatedAgentError(message)
    if where:
        error.add_note(f"in the agent's process:\n{where}")
    return error


#: a reply at most this long is unpickled unchecked: whatever its opcodes build (an empty
#: list is one byte of pickle and 56 of memory) fits in a few MiB
UNCHECKED_REPLY_BYTES = 64 << 10
#: the most opcodes a longer reply (a final agent's state) may hold: the objects it builds, and
#: so the parent's memory, are bounded by this rather than by its length
MAX_REPLY_OPCODES = 1_000_000


def _read_reply(data: bytes) -> Any:
    if len(data) > UNCHECKED_REPLY_BYTES:
        try:
            for count, _ in enumerate(pickletools.genops(data), start=1):
                if count > MAX_REPLY_OPCODES:
                    raise IsolatedAgentError(
                        f"the isolated agent sent a reply of more than {MAX_REPLY_OPCODES:,} "
                        "pickle opcodes (MAX_REPLY_OPCODES)"
                    )
        except (ValueError, EOFError) as error:
            why = f"the isolated agent sent a malformed reply: {error}"
            raise IsolatedAgentError(why) from None
    try:
        return _ReplyUnpickler(io.BytesIO(data)).load()
    except pickle.UnpicklingError as error:
        raise IsolatedAgentError(str(error)) from None


#: a declaration's plain-data type, checked here before any of it is used
_DECLARED_TYPES: dict[str, type | tuple[type, ...]] = {
    "class": str,
    "module": str,
    "privileged": tuple,
    "perception": str,
    "stores_curriculum": bool,
    "uses_torch": bool,
    "scripted_motion": bool,
    "trains_seeds_together": bool,
    "params": dict,
    "code": dict,
}


def torch_threads() -> int:
    """torch's threads for the child: as here, or one as the runner's workers have
    (reproducible numbers)."""
    return int(sys.modules["torch"].get_num_threads()) if "torch" in sys.modules else 1


def checked_declarations(declared: Any, spec: str) -> dict[str, Any]:
    """The child's reply to ``declare`` when it has the shape of declarations: each key of
    :data:`_DECLARED_TYPES` with its type, a known perception and known privileges.

    :raises IsolatedAgentError: anything else (one line).
    """
    problem = None
    if not isinstance(declared, dict) or set(declared) != set(_DECLARED_TYPES):
        problem = "declarations of the wrong shape"
    elif bad := [k for k, kind in _DECLARED_TYPES.items() if not isinstance(declared[k], kind)]:
        problem = f"declarations of the wrong types ({', '.join(bad)})"
    elif declared["perception"] not in get_args(ObsMode):
        problem = f"an unknown perception {declared['perception']!r}"
    elif not set(declared["privileged"]) <= set(PRIVILEGES):
        problem = f"unknown privileges {declared['privileged']!r}"
    if problem is not None:
        raise IsolatedAgentError(f"system {spec!r} sent {problem}")
    _hold_to_pin(declared, spec)
    return declared


#: what decides how the protocol treats a system (which calls it gets, what it perceives,
#: which table it ranks in): a verification holds every sandbox of one system to its first
#: answer on these (``params`` is left out: its validation depends on how it was asked)
PINNED_KEYS = tuple(key for key in _DECLARED_TYPES if key != "params")
#: the first declarations of each system type while :func:`declarations_pinned` is open
_pins: list[dict[str, dict[str, Any]]] = []


@contextlib.contextmanager
def declarations_pinned() -> Iterator[dict[str, dict[str, Any]]]:
    """Within this block, every sandbox of a system type must declare what its first one did.

    A class answers ``declare`` each time a sandbox starts (the verifier's line, each
    re-run, each batch, the audit), and its answers are computed by its own code: a class
    whose ``privileged`` is a property can say ``()`` to the sandbox whose answer is signed
    and ``("graph",)`` to the ones that run the seeds, and so be told the graph under a
    declaration that ranks it among the learners. A verification opens this block, so the
    declarations it signs are the ones every run of it used.

    :return: the pinned declarations by system type (filled as sandboxes start).
    """
    pins: dict[str, dict[str, Any]] = {}
    _pins.append(pins)
    try:
        yield pins
    finally:
        _pins.remove(pins)


def _hold_to_pin(declared: Mapping[str, Any], spec: str) -> None:
    """Pin ``declared`` as ``spec``'s first answer, or refuse it when it departs from it."""
    if not _pins:
        return
    pins = _pins[-1]
    answer = {key: declared[key] for key in PINNED_KEYS}
    first = pins.setdefault(spec, answer)
    if changed := [key for key in PINNED_KEYS if answer[key] != first[key]]:
        key = changed[0]
        raise IsolatedAgentError(
            f"system {spec!r} declared {key} {answer[key]!r} after {first[key]!r} in the same "
            "verification: a class whose declarations change cannot be verified"
        )


def sandbox_declarations(
    spec: str,
    params: Mapping[str, Any],
    limits: SandboxLimits | None = None,
    *,
    field: str = "type",
    where: tuple[str, ...] = (),
    merge: bool = False,
) -> dict[str, Any]:
    """What the system ``spec`` declares, read in a sandbox so that this process imports
    none of its code: ``class`` (qualified name), ``module``, ``privileged``, ``perception``,
    ``stores_curriculum``, ``uses_torch``, ``scripted_motion``, ``trains_seeds_together``,
    ``params`` (``params`` validated by its ``Params``, as JSON data) and ``code``
    (``{"distribution", "version"}``, as the child found them). Every value is the
    submitter's claim, checked here only for its type.

    :param spec: a config's ``type`` (built-in or entry-point name, ``package.module:Class``).
    :param params: the system's parameters (``{}``: its defaults).
    :param limits: what the child may use (:class:`SandboxLimits`' defaults when ``None``).
    :param field: the config field of ``spec``, for an error's one line.
    :param where: the config path of ``params``, for an error's one line.
    :param merge: validate ``params`` as a config's check does: strictly, over the defaults.
    :raises UserError: no sandbox can start, or the class or its parameters are bad.
    :raises IsolatedAgentError: the child failed otherwise.
    """
    sandbox = Sandbox(spec, limits or SandboxLimits())
    try:
        sandbox.conn.send_bytes(
            pickle.dumps(
                ("declare", spec, dict(params), field, where, merge), pickle.HIGHEST_PROTOCOL
            )
        )
        try:
            data = sandbox.recv_bytes()
        except (EOFError, OSError):
            why = sandbox.why_ended()
            raise IsolatedAgentError(f"the sandboxed process of {spec} {why}") from None
        status, value = _read_reply(data)
        if status != "ok":
            raise _failure(value, spec)
        return checked_declarations(value, spec)
    finally:
        sandbox.stop()


class IsolatedAgent(Agent):
    """System ``system`` of ``config`` in a sandbox (``sandbox.py``), behind the
    :class:`Agent` calls.

    This process never imports the system's module: the child resolves the class from its
    type string, validates its parameters and replies its declarations (``privileged``,
    ``perception``, ``stores_curriculum``...) as plain data, the class's claims; the
    :class:`TaskView` is built here from the declared perception and sent with the seed.
    ``rng`` here is a token for the agent's own generator, which lives in the child: ``act``
    given it draws from that one. Calls that want no reply (``observe``, ``end_trial``,
    ``begin_epoch``, ``end_epoch``, ``observe_graph``) wait here and cross with the next call
    that does: one message a step.

    :param config: the validated run config.
    :param system: a name under ``config.systems``.
    :param seed: the agent's training seed (and torch's).
    :param limits: what the child may use (:class:`SandboxLimits`' defaults when ``None``).
    :raises UserError: no sandbox can start here, or the system's declarations or parameters
        are bad (one line).
    """

    def __init__(
        self, config: RunConfig, system: str, seed: int, limits: SandboxLimits | None = None
    ) -> None:
        spec = config.system_type(system)
        self.system_class = spec
        # the calls without a reply, pickled when made (their arrays may change after)
        self._told = bytearray()
        self._last_perception: tuple[Packed, ...] | None = None
        #: messages sent that waited for a reply (round trips), for the isolation bench
        self.round_trips = 0
        self._sandbox = Sandbox(spec, limits or SandboxLimits())
        self._conn = self._sandbox.conn
        self._finalizer = weakref.finalize(self, stop, self._conn, self._sandbox.process)
        params = config.system_params(system)
        declared = checked_declarations(
            self._ask(
                "declare", spec, params, f"systems.{system}.type", ("systems", system), False
            ),
            spec,
        )
        view = TaskView.of(config.task(), declared["perception"])
        self._adopt(view, seed, declared)
        self._ask("build", view, seed, torch_threads())

    def _adopt(self, view: TaskView, seed: int, declared: dict[str, Any]) -> None:
        """Stand for an agent of the declarations ``declared`` (checked)."""
        Agent.__init__(self, view, Params(), seed)
        self.declarations = declared
        self.system_class = declared["class"]
        # The class's declarations, per instance: one proxy class stands for every system.
        self.privileged = declared["privileged"]  # type: ignore[misc]
        self.perception = declared["perception"]  # type: ignore[misc]
        self.stores_curriculum = declared["stores_curriculum"]  # type: ignore[misc]
        self.scripted_motion = declared["scripted_motion"]  # type: ignore[misc]
        # torch, if any, is the child's; its generator's state is in state_dict
        self.uses_torch = False  # type: ignore[misc]

    # -- the pipe --------------------------------------------------------------------------
    def _send(self, message: tuple[Any, ...]) -> None:
        try:
            self._conn.send_bytes(pickle.dumps(message, pickle.HIGHEST_PROTOCOL))
        except OSError:  # the child has ended: its last words say why
            self._receive()
            raise

    def _receive(self) -> Any:
        try:
            data = self._sandbox.recv_bytes()
        except (EOFError, OSError):
            why = self._sandbox.why_ended()
            kind = SandboxLimitError if "limit" in why else IsolatedAgentError
            raise kind(f"the sandboxed process of {self.system_class} {why}") from None
        reply = _read_reply(data)
        if not (isinstance(reply, tuple) and len(reply) == 2):
            raise IsolatedAgentError(f"the process of {self.system_class} sent no reply")
        status, value = reply
        if status == "ok":
            return value
        raise _failure(value, self.system_class)

    def _ask(self, *message: Any) -> Any:
        self._send(message)
        return self._receive()

    def _call(self, method: str, *args: Any) -> Any:
        self.round_trips += 1
        # one message: the waiting tells, then this call, each its own pickle
        self._told += pickle.dumps((method, args, True), pickle.HIGHEST_PROTOCOL)
        try:
            self._conn.send_bytes(self._told)
        except OSError:  # the child has ended: its last words say why
            self._receive()
            raise
        finally:
            del self._told[:]
        return self._receive()

    def _perception(self, perception: Perception) -> tuple[Packed, ...] | str:
        """``perception`` packed, or :data:`SAME_PERCEPTION` when it is the one sent last
        (the child unpacks it once: a step's ``act`` and ``observe`` share it)."""
        packed = pack_perception(perception)
        if packed == self._last_perception:
            return SAME_PERCEPTION
        self._last_perception = packed
        return packed

    def _tell(self, method: str, *args: Any) -> None:
        # no reply: it crosses with the next call, and an error comes back with that one
        self._told += pickle.dumps((method, args, False), pickle.HIGHEST_PROTOCOL)

    def close(self) -> None:
        """End the child process (it also ends when this object is collected)."""
        self._finalizer()

    # -- the agent's calls -----------------------------------------------------------------
    def observe_graph(self, graph: Graph) -> None:
        if "graph" in self.privileged:  # the protocol calls it only then; kept so here too
            self._tell("observe_graph", graph)

    def begin_epoch(self, epoch: int) -> None:
        self._tell("begin_epoch", epoch)

    def select_goal(self, lit: np.ndarray) -> int:
        goal: int = self._call("select_goal", pack(lit))
        return goal

    def act(
        self,
        goals: np.ndarray,
        perception: Perception,
        explore: bool,
        rng: np.random.Generator,
    ) -> np.ndarray:
        own = rng is self.rng
        state = None if own else rng.bit_generator.state
        packed, state = self._call("act", pack(goals), self._perception(perception), explore, state)
        if not own:
            rng.bit_generator.state = state
        try:
            return unpack(packed)
        except ValueError as error:
            raise IsolatedAgentError(f"{self.system_class}.act sent {error}") from None

    def observe(
        self,
        goal: int,
        perception: Perception,
        action: np.ndarray,
        next_perception: Perception,
        activated: np.ndarray,
    ) -> None:
        self._tell(
            "observe",
            goal,
            self._perception(perception),
            pack(action),
            self._perception(next_perception),
            pack(activated),
        )

    def end_trial(self, goal: int, success: bool, lit_before: np.ndarray, lit: np.ndarray) -> None:
        self._tell("end_trial", goal, success, pack(lit_before), pack(lit))

    def end_epoch(self, epoch: int) -> None:
        self._tell("end_epoch", epoch)

    def next_subgoal(self, target: int, lit: np.ndarray) -> int:
        goal: int = self._call("next_subgoal", target, pack(lit))
        return goal

    def current_target(self) -> int | None:
        target: int | None = self._call("current_target")
        return target

    def scalars(self) -> dict[str, float]:
        scalars: dict[str, float] = self._call("scalars")
        return scalars

    def state_dict(self) -> dict[str, Any]:
        """The child's whole state (the agent's and torch's generator), as opaque bytes."""
        return {ISOLATED_STATE: self._call("state_dict")}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._call("load_state_dict", state)


def in_process_state(state: dict[str, Any], system_class: type[Agent]) -> dict[str, Any]:
    """A checkpoint's or final agent's ``state`` as an agent in this process loads it: an
    isolated agent's state file bytes opened (no pickle), with torch's generator beside it.

    :param state: what ``UnitRun`` saved (``agent``, ``torch_rng``, ...).
    :param system_class: the agent's class (whose modules the state may name).
    """
    saved = state["agent"]
    if not (isinstance(saved, dict) and set(saved) == {ISOLATED_STATE}):
        return state
    inner = state_from_bytes(
        saved[ISOLATED_STATE], system_modules(system_class), "the isolated agent's state"
    )
    return {**state, "agent": inner["agent"], "torch_rng": inner["torch_rng"]}
