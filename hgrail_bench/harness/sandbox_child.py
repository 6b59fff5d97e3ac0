"""The agent's side of an isolated run, inside the sandbox (``sandbox.py``).

:func:`serve` answers three kinds of message, each a pickle from the protocol's process:

1. ``("declare", spec, params, field, where, merge)``: resolve the class (only here is the
   agent's module imported), validate its parameters, and reply what it declares
   (:func:`declarations`) as plain data;
2. ``("build", view, seed, torch_threads)``: build the agent from its :class:`TaskView`;
3. then, until the pipe closes, messages of ``(method, args, wants_reply)`` pickles one
   after the other: the buffered calls that want no reply (``observe``, ``end_trial``...)
   in order, then the call that does, whose value is the reply.

A reply is ``("ok", value)`` or ``("error", (kind, message, traceback))``; the first error
ends the process. ``kind`` is ``user`` (a one-line :class:`UserError`), ``limit`` (a limit of
the sandbox) or ``agent`` (any other exception, with its traceback).
"""

from __future__ import annotations

import io
import pickle
import sys
import traceback
from collections.abc import Mapping, Sequence
from multiprocessing.connection import Connection
from typing import Any

import numpy as np
from pydantic import ValidationError

from ..agents.base import Agent, Params, TaskView, interface_problem
from ..envs.world import Perception
from ..errors import UserError
from .config import _deep_merge, _first_problem
from .state_io import state_bytes, state_from_bytes, system_modules
from .systems import _distribution_of, make_agent, resolve_system

#: the key of an isolated agent's ``state_dict``: the child's state file bytes
ISOLATED_STATE = "isolated_agent_state"

#: an array as the pipe carries it each step: ``(dtype, shape, bytes)``, pickled several
#: times faster than the array itself (which pickles through NumPy's reducer)
Packed = tuple[str, tuple[int, ...], bytes]
#: the kinds of array that cross: bool, integers, floats (never objects)
_KINDS = "biuf"


def pack(array: np.ndarray) -> Packed:
    """``array`` as ``(dtype, shape, bytes)``."""
    array = np.asarray(array)
    return array.dtype.str, array.shape, array.tobytes()


def unpack(packed: Any) -> np.ndarray:
    """The array :func:`pack` gave, a writable copy; anything else (another shape of data,
    an object dtype, a size that does not match) is a :class:`ValueError`."""
    if not (isinstance(packed, tuple) and len(packed) == 3):
        raise ValueError("not a packed array")
    kind, shape, data = packed
    if not (isinstance(kind, str) and isinstance(shape, tuple) and isinstance(data, bytes)):
        raise ValueError("not a packed array")
    dtype = np.dtype(kind)
    if dtype.kind not in _KINDS or not all(isinstance(d, int) and d >= 0 for d in shape):
        raise ValueError(f"an array of dtype {kind} or shape {shape} does not cross")
    return np.frombuffer(data, dtype).reshape(shape).copy()


def pack_perception(perception: Perception) -> tuple[Packed, Packed, Packed, Packed]:
    """A perception's four arrays, packed."""
    return (
        pack(perception.wrist),
        pack(perception.offsets),
        pack(perception.distances),
        pack(perception.lit),
    )


def unpack_perception(packed: tuple[Packed, ...]) -> Perception:
    """The perception :func:`pack_perception` gave."""
    wrist, offsets, distances, lit = (unpack(p) for p in packed)
    return Perception(wrist, offsets, distances, lit)


def declarations(
    cls: type[Agent],
    params: Mapping[str, Any],
    where: Sequence[str] = (),
    merge: bool = False,
) -> dict[str, Any]:
    """What ``cls`` declares, as plain data (the class's claims: the protocol's process
    checks them), with ``params`` validated by its ``Params``.

    :param where: the config path of the parameters, for an error's one line.
    :param merge: validate as a config's check does (``config._check_systems``): strictly,
        over the defaults, partial nested settings kept.

    :raises UserError: its ``Params`` does not refuse unknown keys, or ``params`` is bad.
    """
    if (problem := interface_problem(cls)) is not None:
        raise UserError(problem)
    model = cls.Params
    if not (isinstance(model, type) and issubclass(model, Params)):
        raise UserError(f"{cls.__qualname__}.Params is not a hgrail_bench.agents.base.Params")
    if model.model_config.get("extra") != "forbid":
        raise UserError(
            f"{cls.__qualname__}.Params accepts unknown keys: keep extra='forbid' (the "
            "config's typos must be errors)"
        )
    try:
        if merge:
            merged = _deep_merge(model().model_dump(), params)
            validated = model.model_validate(merged, strict=True)
        else:
            validated = model.model_validate(dict(params))
    except ValidationError as error:  # one line naming the parameter, as a config's check
        raise _first_problem(error, where, model) from None
    dist = _distribution_of(cls.__module__)
    return {
        "class": str(cls.__qualname__),
        "module": str(cls.__module__),
        "privileged": tuple(str(p) for p in cls.privileged),
        "perception": str(cls.perception),
        "stores_curriculum": bool(cls.stores_curriculum),
        "uses_torch": bool(cls.uses_torch),
        "scripted_motion": bool(getattr(cls, "scripted_motion", False)),
        "trains_seeds_together": bool(getattr(cls, "trains_seeds_together", False)),
        "params": validated.model_dump(mode="json"),
        "code": {
            "distribution": None if dist is None else str(dist.metadata["Name"]),
            "version": None if dist is None else str(dist.version),
        },
    }


