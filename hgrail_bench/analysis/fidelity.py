"""How closely the kinematic twin follows the robot: the same action sequences on both.

Every sequence starts from a reset world (wrist home, buttons off) and is replayed open loop
on both backends. Three families, one trial (``protocol.trial_steps``, 70) each:

- ``random``: reach-like segments (a random action held for a few steps, pulled back towards
  home), the bench's tracking sequence;
- ``reach``: scripted reaches computed on the twin, visiting every cap in turn (straight to the
  cap, lift off after its press, on to the next), one sequence per starting cap;
- ``sweep``: random horizontal moves with the wrist at the caps' height (:func:`low_sweeps`),
  what a skill does going from cap to cap without lifting: there the robot's fingers, wider
  than the twin's point wrist, can touch a cap they pass beside.

and four wider families, sequences the bench's three do not resemble (steered closed loop on
the twin, straight at a target point at full speed), so that the figures predict what other
agents' sequences give:

- ``switch``: straight reaches at random caps whose target switches after 1 to 8 steps, often
  before the cap is reached;
- ``directions``: presses from every direction: to a point 10 cm from a cap along a random
  direction of the upper half-sphere, then straight into the cap;
- ``idle``: a press, then a long rest on the cap, a lift and a rest in the air;
- ``corners``: the workspace's corners, each followed by a cap.

Per step the gap is the distance between the two wrists; presses are compared as events
``(step, button)``: an event agrees when the other backend has a press of the same button
within one step. Presses are read under the graph without preconditions, where every press
lights its button, so they do not depend on what is lit.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from ..envs.kinematic import KinematicWorld
from ..envs.task import ButtonTask, Graph, Schedule
from ..envs.world import World

HOLD = 4  # control steps each random action is held for
SWEEP_HEIGHT = 0.0  # metres above the caps' centres that low sweeps hold the wrist at
SWEEP_SEED_OFFSET = 1000  # low sweeps draw from other seeds than the random family
LIFT_STEPS = 2  # steps straight up after a scripted press
WIDE_SEED_OFFSET = 2000  # the wider families draw from other seeds again, 100 apart
SWITCH_STEPS = (1, 8)  # the switch family's least and most steps at one target
LEG_STEPS = 7  # steps at each point of the directions and corners families
APPROACH_M = 0.10  # the directions family's start, metres from the cap's centre
IDLE_PHASES = (10, 18, 3)  # the idle family: to a cap, resting on it, up; then in the air


def reach_like_actions(home: np.ndarray, steps: int, step_size: float, seed: int) -> np.ndarray:
    """Reach-like segments: a random action held for ``HOLD`` steps, pulled back towards
    ``home`` so that the wrist stays in the air above the table (up to 5 cm per axis)."""
    rng = np.random.default_rng(seed)
    wrist = np.array(home, dtype=float)
    actions = np.empty((steps, 3))
    action = np.zeros(3)
    for t in range(steps):
        if t % HOLD == 0:
            pull = (home - wrist) / step_size / HOLD
            action = np.clip(rng.uniform(-1.0, 1.0, 3) + pull, -1.0, 1.0)
        actions[t] = action
        wrist += action * step_size
    return actions


def low_sweeps(task: ButtonTask, steps: int, seed: int) -> np.ndarray:
    """Random horizontal moves (each held for ``HOLD`` steps, pulled gently back towards
    home) with the wrist steered, at every step, to ``SWEEP_HEIGHT`` above the caps' mean
    centre height (clipped to the workspace: its floor is the caps' height)."""
    rng = np.random.default_rng(seed)
    low, high = np.asarray(task.workspace_low), np.asarray(task.workspace_high)
    height = float(np.mean(np.asarray(task.positions)[:, 2])) + SWEEP_HEIGHT
    home = np.asarray(task.home, dtype=float)
    wrist = home.copy()
    actions = np.empty((steps, 3))
    action = np.zeros(3)
    for t in range(steps):
        if t % HOLD == 0:
            pull = (home[:2] - wrist[:2]) / task.step_size / (2 * HOLD)
            action = rng.uniform(-1.0, 1.0, 3)
            action[:2] = np.clip(action[:2] + pull, -1.0, 1.0)
        action[2] = np.clip((height - wrist[2]) / task.step_size, -1.0, 1.0)
        actions[t] = action
        wrist = np.clip(wrist + action * task.step_size, low, high)
    return actions


def scripted_reaches(task: ButtonTask, first: int, steps: int) -> np.ndarray:
    """Actions that visit every cap from ``first`` on, computed closed loop on the twin:
    straight to the cap's centre until it is pressed, then ``LIFT_STEPS`` straight up."""
    twin = KinematicWorld(_press_task(task))
    perception = twin.reset()
    actions = np.zeros((steps, 3))
    goal, lifting = first, 0
    for t in range(steps):
        if lifting:
            action = np.array([0.0, 0.0, 1.0])
            lifting -= 1
        else:
            action = np.clip(perception.offsets[0, goal] / task.step_size, -1.0, 1.0)
        actions[t] = action
        perception, activated = twin.step(action[None])
        if activated[0, goal]:
            goal, lifting = (goal + 1) % task.n, LIFT_STEPS
    return actions


def _steered(task: ButtonTask, targets: list[np.ndarray | None], steps: int) -> np.ndarray:
    """Actions, computed closed loop on the twin, that move the wrist straight at
    ``targets[t]`` at full speed (``None``: stand still)."""
    twin = KinematicWorld(_press_task(task))
    wrist = twin.reset().wrist[0]
    actions = np.zeros((steps, 3))
    for t in range(steps):
        if (target := targets[t]) is not None:
            actions[t] = np.clip((target - wrist) / task.step_size, -1.0, 1.0)
        wrist = twin.step(actions[t][None])[0].wrist[0]
    return actions


def switching_reaches(task: ButtonTask, steps: int, seed: int) -> np.ndarray:
    """Straight reaches at random caps, the target switched after a random number of steps
    in ``SWITCH_STEPS``."""
    rng = np.random.default_rng(seed)
    caps = np.asarray(task.positions, dtype=float)
    targets: list[np.ndarray | None] = []
    while len(targets) < steps:
        least, most = SWITCH_STEPS
        targets += [caps[rng.integers(task.n)]] * int(rng.integers(least, most + 1))
    return _steered(task, targets[:steps], steps)


def presses_from_directions(task: ButtonTask, steps: int, seed: int) -> np.ndarray:
    """Presses from every direction: ``LEG_STEPS`` to a point ``APPROACH_M`` from a random
    cap along a random direction of the upper half-sphere (clipped to the workspace), then
    ``LEG_STEPS`` straight into the cap."""
    rng = np.random.default_rng(seed)
    low, high = np.asarray(task.workspace_low), np.asarray(task.workspace_high)
    caps = np.asarray(task.positions, dtype=float)
    targets: list[np.ndarray | None] = []
    while len(targets) < steps:
        cap = caps[rng.integers(task.n)]
        azimuth, elevation = rng.uniform(0.0, 2 * np.pi), rng.uniform(0.0, np.pi / 2)
        across = np.cos(elevation)
        direction = np.array(
            [np.cos(azimuth) * across, np.sin(azimuth) * across, np.sin(elevation)]
        )
        targets += [np.clip(cap + APPROACH_M * direction, low, high)] * LEG_STEPS
        targets += [cap] * LEG_STEPS
    return _steered(task, targets[:steps], steps)


def idle_presses(task: ButtonTask, steps: int, seed: int) -> np.ndarray:
    """A press and long idle stretches: to a random cap, resting on it, straight up by
    ``APPROACH_M``, resting in the air (``IDLE_PHASES`` steps each but the last, which
    fills the rest of ``steps // 2``)."""
    rng = np.random.default_rng(seed)
    caps = np.asarray(task.positions, dtype=float)
    to_cap, on_cap, up = IDLE_PHASES
    targets: list[np.ndarray | None] = []
    while len(targets) < steps:
        cap = caps[rng.integers(task.n)]
        targets += [cap] * to_cap + [None] * on_cap
        targets += [cap + np.array([0.0, 0.0, APPROACH_M])] * up
        targets += [None] * max(0, steps // 2 - to_cap - on_cap - up)
    return _steered(task, targets[:steps], steps)


def corner_visits(task: ButtonTask, steps: int, seed: int) -> np.ndarray:
    """A random corner of the workspace box, then a random cap, ``LEG_STEPS`` each."""
    rng = np.random.default_rng(seed)
    low, high = np.asarray(task.workspace_low), np.asarray(task.workspace_high)
    caps = np.asarray(task.positions, dtype=float)
    targets: list[np.ndarray | None] = []
    while len(targets) < steps:
        corner = np.where(rng.integers(0, 2, 3).astype(bool), high, low)
        targets += [corner] * LEG_STEPS + [caps[rng.integers(task.n)]] * LEG_STEPS
    return _steered(task, targets[:steps], steps)


#: the wider families, by name: ``(task, steps, seed) -> actions``
WIDE_FAMILIES = {
    "switch": switching_reaches,
    "directions": presses_from_directions,
    "idle": idle_presses,
    "corners": corner_visits,
}


def _press_task(task: ButtonTask) -> ButtonTask:
    """The task under the graph without preconditions: every press lights its button."""
    free = Graph.from_mapping(task.names, {name: [] for name in task.names})
    return replace(task, schedule=Schedule(((0, free),)))


def _replay(world: World, actions: np.ndarray) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Wrist positions after each step and the press events ``(step, button)``."""
    world.reset()
    wrists = np.empty((len(actions), 3))
    events: list[tuple[int, int]] = []
    for t, action in enumerate(actions):
        perception, activated = world.step(action[None])
        wrists[t] = perception.wrist[0]
        events.extend((t, int(b)) for b in np.flatnonzero(activated[0]))
    return wrists, events


def _matched(events: list[tuple[int, int]], other: list[tuple[int, int]]) -> int:
    """Events of ``events`` with a press of the same button in ``other`` within one step
    (each event of ``other`` matched at most once)."""
    free = list(other)
    count = 0
    for step, button in events:
        for k, (other_step, other_button) in enumerate(free):
            if other_button == button and abs(other_step - step) <= 1:
                count += 1
                del free[k]
                break
    return count


def sequences(
    task: ButtonTask, steps: int, random_trials: int, seed: int, wide_trials: int = 0
) -> dict[str, list]:
    """The benchmark's action sequences, by family (``wide_trials`` of each wider one)."""
    home = np.asarray(task.home, dtype=float)
    wide = {
        name: [make(task, steps, seed + WIDE_SEED_OFFSET + 100 * i + k) for k in range(wide_trials)]
        for i, (name, make) in enumerate(WIDE_FAMILIES.items())
    }
    return {
        "random": [
            reach_like_actions(home, steps, task.step_size, seed + k) for k in range(random_trials)
        ],
        "reach": [scripted_reaches(task, b, steps) for b in range(task.n)],
        "sweep": [
            low_sweeps(task, steps, seed + SWEEP_SEED_OFFSET + k) for k in range(random_trials)
        ],
        **(wide if wide_trials else {}),
    }


def twin_fidelity(
    task: ButtonTask,
    robot: World,
    steps: int = 70,
    random_trials: int = 6,
    seed: int = 0,
    wide_trials: int = 12,
) -> dict[str, Any]:
    """Wrist gap (metres) and press agreement between the twin and ``robot``.

    :param task: the task both worlds were built from (its graph is ignored: see above).
    :param robot: the world measured against the twin (built from ``task``; its graph is
        replaced by the graph without preconditions for the measurement).
    :param steps: steps per sequence (one protocol trial).
    :param random_trials: number of random sequences, and of low sweeps.
    :param seed: seed of the first random sequence.
    :param wide_trials: number of sequences of each wider family (0: the three only).
    :return: ``wrist_gap_mean_m``, ``wrist_gap_max_m``, ``press_agreement`` (agreeing events
        of both backends over all events; 1 when neither pressed), ``twin_presses``,
        ``robot_presses``, the same per family under ``families`` and pooled over the wider
        families under ``wide`` (when measured), and ``steps``.
    """
    free = _press_task(task)
    twin = KinematicWorld(free)
    robot.set_graph(free.schedule.graph_at(0))
    families: dict[str, Any] = {}
    all_gaps, counts = [], np.zeros(3, dtype=int)  # matched, twin events, robot events
    wide_gaps, wide_counts = [], np.zeros(3, dtype=int)
    for family, runs in sequences(task, steps, random_trials, seed, wide_trials).items():
        gaps, family_counts = [], np.zeros(3, dtype=int)
        for actions in runs:
            twin_wrists, twin_events = _replay(twin, actions)
            robot_wrists, robot_events = _replay(robot, actions)
            gaps.append(np.linalg.norm(robot_wrists - twin_wrists, axis=1))
            matched = _matched(twin_events, robot_events) + _matched(robot_events, twin_events)
            family_counts += (matched, len(twin_events), len(robot_events))
        families[family] = _summary(np.concatenate(gaps), family_counts)
        all_gaps.extend(gaps)
        counts += family_counts
        if family in WIDE_FAMILIES:
            wide_gaps.extend(gaps)
            wide_counts += family_counts
    robot.set_graph(task.schedule.graph_at(0))
    pooled = {**_summary(np.concatenate(all_gaps), counts), "families": families}
    if wide_gaps:
        pooled["wide"] = _summary(np.concatenate(wide_gaps), wide_counts)
    return {**pooled, "steps": steps}


def _summary(gaps: np.ndarray, counts: np.ndarray) -> dict[str, Any]:
    matched, twin_events, robot_events = (int(c) for c in counts)
    total = twin_events + robot_events
    return {
        "wrist_gap_mean_m": float(gaps.mean()),
        "wrist_gap_max_m": float(gaps.max()),
        "press_agreement": matched / total if total else 1.0,
        "twin_presses": twin_events,
        "robot_presses": robot_events,
    }
