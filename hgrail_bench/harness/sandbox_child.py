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

In place of 2., ``("build_batch", views, seeds, torch_threads)`` builds one agent per seed,
and every later message carries every live seed's calls (:func:`_serve_batch`, for
``isolated_batch.py``); there an error ends only its seed.
"""

from __future__ import annotations

import io
import math
import pickle
import sys
import time
import traceback
from collections.abc import Mapping, Sequence
from multiprocessing.connection import Connection
from typing import Any

import numpy as np
from pydantic import ValidationError

from ..agents.base import Agent, Params, TaskView, interface_problem
from ..envs.world import Perception
from ..errors import UserError
from .state_io import state_bytes, state_from_bytes, system_modules
from .systems import _distribution_of, make_agent, resolve_system
from .validation import _deep_merge, _first_problem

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


#: the dtypes of the strings seen so far, checked once (``np.dtype`` of a string costs more
#: than the rest of an unpack)
_DTYPES: dict[str, np.dtype[Any]] = {}


def _dtype(kind: str) -> np.dtype[Any]:
    dtype = _DTYPES.get(kind)
    if dtype is None:
        dtype = np.dtype(kind)
        if dtype.kind not in _KINDS:
            raise ValueError(f"an array of dtype {kind} does not cross")
        if len(_DTYPES) < 64:  # a handful in practice; never a sender's to grow
            _DTYPES[kind] = dtype
    return dtype


def unpack(packed: Any) -> np.ndarray:
    """The array :func:`pack` gave, a writable copy; anything else (another shape of data,
    an object dtype, a size that does not match) is a :class:`ValueError`."""
    if not (type(packed) is tuple and len(packed) == 3):
        raise ValueError("not a packed array")
    kind, shape, data = packed
    if not (type(kind) is str and type(shape) is tuple and type(data) is bytes):
        raise ValueError("not a packed array")
    dtype = _dtype(kind)
    for d in shape:
        if not (type(d) is int and d >= 0):
            raise ValueError(f"an array of dtype {kind} or shape {shape} does not cross")
    if len(data) != dtype.itemsize * math.prod(shape):
        raise ValueError(f"{len(data)} bytes are no array of dtype {kind} and shape {shape}")
    # over a copy of the bytes: writable, and several times faster than frombuffer's copy
    return np.ndarray(shape, dtype, bytearray(data))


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


#: in place of a packed perception: the same as the last one sent to this agent (a step's
#: ``act`` and ``observe`` see the same perception, and the next ``act`` the one observed
#: last, as the protocol passes the same object in one process)
SAME_PERCEPTION = "same"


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
        self.last: Perception | None = None  # the last perception unpacked

    def perception(self, packed: Any) -> Perception:
        if packed == SAME_PERCEPTION and self.last is not None:
            return self.last
        self.last = unpack_perception(packed)
        return self.last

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
        self, goals: Packed, perception: tuple[Packed, ...] | str, explore: bool, state: Any
    ) -> tuple[Packed, Any]:
        rng = self.rng(state)
        actions = self.agent.act(unpack(goals), self.perception(perception), explore, rng)
        return pack(np.asarray(actions)), None if state is None else rng.bit_generator.state

    def observe(
        self,
        goal: int,
        perception: tuple[Packed, ...] | str,
        action: Packed,
        next_perception: tuple[Packed, ...] | str,
        activated: Packed,
    ) -> None:
        seen = self.perception(perception)
        self.agent.observe(
            goal, seen, unpack(action), self.perception(next_perception), unpack(activated)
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
            # torch is slow to import: only when an agent has torch state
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
        kind, view, seed, torch_threads = receive()
    except (EOFError, OSError):
        return  # only the declarations were asked for
    if kind == "build_batch":
        _serve_batch(cls, params, view, seed, torch_threads, conn, reply)
        return
    try:
        if cls.uses_torch:
            # torch is slow to import: only when an agent has torch state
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


def _run_calls(child: _Child, data: bytes) -> tuple[list[Any], tuple[str, Any] | None]:
    """One seed's part of a message (its tells in order, then the calls that want a reply):
    the replies' values, and the error that ended the agent (``None`` when none did)."""
    stream = io.BytesIO(data)
    method, values = "?", []
    try:
        while stream.tell() < len(data):
            method, args, wants_reply = pickle.load(stream)
            value = getattr(child, method)(*args)
            if wants_reply:
                values.append(value)
    except Exception as error:
        return values, ("error", _failure(error, method))
    return values, None