class _Child:
    """The agent, and the copy of the evaluation generator it draws from."""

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

    # the calls that carry arrays get them packed (see pack)
    def act(
        self, goals: Packed, perception: tuple[Packed, ...], explore: bool, state: Any
    ) -> tuple[Packed, Any]:
        rng = self.rng(state)
        actions = self.agent.act(unpack(goals), unpack_perception(perception), explore, rng)
        return pack(np.asarray(actions)), None if state is None else rng.bit_generator.state

    def observe(
        self,
        goal: int,
        perception: tuple[Packed, ...],
        action: Packed,
        next_perception: tuple[Packed, ...],
        activated: Packed,
    ) -> None:
        self.agent.observe(
            goal,
            unpack_perception(perception),
            unpack(action),
            unpack_perception(next_perception),
            unpack(activated),
        )

    def end_trial(self, goal: int, success: bool, lit_before: Packed, lit: Packed) -> None:
        self.agent.end_trial(goal, success, unpack(lit_before), unpack(lit))

    def select_goal(self, lit: Packed) -> int:
        return self.agent.select_goal(unpack(lit))

    def next_subgoal(self, target: int, lit: Packed) -> int:
        return self.agent.next_subgoal(target, unpack(lit))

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


def _failure(error: BaseException, method: str) -> tuple[str, str, str]:
    """An error as the reply carries it: ``(kind, message, traceback)``."""
    if isinstance(error, MemoryError):  # RLIMIT_AS: an allocation failed
        return (
            "limit",
            f"the agent passed its memory limit in {method} (SandboxLimits.memory_mb)",
            "",
        )
    if isinstance(error, UserError):
        return ("user", str(error), "")
    return ("agent", f"{type(error).__name__} in {method}: {error}", traceback.format_exc())


def serve(conn: Connection) -> None:
    """Answer the protocol's process until it closes the pipe or the agent fails."""

    def reply(status: str, value: Any) -> None:
        conn.send_bytes(pickle.dumps((status, value), pickle.HIGHEST_PROTOCOL))

    def receive() -> Any:
        return pickle.loads(conn.recv_bytes())  # from the protocol's process: trusted

    try:
        _, spec, params, field, where, merge = receive()
        cls = resolve_system(spec, field)
        declared = declarations(cls, params, where, merge)
    except (EOFError, OSError):
        return
    except BaseException as error:  # every failure, SystemExit too, is the agent's reply
        reply("error", _failure(error, "its import"))
        return
    reply("ok", declared)
    try:
        _, view, seed, torch_threads = receive()
    except (EOFError, OSError):
        return  # only the declarations were asked for
    try:
        if cls.uses_torch:
            import torch

            torch.set_num_threads(torch_threads)
        assert isinstance(view, TaskView)
        child = _Child(make_agent(cls, params, view, seed))
    except Exception as error:
        reply("error", _failure(error, "__init__"))
        return
    reply("ok", None)
    _answer(child, conn, receive, reply)


def _answer(child: _Child, conn: Connection, receive: Any, reply: Any) -> None:
    while True:
        try:
            data = conn.recv_bytes()
        except (EOFError, OSError):
            return  # the protocol closed the pipe
        stream = io.BytesIO(data)
        method = "?"
        try:
            while stream.tell() < len(data):  # the tells in order, then the call
                method, args, wants_reply = pickle.load(stream)
                value = getattr(child, method)(*args)
                if wants_reply:
                    reply("ok", value)
        except Exception as error:
            reply("error", _failure(error, method))
            return
