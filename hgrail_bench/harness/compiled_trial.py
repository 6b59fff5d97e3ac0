"""A training trial, and an evaluation's trials, of a utility-model system in the kinematic
world as compiled loops.

``UnitRun.train_epoch`` steps the agent and the world in Python: per control step an
``act`` call, a world step, two perceptions and an ``observe`` call, about 40 µs of calls
around 26 µs of arithmetic; ``_run_trials`` (an evaluation) as much per batched step. When
the compiled path is selected and the agent is one these loops run exactly, the protocol
hands them here instead: the same kernels (``agents/compiled.py``'s action choice and
transition bookkeeping, its public hooks ``act_kernel``, ``observe_kernel`` and
``act_arguments``; ``envs/compiled.py``'s move and press rule) called step by step
inside one numba function, with the candidates, the softmax's uniforms and the fallbacks'
picks drawn there from the run's own generator (numba's ``Generator`` is NumPy's
algorithms on the same bit generator: the same stream). The records are the same bit for
bit (``tests/test_compiled_trial.py``).

What a training trial's steps leave for the agent (their skill inputs, the hindsight of
their last step) goes back through ``UtilitySystem.observe_compiled_steps``. The loops hand
control back to Python for what the agent decides in Python: a hindsight
update (another button lit during a training trial: the skills learn, then the loop goes
on), the next goal of an evaluation world whose trial ended (``next_subgoal``), and the
novelty fallback of a skill without a trace yet (such a training trial runs in Python).
The agent reads nothing here it would not read through ``act`` and ``observe``: its
perception's distances and lit state.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeGuard

import numpy as np
from numba import njit

from .. import kernels
from ..agents import compiled as agent_kernels
from ..agents import mlp
from ..agents.base import Agent
from ..agents.compiled import act_arguments, act_kernel, observe_kernel
from ..agents.grail import UtilitySystem
from ..envs import compiled as world_kernels
from ..envs.compiled import light, move
from ..envs.kinematic import KinematicWorld
from ..envs.world import World


@njit(cache=True, error_model="numpy")
def _choose(rng, cands, uniforms, skip, goals, agent, world, predicted, actions, chosen):  # type: ignore[no-untyped-def]
    """``UtilitySkills.act`` on drawn ``cands``: ``agents/compiled.py``'s ``act_kernel`` (into
    ``actions``), then the random fallback's pick, one uniform draw per world whose skill
    has no trace (``UtilitySkills._fallback``), in world order; skipped worlds draw too."""
    wm, skill, traces = agent[0], agent[1], agent[2]
    distances, lit = world[6], world[9]
    fallbacks = act_kernel(
        distances, cands, lit, goals, traces, wm, skill, uniforms, skip, predicted, actions, chosen
    )
    if fallbacks:
        for b in range(len(goals)):
            if chosen[b] < 0:
                pick = rng.integers(0, cands.shape[1])
                if not skip[b]:
                    actions[b] = cands[b, pick]


@njit(cache=True, error_model="numpy")
def _world_step(world, actions, pressed, now):  # type: ignore[no-untyped-def]
    """``KinematicWorld.step`` on the world's arrays (:func:`_world_arrays`), in place:
    ``envs/compiled.py``'s move, then its press rule; ``now`` receives what was achieved."""
    wrist, low, high, move_size, positions, offsets, distances, inside, radius, lit, rule = world
    move(
        actions, wrist, low, high, move_size, positions, offsets, distances, inside, radius, pressed
    )
    light(pressed, lit, rule, now)


@njit(cache=True, error_model="numpy")
def _steps(  # type: ignore[no-untyped-def]
    rng, goal, start, steps, softmax, candidates, agent, transitions, memory, world, activated, last
):
    """Steps ``start``, ``start + 1``, ... of a trial of skill ``goal``, until its goal
    lights, the trial's ``steps`` are spent, or another button lights (when the agent
    learns in hindsight). Per step: the action (``UtilitySkills.act``, exploring), the
    world's step (``KinematicWorld.step``), and the transition (``UtilitySystem.observe``).

    ``agent = (wm, skill, traces, hindsight)``: the arguments of ``act_kernel`` and whether to
    stop for hindsight; ``transitions = (inputs, targets, first_row, scale, step_size,
    inverse_scale, context, features)``: the world model's replay arrays, the row of the
    first transition, and the rows ``features`` receives the skill's inputs into;
    ``memory``: the novelty memory; ``world``: the kinematic world's arrays;
    ``activated``: the buttons achieved in this trial, updated in place; ``last``: those
    the last step achieved. Returns the steps taken here and whether the last one lit the
    goal."""
    hindsight = agent[3]
    inputs, targets, first_row, scale, step_size, inverse_scale, context, features = transitions
    distances, lit = world[6], world[9]
    n = distances.shape[1]
    goals = np.full(1, goal)
    no_draws, no_skip = np.zeros(0), np.zeros(1, dtype=np.bool_)
    predicted = np.empty((1, candidates, n))
    actions, chosen = np.zeros((1, 3)), np.empty(1, dtype=np.int64)
    pressed, now = np.empty((1, n), dtype=np.bool_), np.empty((1, n), dtype=np.bool_)
    before, lit_before = np.empty(n), np.empty(n, dtype=np.bool_)
    capacity = len(inputs)
    taken = 0
    for _ in range(start, steps):
        cands = rng.uniform(-1.0, 1.0, (1, candidates, 3))
        uniforms = rng.random(1) if softmax else no_draws
        _choose(rng, cands, uniforms, no_skip, goals, agent, world, predicted, actions, chosen)
        action = actions[0].copy()
        before[:] = distances[0]
        lit_before[:] = lit[0]
        _world_step(world, actions, pressed, now)
        others = False
        for i in range(n):
            activated[i] = activated[i] or now[0, i]
            last[i] = now[0, i]
            others = others or (now[0, i] and i != goal)
        row = (first_row + taken) % capacity
        observe_kernel(
            inputs,
            targets,
            row,
            before,
            action,
            distances[0],
            scale,
            step_size,
            memory,
            goal,
            inverse_scale,
            lit_before,
            context,
            features[taken],
        )
        taken += 1
        if now[0, goal] or (hindsight and others):
            return taken, now[0, goal]
    return taken, False


