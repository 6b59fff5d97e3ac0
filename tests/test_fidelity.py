"""The fidelity bench's action sequences, on the twin alone (the robot's figures are in
``tests/test_baxter.py``): the wider families do what their names say, and the pooling."""

from __future__ import annotations

import numpy as np
import pytest

from hgrail_bench.analysis.fidelity import (
    APPROACH_M,
    IDLE_PHASES,
    WIDE_FAMILIES,
    _press_task,
    _replay,
    sequences,
    twin_fidelity,
)
from hgrail_bench.envs import ButtonTask
from hgrail_bench.envs.kinematic import KinematicWorld

STEPS = 70


@pytest.fixture(scope="module")
def task() -> ButtonTask:
    return ButtonTask.default()


@pytest.fixture(scope="module")
def families(task: ButtonTask) -> dict[str, list[np.ndarray]]:
    return sequences(task, STEPS, random_trials=2, seed=0, wide_trials=4)


def _wrists(task: ButtonTask, actions: np.ndarray) -> tuple[np.ndarray, list[tuple[int, int]]]:
    return _replay(KinematicWorld(_press_task(task)), actions)


def test_the_wider_families_are_measured_beside_the_bench_s_own(
    families: dict[str, list[np.ndarray]], task: ButtonTask
) -> None:
    assert list(families) == ["random", "reach", "sweep", *WIDE_FAMILIES]
    for name in WIDE_FAMILIES:
        assert len(families[name]) == 4
        for actions in families[name]:
            assert actions.shape == (STEPS, 3)
            assert np.abs(actions).max() <= 1.0
            assert _wrists(task, actions)[1], name  # every sequence presses on the twin
    assert list(sequences(task, STEPS, 2, 0)) == ["random", "reach", "sweep"]  # none asked


def test_switching_reaches_change_target_in_full_flight(
    families: dict[str, list[np.ndarray]],
) -> None:
    switches = 0
    for actions in families["switch"]:
        before, after = actions[:-1], actions[1:]
        full_speed = (np.abs(before).max(axis=1) == 1.0) & (np.abs(after).max(axis=1) == 1.0)
        # full speed in both steps: neither norm is 0
        norms = np.maximum(np.linalg.norm(before, axis=1) * np.linalg.norm(after, axis=1), 1.0)
        cosine = np.einsum("tk,tk->t", before, after) / norms
        switches += int(np.sum(full_speed & (cosine < 0.9)))  # a new heading, still at speed
    assert switches >= 4


def test_presses_come_from_every_direction(
    families: dict[str, list[np.ndarray]], task: ButtonTask
) -> None:
    quadrants, heights = set(), []
    for actions in families["directions"]:
        wrists, events = _wrists(task, actions)
        for step, button in events:
            if step >= 2:
                offset = wrists[step - 2] - task.positions[button]
                quadrants.add((bool(offset[0] > 0), bool(offset[1] > 0)))
                heights.append(offset[2])
    assert len(quadrants) == 4
    assert max(heights) > APPROACH_M / 2 and min(heights) < APPROACH_M / 4


def test_idle_presses_rest_on_the_cap_and_in_the_air(
    families: dict[str, list[np.ndarray]], task: ButtonTask
) -> None:
    for actions in families["idle"]:
        still = np.all(actions == 0.0, axis=1)
        runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], still, [0]]))))[::2]
        assert runs.max() >= IDLE_PHASES[1]
        wrists, events = _wrists(task, actions)
        first = events[0][0]
        resting = wrists[first + 1 : first + IDLE_PHASES[1]]
        assert np.ptp(resting, axis=0).max() < 1e-12  # the wrist rests where it pressed


def test_corner_visits_reach_the_workspace_corners(
    families: dict[str, list[np.ndarray]], task: ButtonTask
) -> None:
    low, high = np.asarray(task.workspace_low), np.asarray(task.workspace_high)
    for actions in families["corners"]:
        wrists, _ = _wrists(task, actions)
        at_bounds = np.isclose(wrists, low) | np.isclose(wrists, high)
        assert at_bounds.all(axis=1).any()


def test_the_twin_against_itself_agrees_in_every_family_and_pooled(task: ButtonTask) -> None:
    result = twin_fidelity(task, KinematicWorld(task), random_trials=2, wide_trials=2)
    assert set(result["families"]) == {"random", "reach", "sweep", *WIDE_FAMILIES}
    for summary in [*result["families"].values(), result["wide"], result]:
        assert summary["wrist_gap_max_m"] == 0.0
        assert summary["press_agreement"] == 1.0
        assert summary["twin_presses"] == summary["robot_presses"]
    wide = sum(result["families"][name]["twin_presses"] for name in WIDE_FAMILIES)
    assert result["wide"]["twin_presses"] == wide > 0
    assert "wide" not in twin_fidelity(task, KinematicWorld(task), 2, wide_trials=0)
