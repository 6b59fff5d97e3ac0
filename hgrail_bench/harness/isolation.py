"""Isolated mode: the agent runs in its own process, and only what its ``TaskView`` allows
crosses.

In this process an agent shares memory with the protocol: a learner that walks the call
stack, or the garbage collector's objects, reaches the dependency graph that
``UnitRun._evaluate`` and ``train_epoch`` hold. An :class:`IsolatedAgent` stands in for it
here; the real agent lives in a child process started with ``spawn`` (a fresh interpreter,
nothing of this one's memory), built from its type string, its parameters, its
:class:`TaskView` and its seed, never from the run config (which holds the graph). Every call
the protocol makes (``begin_epoch``, ``select_goal``, ``act``, ``observe``, ``end_trial``,
``end_epoch``, ``next_subgoal``, ``current_target``, ``scalars``, ``state_dict``,
``load_state_dict``; ``observe_graph`` for a privileged system only) goes over a pipe with
what the call carries: goals, perceptions as the agent may see them, actions, outcomes.

The evaluation's random generator stays in step: each ``act`` sends its state, the child
draws from a copy, and the parent takes the state back, so the draws are the ones the agent
would have made in this process and the records are byte-identical.

Replies are read with an unpickler that accepts only numbers, strings, containers and
NumPy arrays, so the child cannot make this process run code. The agent's own state (for
checkpoints) crosses as the bytes of a state file (``state_io.py``: JSON and arrays, no
pickle), opaque here, that only the child reads.

What isolation does not stop: reading files (configs on disk), the operating system's
view of other processes. ``docs/byo_agent.md`` says what each check proves.
"""

from __future__ import annotations

import io
import multiprocessing
import pickle
import sys
import traceback
import types
import weakref
from collections.abc import Mapping
from multiprocessing.connection import Connection
from typing import TYPE_CHECKING, Any

import numpy as np

from ..agents.base import Agent, Params, TaskView
from ..envs.world import Perception
from ..errors import UserError
from .state_io import state_bytes, state_from_bytes, system_modules
from .systems import make_agent, resolve_system

if TYPE_CHECKING:
    from ..envs.task import Graph
    from .config import RunConfig

#: the key of an isolated agent's ``state_dict``: the child's state file bytes, opaque here
ISOLATED_STATE = "isolated_agent_state"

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


def _read_reply(data: bytes) -> Any:
    try:
        return _ReplyUnpickler(io.BytesIO(data)).load()
    except pickle.UnpicklingError as error:
        raise IsolatedAgentError(str(error)) from None


class IsolatedAgent(Agent):
    """System ``system`` of ``config`` in its own process, behind the :class:`Agent` calls.

    The class, its declarations (``privileged``, ``perception``, ``stores_curriculum``) and
    its parameters are read here from the config, as :func:`~hgrail_bench.harness.protocol.
    build_agent` reads them; the child gets only the type string, the parameters, the
    :class:`TaskView` and the seed. ``rng`` here is a token for the agent's own generator,
    which lives in the child: ``act`` given it draws from that one.

    :param config: the validated run config.
    :param system: a name under ``config.systems``.
    :param seed: the agent's training seed (and torch's).
    """

    def __init__(self, config: RunConfig, system: str, seed: int) -> None:
        spec = config.system_type(system)
        cls = resolve_system(spec, f"systems.{system}.type")
        params = config.system_params(system)
        cls.Params.model_validate(params)  # a bad parameter is this process's one line
        view = TaskView.of(config.task(), cls.perception)
        super().__init__(view, Params(), seed)
        self.system_class = cls.__qualname__
        # The class's declarations, per instance: one proxy class stands for every system.
        self.privileged = cls.privileged  # type: ignore[misc]
        self.perception = cls.perception  # type: ignore[misc]
        self.stores_curriculum = cls.stores_curriculum  # type: ignore[misc]
        # torch, if any, is the child's; its generator's state is in state_dict
        self.uses_torch = False  # type: ignore[misc]
        # torch's threads as here, or one as the runner's workers have (reproducible numbers)
        threads = sys.modules["torch"].get_num_threads() if "torch" in sys.modules else 1
        context = multiprocessing.get_context("spawn")
        self._conn, child_end = context.Pipe()
        self._process = context.Process(
            target=_serve,
            args=(child_end, spec, params, view, seed, threads),
            name=f"isolated-{system}",
            daemon=True,
        )
        # The child need not run the caller's script (spawn re-imports __main__ otherwise,
        # which re-runs a script without a main guard): it imports only the agent's module.
        caller_main = sys.modules["__main__"]
        sys.modules["__main__"] = types.ModuleType("__main__")
        try:
            self._process.start()
        finally:
            sys.modules["__main__"] = caller_main
        child_end.close()
        self._finalizer = weakref.finalize(self, _stop, self._conn, self._process)
        self._call("ready")

    # -- the pipe --------------------------------------------------------------------------
    def _send(self, method: str, args: tuple[Any, ...], reply: bool) -> None:
        try:
            self._conn.send_bytes(pickle.dumps((method, args, reply), pickle.HIGHEST_PROTOCOL))
        except OSError:  # the child has ended: its last words say why
            self._receive()
            raise

    def _receive(self) -> Any:
        try:
            data = self._conn.recv_bytes()
        except (EOFError, OSError):
            self._process.join(5)
            raise IsolatedAgentError(
                f"the process of {self.system_class} ended (exit code {self._process.exitcode})"
            ) from None
        reply = _read_reply(data)
        if not (isinstance(reply, tuple) and len(reply) == 2):
            raise IsolatedAgentError(f"the process of {self.system_class} sent no reply")
        status, value = reply
        if status == "ok":
            return value
        kind, message, where = value
        error: Exception = UserError(message) if kind == "user" else IsolatedAgentError(message)
        if where:
            error.add_note(f"in the agent's process:\n{where}")
        raise error

    def _call(self, method: str, *args: Any) -> Any:
        self._send(method, args, True)
        return self._receive()

    def _tell(self, method: str, *args: Any) -> None:
        self._send(method, args, False)  # no reply: an error comes back with the next call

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
        goal: int = self._call("select_goal", lit)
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
        actions, state = self._call("act", goals, perception, explore, state)
        if not own:
            rng.bit_generator.state = state
        return np.asarray(actions)

    def observe(
        self,
        goal: int,
        perception: Perception,
        action: np.ndarray,
        next_perception: Perception,
        activated: np.ndarray,
    ) -> None:
        self._tell("observe", goal, perception, action, next_perception, activated)

    def end_trial(self, goal: int, success: bool, lit_before: np.ndarray, lit: np.ndarray) -> None:
        self._tell("end_trial", goal, success, lit_before, lit)

    def end_epoch(self, epoch: int) -> None:
        self._tell("end_epoch", epoch)

    def next_subgoal(self, target: int, lit: np.ndarray) -> int:
        goal: int = self._call("next_subgoal", target, lit)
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