def _built_in(agent: Agent, world: World, methods: tuple[str, ...]) -> TypeGuard[UtilitySystem]:
    """Whether ``agent`` is a built-in utility-model system whose ``methods`` are
    ``UtilitySystem``'s (neither overridden by its class nor replaced on the instance), in
    the kinematic world without a motor remap: what the compiled loops compute in its place."""
    if not isinstance(agent, UtilitySystem) or type(world) is not KinematicWorld:
        return False
    if world.action_remap is not None:  # the loops move the wrist unremapped: Python's loop
        return False
    kind = type(agent)
    return all(getattr(kind, name) is getattr(UtilitySystem, name) for name in methods) and not (
        set(methods) & vars(agent).keys()
    )


def runs(agent: Agent, world: World, goal: int) -> bool:
    """Whether :func:`trial` runs this training trial exactly: a built-in utility-model
    system (its ``act`` and ``observe`` neither overridden nor replaced, not behind a process
    boundary), one kinematic world, and a skill with a trace or the random fallback (the
    novelty fallback's sums are NumPy's, in Python)."""
    return (
        _built_in(agent, world, ("act", "observe", "_observe_skill", "observe_compiled_steps"))
        and world.batch_size == 1
        and (agent.skills.pos_size[goal] > 0 or agent.skills.params.fallback == "random")
    )


def trial(agent: UtilitySystem, world: KinematicWorld, goal: int, steps: int) -> tuple[int, bool]:
    """Run a training trial of ``goal`` (at most ``steps`` control steps, until the goal
    lights) as ``UnitRun.train_epoch``'s loop would; returns the steps taken and whether
    the goal lit. Only when :func:`runs` says so."""
    skills, model = agent.skills, agent.world_model
    p = skills.params
    compiled_agent = (*act_arguments(skills, model), p.hindsight)
    memory = (skills.seen, skills.seen_writes, skills.seen_size)
    softmax = p.selection == "softmax"
    width = 2 * skills.n if skills.context else skills.n
    last = np.zeros(skills.n, dtype=bool)
    t, success = 0, False
    while t < steps and not success:
        world_arrays = _world_arrays(world)
        features = np.empty((steps - t, width))
        transitions = (
            model.inputs,
            model.targets,
            model.writes % model.params.buffer,
            model.params.distance_scale,
            model.step_size,
            1.0 / p.distance_scale,
            skills.context,
            features,
        )
        taken, success = _steps(
            agent.rng,
            goal,
            t,
            steps,
            softmax,
            p.candidates,
            compiled_agent,
            transitions,
            memory,
            world_arrays,
            agent.activated,
            last,
        )
        t += taken
        world.steps_taken += taken
        model.writes += taken
        model.size = min(model.size + taken, model.params.buffer)
        agent.observe_compiled_steps(goal, features[:taken], last)
    return t, bool(success)


def _world_arrays(world: KinematicWorld) -> tuple[object, ...]:
    """The kinematic world's state and geometry, as :func:`_steps` and
    :func:`_evaluation_steps` take them (the arrays are the world's: updated in place)."""
    return (
        world.wrist,
        world._low,
        world._high,
        world.task.step_size,
        world.positions,
        world._offsets,
        world._distances,
        world._inside,
        world.task.press_radius,
        world.lit,
        world.graph.preconditions,
    )


