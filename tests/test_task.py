"""Preconditions, graphs and schedules: the task logic both backends share."""

from __future__ import annotations

import numpy as np
import pytest

from hgrail_bench.envs import KinematicWorld
from hgrail_bench.envs.task import (
    PRESET_GRAPHS,
    ButtonTask,
    Graph,
    GraphError,
    Schedule,
    apply_presses,
)

NAMES = ("red", "green", "blue", "cyan", "yellow", "magenta")


def g1() -> Graph:
    return Graph.from_mapping(NAMES, PRESET_GRAPHS["G1"])


def test_press_lights_only_with_preconditions_lit() -> None:
    graph = g1()
    lit = np.zeros(6, dtype=bool)
    press_green = np.eye(6, dtype=bool)[1]
    assert not apply_presses(lit, press_green, graph.preconditions).any()
    lit[0] = True  # red lit: green may light
    assert apply_presses(lit, press_green, graph.preconditions).tolist() == press_green.tolist()


def test_press_of_a_lit_button_achieves_it_again() -> None:
    lit = np.array([True, False, False, False, False, False])
    press_red = np.eye(6, dtype=bool)[0]
    assert apply_presses(lit, press_red, g1().preconditions)[0]


def test_apply_presses_is_batched() -> None:
    lit = np.array([[False] * 6, [True] + [False] * 5])
    pressed = np.array([[False, True, False, False, False, False]] * 2)
    assert apply_presses(lit, pressed, g1().preconditions)[:, 1].tolist() == [False, True]


@pytest.mark.parametrize("graph", ["G1", "G2", "independent", "chain"])
def test_apply_presses_is_the_precondition_rule_on_every_state(graph: str) -> None:
    """Every lit state and every set of presses of six buttons (exhaustive), batched: a
    press achieves its button exactly when each of its preconditions is lit."""
    mapping = (
        {name: list(NAMES[:i]) for i, name in enumerate(NAMES)}
        if graph == "chain"
        else PRESET_GRAPHS[graph]
    )
    pre = Graph.from_mapping(NAMES, mapping).preconditions
    states = ((np.arange(64)[:, None] >> np.arange(6)) & 1).astype(bool)
    lit = np.repeat(states, 64, axis=0)
    pressed = np.tile(states, (64, 1))
    expected = pressed & np.array([[lit[k, pre[b]].all() for b in range(6)] for k in range(4096)])
    assert apply_presses(lit, pressed, pre).tolist() == expected.tolist()
    assert apply_presses(lit.reshape(64, 64, 6), pressed.reshape(64, 64, 6), pre).tolist() == (
        expected.reshape(64, 64, 6).tolist()
    )
    assert apply_presses(lit[5], pressed[5], pre).tolist() == expected[5].tolist()


def test_ancestors_and_order() -> None:
    graph = g1()
    assert graph.ancestors()[3].tolist() == [True, True, True, False, False, False]
    order = graph.order()
    assert order.index(0) < order.index(1) < order.index(2) < order.index(3)
    assert order.index(4) < order.index(5)
    assert ("blue", "cyan") in graph.edges() and len(graph.edges()) == 4


@pytest.mark.parametrize(
    ("mapping", "message"),
    [
        ({"red": ["green"], "green": ["red"]}, "cyclic"),
        ({"red": ["purple"]}, "unknown button 'purple'"),
        ({"purple": []}, "unknown button 'purple'"),
        ({"red": ["red"]}, "its own precondition"),
    ],
)
def test_bad_graphs_are_refused(mapping: dict[str, list[str]], message: str) -> None:
    with pytest.raises(GraphError, match=message):
        Graph.from_mapping(NAMES, mapping)


def test_schedule_changes_the_graph_in_force() -> None:
    first = g1()
    second = Graph.from_mapping(NAMES, PRESET_GRAPHS["G2"])
    schedule = Schedule(((0, first), (10, second)))
    assert schedule.graph_at(9) is first
    assert schedule.graph_at(10) is second
    assert schedule.change_epochs == [10]
    with pytest.raises(GraphError):
        Schedule(((0, first), (0, second)))


def test_kinematic_presses_follow_the_graph_and_reset_rules() -> None:
    task = ButtonTask.default("G1")
    world = KinematicWorld(task, 1)
    world.reset()

    def go_to(button: int) -> np.ndarray:
        activated = np.zeros((1, task.n), dtype=bool)
        for _ in range(20):
            offset = task.positions[button] - world.wrist[0]
            if np.linalg.norm(offset) < 1e-9:
                break
            _, act = world.step(np.clip(offset / task.step_size, -1, 1)[None])
            activated |= act
        return activated[0]

    assert not go_to(1).any()  # green before red: nothing lights
    assert not world.lit.any()
    assert go_to(0)[0]  # red
    assert go_to(1)[1]  # green, now that red is lit
    world.step(np.zeros((1, 3)))  # resting on a cap is not a new press
    assert world.lit[0, :2].all()
    world.reset()
    assert not world.lit.any()
    assert np.allclose(world.wrist[0], task.home)


def test_wrist_is_clipped_to_the_workspace() -> None:
    task = ButtonTask.default()
    world = KinematicWorld(task, 3)
    for _ in range(50):
        world.step(np.full((3, 3), -1.0))
    assert np.allclose(world.wrist, task.workspace_low)
