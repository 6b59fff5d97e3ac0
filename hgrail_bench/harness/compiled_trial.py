"""A training trial of a utility-model system in the kinematic world as one compiled loop.

``UnitRun.train_epoch`` steps the agent and the world in Python: per control step an
``act`` call, a world step, two perceptions and an ``observe`` call, about 40 µs of calls
around 26 µs of arithmetic. When the compiled path is selected and the trial is one this
loop can run exactly, the protocol hands it here instead: the same kernels
(``agents/compiled.py``'s action choice and transition bookkeeping, ``envs/compiled.py``'s
move and press rule) called step by step inside one numba function, with the candidates and
the softmax's uniforms drawn there from the agent's own generator (numba's ``Generator`` is
NumPy's algorithms on the same bit generator: the same stream). The records are the same
bit for bit (``tests/test_compiled_trial.py``).

The loop hands control back to Python for what it does not do itself: a hindsight update
(another button lit during the trial: the skills learn, then the loop goes on), and the
novelty fallback of a skill without a trace yet (such a trial runs in Python).
The agent reads nothing here it would not read through ``act`` and ``observe``: its
perception's distances and lit state.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..agents.base import Agent
from ..agents.compiled import _act, _observe
from ..agents.grail import GrailSystem, UtilitySystem
from ..envs.compiled import light, move
from ..envs.kinematic import KinematicWorld
from ..envs.world import World


@njit(cache=True, error_model="numpy")
def _steps(  # type: ignore[no-untyped-def]
    rng, goal, start, steps, softmax, candidates, agent, transitions, memory, world, activated, last
):
    """Steps ``start``, ``start + 1``, ... of a trial of skill ``goal``, until its goal
    lights, the trial's ``steps`` are spent, or another button lights (when the agent
    learns in hindsight). Per step: the action (``UtilitySkills.act``, exploring), the
    world's step (``KinematicWorld.step``), and the transition (``UtilitySystem.observe``).

    ``agent = (wm, skill, traces, hindsight)``: the arguments of ``_act`` and whether to
    stop for hindsight; ``transitions = (inputs, targets, first_row, scale, step_size,
    inverse_scale, context, features)``: the world model's replay arrays, the row of the
    first transition, and the rows ``features`` receives the skill's inputs into;
    ``memory``: the novelty memory; ``world``: the kinematic world's arrays;
    ``activated``: the buttons achieved in this trial, updated in place; ``last``: those
    the last step achieved. Returns the steps taken here and whether the last one lit the
    goal."""
    wm, skill, traces, hindsight = agent
    inputs, targets, first_row, scale, step_size, inverse_scale, context, features = transitions
    wrist, low, high, move_size, positions, offsets, distances, inside, radius, lit, rule = world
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
        _act(
            distances,
            cands,
            lit,
            goals,
            traces,
            wm,
            skill,
            uniforms,
            no_skip,
            predicted,
            actions,
            chosen,
        )
        if chosen[0] < 0:  # no trace yet: the random fallback (UtilitySkills._fallback)
            actions[0] = cands[0, rng.integers(0, candidates)]
        action = actions[0].copy()
        before[:] = distances[0]
        lit_before[:] = lit[0]
        move(
            actions,
            wrist,
            low,
            high,
            move_size,
            positions,
            offsets,
            distances,
            inside,
            radius,
            pressed,
        )
        light(pressed, lit, rule, now)
        others = False
        for i in range(n):
            activated[i] = activated[i] or now[0, i]
            last[i] = now[0, i]
            others = others or (now[0, i] and i != goal)
        row = (first_row + taken) % capacity
        _observe(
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


def runs(agent: Agent, world: World, goal: int) -> bool:
    """Whether :func:`trial` runs this training trial exactly: a built-in utility-model
    system (its ``act`` and ``observe`` neither overridden nor replaced, not behind a process
    boundary), one kinematic world, and a skill with a trace or the random fallback (the
    novelty fallback's sums are NumPy's, in Python)."""
    if not isinstance(agent, UtilitySystem) or type(world) is not KinematicWorld:
        return False
    kind = type(agent)
    return (
        kind.act is UtilitySystem.act
        and kind.observe is GrailSystem.observe
        and kind._observe_skill is UtilitySystem._observe_skill
        and not {"act", "observe"} & vars(agent).keys()  # nor replaced on the instance
        and world.batch_size == 1
        and (agent.skills.pos_size[goal] > 0 or agent.skills.params.fallback == "random")
    )


def trial(agent: UtilitySystem, world: KinematicWorld, goal: int, steps: int) -> tuple[int, bool]:
    """Run a training trial of ``goal`` (at most ``steps`` control steps, until the goal
    lights) as ``UnitRun.train_epoch``'s loop would; returns the steps taken and whether
    the goal lit. Only when :func:`runs` says so."""
    skills, model = agent.skills, agent.world_model
    p = skills.params
    wm = (*model.net.params, model.params.distance_scale, model.step_size)
    skill = (*skills.nets.params, 1.0 / p.distance_scale, skills.context, p.temperature)
    compiled_agent = (wm, skill, skills.pos_size, p.hindsight)
    memory = (skills.seen, skills.seen_writes, skills.seen_size)
    softmax = p.selection == "softmax"
    width = 2 * skills.n if skills.context else skills.n
    last = np.zeros(skills.n, dtype=bool)
    t, success = 0, False
    while t < steps and not success:
        world_arrays = (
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
        agent._inputs.extend(features[:taken])
        if p.hindsight and taken:  # as UtilitySystem._observe_skill, after the last step
            others = last.copy()
            others[goal] = False  # the running skill learns at the end of its trial
            for b in np.flatnonzero(others):
                skills.learn(int(b), np.array(agent._inputs), True, agent.rng)
    return t, bool(success)