def _stop(conn: Connection, process: multiprocessing.process.BaseProcess) -> None:
    conn.close()  # the child reads the end of the pipe and returns
    process.join(5)
    if process.is_alive():
        process.kill()
        process.join()


# -- the child ------------------------------------------------------------------------------


class _Child:
    """The agent's side: the agent, and the copy of the evaluation generator it draws from."""

    def __init__(self, agent: Agent) -> None:
        self.agent = agent
        self.mirror: np.random.Generator | None = None

    def rng(self, state: Mapping[str, Any] | None) -> np.random.Generator:
        if state is None:
            return self.agent.rng
        bit_generator = getattr(np.random, state["bit_generator"])
        if self.mirror is None or type(self.mirror.bit_generator) is not bit_generator:
            self.mirror = np.random.Generator(bit_generator())
        self.mirror.bit_generator.state = state
        return self.mirror

    def ready(self) -> None:
        return None

    def act(
        self, goals: np.ndarray, perception: Perception, explore: bool, state: Any
    ) -> tuple[np.ndarray, Any]:
        rng = self.rng(state)
        actions = self.agent.act(goals, perception, explore, rng)
        if not isinstance(actions, np.ndarray):
            actions = np.asarray(actions)
        return actions, None if state is None else rng.bit_generator.state

    def state_dict(self) -> bytes:
        torch = sys.modules.get("torch")
        state = {
            "agent": self.agent.state_dict(),
            "torch_rng": None if torch is None else torch.get_rng_state(),
        }
        # a state file's bytes, never a pickle: a checkpoint may come from anywhere
        return state_bytes(state, system_modules(type(self.agent)))

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if set(state) != {ISOLATED_STATE}:  # a state saved in-process
            self.agent.load_state_dict(state)
            return
        saved = state_from_bytes(
            state[ISOLATED_STATE], system_modules(type(self.agent)), "the isolated agent's state"
        )
        self.agent.load_state_dict(saved["agent"])
        if saved["torch_rng"] is not None:
            import torch

            torch.set_rng_state(saved["torch_rng"])

    def __getattr__(self, method: str) -> Any:  # every other call goes to the agent as it is
        return getattr(self.agent, method)


def _serve(
    conn: Connection,
    spec: str,
    params: Mapping[str, Any],
    view: TaskView,
    seed: int,
    torch_threads: int,
) -> None:
    """The child process: build the agent, then answer the protocol's calls until the pipe
    closes. The first failure is sent back (as text) and ends the process."""

    def reply(status: str, value: Any) -> None:
        conn.send_bytes(pickle.dumps((status, value), pickle.HIGHEST_PROTOCOL))

    try:
        cls = resolve_system(spec, "type")
        if cls.uses_torch:
            import torch

            torch.set_num_threads(torch_threads)
        child = _Child(make_agent(cls, params, view, seed))
    except UserError as error:
        reply("error", ("user", str(error), ""))
        return
    except Exception as error:
        reply("error", ("agent", f"{type(error).__name__}: {error}", traceback.format_exc()))
        return
    while True:
        try:
            method, args, wants_reply = pickle.loads(conn.recv_bytes())
        except (EOFError, OSError):
            return  # the protocol closed the pipe
        try:
            value = getattr(child, method)(*args)
        except UserError as error:
            reply("error", ("user", str(error), ""))
            return
        except Exception as error:
            message = f"{type(error).__name__} in {method}: {error}"
            reply("error", ("agent", message, traceback.format_exc()))
            return
        if wants_reply:
            reply("ok", value)