@njit(cache=True, error_model="numpy")
def _count_trials(  # type: ignore[no-untyped-def]
    now, lit_before, lit, goals, targets, steps, trials, counters, lit_order, lit_count
):
    """``_run_trials``'s bookkeeping after a step that achieved ``now``: the buttons lit,
    the targets achieved, the trials ended and the worlds done (see
    :func:`_evaluation_steps`); returns whether a world's trial ended with trials left."""
    achieved, done, trial, clock, ended = counters
    choose = False
    for b in range(len(done)):
        for i in range(lit.shape[1]):
            if lit[b, i] and not lit_before[b, i] and not done[b]:
                lit_order[b, lit_count[b]] = i
                lit_count[b] += 1
        achieved[b] = achieved[b] or (now[b, targets[b]] and not done[b])
        clock[b] += 1
        ended[b] = not done[b] and (now[b, goals[b]] or clock[b] >= steps)
        if ended[b]:
            trial[b] += 1
            clock[b] = 0
        done[b] = done[b] or achieved[b] or trial[b] >= trials
        choose = choose or (ended[b] and not done[b])
    return choose


@njit(cache=True, error_model="numpy")
def _evaluation_steps(  # type: ignore[no-untyped-def]
    rng, goals, targets, limits, candidates, agent, world, counters, lit_order, lit_count
):
    """Batched steps of ``harness/protocol.py``'s ``_run_trials`` loop, learning frozen: the
    actions (``UtilitySkills.act``, argmax, idle worlds skipped with the same draws), the
    world's step, and the trial bookkeeping, until every world is done or (when
    ``choices``) a world's trial ended with trials left, whose next goal the agent picks in
    Python. ``limits = (steps, trials, choices)``; ``counters = (achieved, done, trial,
    clock, ended)``, updated in place; ``lit_order[b, :lit_count[b]]`` receives the buttons
    world ``b`` lights, in order. Returns the batched steps taken."""
    steps, trials, choices = limits
    distances, lit = world[6], world[9]
    done = counters[1]
    batch, n = distances.shape
    no_draws = np.zeros(0)
    predicted = np.empty((batch, candidates, n))
    actions, chosen = np.zeros((batch, 3)), np.empty(batch, dtype=np.int64)
    pressed, now = np.empty((batch, n), dtype=np.bool_), np.empty((batch, n), dtype=np.bool_)
    lit_before = np.empty((batch, n), dtype=np.bool_)
    taken = 0
    while not done.all():
        cands = rng.uniform(-1.0, 1.0, (batch, candidates, 3))
        skip = done.copy()
        _choose(rng, cands, no_draws, skip, goals, agent, world, predicted, actions, chosen)
        for b in range(batch):
            if done[b]:
                actions[b] = 0.0  # finished worlds wait: no motion, so no press
        lit_before[:] = lit
        _world_step(world, actions, pressed, now)
        taken += 1
        choose = _count_trials(
            now, lit_before, lit, goals, targets, steps, trials, counters, lit_order, lit_count
        )
        if choices and choose:
            return taken
    return taken


def evaluates(agent: Agent, world: World) -> bool:
    """Whether :func:`evaluation_trials` runs ``_run_trials`` exactly for this agent and
    world: a built-in utility-model system (``act`` and ``act_skipping_idle`` neither
    overridden nor replaced) in a batch of kinematic worlds."""
    return _built_in(agent, world, ("act", "act_skipping_idle"))


def evaluation_trials(
    agent: UtilitySystem,
    world: KinematicWorld,
    goals: np.ndarray,
    targets: np.ndarray,
    limits: tuple[int, int],
    rng: np.random.Generator,
    choose: Callable[[np.ndarray, np.ndarray], None],
    lit_order: list[list[int]] | None,
) -> np.ndarray:
    """``_run_trials``'s loop from a reset world: ``goals`` (``(B,)``, chosen already) in
    place as the agent's choices change them, ``limits = (steps, trials)``; ``choose`` is
    called with the worlds whose trial ended with trials left (it sets their ``goals``);
    ``lit_order``, when given, receives each world's buttons in the order they lit.
    Returns the ``(B,)`` bool success. Only when :func:`evaluates` says so."""
    batch, n = world.batch_size, world.task.n
    steps, trials = limits
    achieved, done = np.zeros(batch, dtype=bool), np.zeros(batch, dtype=bool)
    trial, clock = np.zeros(batch, dtype=np.int64), np.zeros(batch, dtype=np.int64)
    ended = np.zeros(batch, dtype=bool)
    order, count = np.zeros((batch, n), dtype=np.int64), np.zeros(batch, dtype=np.int64)
    compiled_agent = act_arguments(agent.skills, agent.world_model)
    candidates = agent.skills.params.candidates
    while not done.all():
        taken = _evaluation_steps(
            rng,
            goals,
            targets,
            (steps, trials, True),
            candidates,
            compiled_agent,
            _world_arrays(world),
            (achieved, done, trial, clock, ended),
            order,
            count,
        )
        world.steps_taken += batch * taken
        choose(np.flatnonzero(ended & ~done), world.lit.copy())
    if lit_order is not None:
        for b in range(batch):
            lit_order[b].extend(int(i) for i in order[b, : count[b]])
    return achieved


kernels.refresh_cache(
    (_choose, _world_step, _steps, _count_trials, _evaluation_steps),
    (__file__, agent_kernels.__file__, world_kernels.__file__, mlp.__file__),
)