class _TorchGenerator:
    """torch's global generator, one state per agent: each agent's calls run with its own
    state swapped in, so that its draws are those it makes alone in a process (after
    ``make_agent`` seeded it)."""

    def __init__(self) -> None:
        # torch is slow to import: only when an agent has torch state
        import torch

        self.torch = torch
        self.states: dict[int, Any] = {}

    def keep(self, slot: int) -> None:
        self.states[slot] = self.torch.get_rng_state()

    def restore(self, slot: int) -> None:
        self.torch.set_rng_state(self.states[slot])


def _serve_batch(
    cls: type[Agent],
    params: Mapping[str, Any],
    views: Any,
    seeds: Any,
    torch_threads: int,
    conn: Connection,
    reply: Any,
) -> None:
    """Host several seeds' agents of one class (``("build_batch", views, seeds,
    torch_threads)``), then answer messages that each carry every live seed's calls.

    A message is a pickled list of ``(slot, calls)``: ``calls`` is a seed's part as one
    agent's message is (its tells, then its call); the reply is one pickled list of
    ``(slot, ("ok", values) | ("error", failure))``, in the same order. An agent that fails
    (at its build or any call) is dropped, and the others go on: each seed is its own
    experiment. Nothing is shared between agents but the process: torch's generator is swapped
    per agent (:class:`_TorchGenerator`); NumPy's and Python's global generators are not (an
    agent draws from its own ``rng``, as :class:`Agent` says). ``("stats",)`` replies the
    seconds spent in the agents' calls so far (the isolation bench).
    """
    children: dict[int, _Child] = {}
    built: list[tuple[int, tuple[str, Any]]] = []
    generator: _TorchGenerator | None = None
    try:
        if cls.uses_torch:
            # torch is slow to import: only when an agent has torch state
            import torch

            torch.set_num_threads(torch_threads)
            generator = _TorchGenerator()
    except Exception as error:
        reply("error", _failure(error, "__init__"))
        return
    for slot, (view, seed) in enumerate(zip(views, seeds, strict=True)):
        try:
            assert isinstance(view, TaskView)
            children[slot] = _Child(make_agent(cls, params, view, seed))
            if generator is not None:
                generator.keep(slot)  # make_agent seeded it: the agent's own from here on
            built.append((slot, ("ok", None)))
        except Exception as error:
            built.append((slot, ("error", _failure(error, "__init__"))))
    reply("ok", built)
    _answer_batch(children, generator, conn, reply)


def _answer_batch(
    children: dict[int, _Child], generator: _TorchGenerator | None, conn: Connection, reply: Any
) -> None:
    busy = 0.0  # seconds in the agents' calls
    while True:
        try:
            message = pickle.loads(conn.recv_bytes())  # from the protocol's process: trusted
        except (EOFError, OSError):
            return
        if message == ("stats",):
            reply("ok", {"agent_s": busy})
            continue
        started = time.perf_counter()
        replies: list[tuple[int, tuple[str, Any]]] = []
        for slot, data in message:
            child = children.get(slot)
            if child is None:
                replies.append((slot, ("error", ("agent", "the agent has ended", ""))))
                continue
            if generator is not None:
                generator.restore(slot)
            values, failed = _run_calls(child, data)
            if generator is not None:
                generator.keep(slot)
            if failed is not None:
                del children[slot]  # only this seed ends
            replies.append((slot, failed or ("ok", values)))
        busy += time.perf_counter() - started
        reply("ok", replies)
