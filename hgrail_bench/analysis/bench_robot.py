"""Speed and tracking of the robosuite backend against stock robosuite.

``bench_robosuite`` steps our Baxter button world and robosuite's stock ``Lift`` with Baxter
(OSC_POSITION on both arms) through the same action sequence, at the same control frequency
and physics timestep, in the same process, and reports control steps per second and how
closely each right wrist follows the commanded displacements.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from ..envs.calibration import backend_calibration
from ..harness.progress import Progress
from .bench import reference_rates, relative_rates


@contextlib.contextmanager
def stock_nullspace_gain(gain: float) -> Iterator[None]:
    """robosuite's OSC calls ``nullspace_torques`` with its fixed posture gain (10); within
    this block it uses ``gain``, so that stock runs with the same settings as ours."""
    # robosuite is slow to import: only on the robot's bench
    from robosuite.controllers.parts.arm import osc

    original = osc.nullspace_torques

    def with_gain(*args: Any, **kwargs: Any) -> np.ndarray:
        return original(*args, **{**kwargs, "joint_kp": gain})

    osc.nullspace_torques = with_gain
    try:
        yield
    finally:
        osc.nullspace_torques = original


def commanded_targets(
    start: np.ndarray, actions: np.ndarray, step_size: float, low: np.ndarray, high: np.ndarray
) -> np.ndarray:
    """``(steps + 1, 3)``: the commanded wrist positions, the actions integrated from ``start``
    and clipped to the workspace, as the twin's wrist and the robot's ``target`` goal are."""
    targets = np.empty((len(actions) + 1, 3))
    targets[0] = start
    for t, action in enumerate(actions):
        targets[t + 1] = np.clip(targets[t] + np.clip(action, -1, 1) * step_size, low, high)
    return targets


def _run(step: Any, eef: Any, actions: np.ndarray, commands: np.ndarray) -> tuple[float, ...]:
    """Time ``step`` over ``actions``: ``(steps/s, mean, max tracking error in metres)``, the
    error of a step being ``|achieved - commanded|`` wrist displacement (``commands`` are the
    ``(steps, 3)`` commanded displacements)."""
    errors = np.empty(len(actions))
    start = time.perf_counter()
    for t, action in enumerate(actions):
        before = eef()
        step(action)
        errors[t] = np.linalg.norm(eef() - before - commands[t])
    elapsed = time.perf_counter() - start
    return len(actions) / elapsed, float(errors.mean()), float(errors.max())


def _calibration(release_steps: int, official: int) -> str:
    """The name of the robot's calibration under the press rule ``release_steps``: the
    official one's, or a candidate's named as such."""
    name = backend_calibration("robosuite")
    if release_steps == official:
        return name
    return f"{name} with release_steps={release_steps} (a candidate)"


def bench_robosuite(
    steps: int = 300,
    seed: int = 0,
    fidelity: bool = True,
    progress: Progress | None = None,
    release_steps: int | None = None,
) -> dict[str, Any]:
    """Control steps/s and tracking error of our env and of stock robosuite, same run, same
    controller settings; and the twin's fidelity to our robot.

    Ours is :class:`~hgrail_bench.envs.baxter.BaxterWorld` stepped through the ``World``
    interface (perception and contact detection included), with the benchmark's
    :class:`~hgrail_bench.envs.baxter.ArmControl`. Stock is ``suite.make("Lift",
    robots="Baxter")`` with robosuite's OSC_POSITION part config on both arms set the same
    way (gains, ``absolute`` goals in the world frame, linear interpolation, control
    frequency, and the nullspace gain through :func:`stock_nullspace_gain`), no rendering,
    the left arm's goal at its start. Both get the same commanded wrist displacements (reach-
    like segments, :func:`~hgrail_bench.analysis.fidelity.reach_like_actions`, integrated and
    clipped to the workspace from our home); the tracking error of a step is
    ``|achieved - commanded|`` of the right wrist's displacement.

    :param steps: control steps timed in each env (after 10 warm-up steps).
    :param seed: seed of the action sequence.
    :param fidelity: also measure the twin against our robot
        (:func:`~hgrail_bench.analysis.fidelity.twin_fidelity`).
    :param release_steps: the robot's press rule
        (:class:`~hgrail_bench.envs.baxter.BaxterWorld`); ``None``: the official
        calibration's. Another value is a candidate calibration, named as such in
        ``calibration``.
    :return: ``ours_steps_per_s``, ``stock_steps_per_s``, ``ratio``, ``ours_tracking_error_m``,
        ``stock_tracking_error_m`` (means; ``*_max_m`` maxima), ``raw_mujoco_steps_per_s``
        (bare ``mj_step`` of our scene, the ceiling), ``control``, ``timestep``, ``steps``,
        and ``fidelity``.
    """
    progress = progress or Progress("bench", 3 + fidelity, "timings", show=False)
    # The robot backend first: it decides which GL library (none) mujoco loads.
    from hgrail_bench.envs.baxter import RELEASE_STEPS, BaxterWorld, osc_position_config  # isort: skip
    import mujoco
    import robosuite as suite

    from hgrail_bench.analysis.fidelity import reach_like_actions, twin_fidelity
    from hgrail_bench.envs import ButtonTask

    task = ButtonTask.default()
    world = BaxterWorld(task, release_steps=release_steps or RELEASE_STEPS)
    env = world.env
    control = env.control
    with stock_nullspace_gain(control.nullspace_kp):
        stock = suite.make(
            "Lift",
            robots="Baxter",
            controller_configs=osc_position_config(control),
            has_renderer=False,
            has_offscreen_renderer=False,
            use_camera_obs=False,
            ignore_done=True,
            control_freq=control.control_freq,
        )
    if stock.model_timestep != env.model_timestep or stock.control_freq != env.control_freq:
        raise RuntimeError("the two envs must share the physics timestep and control frequency")
    home = np.asarray(task.home, dtype=float)
    actions = reach_like_actions(home, steps + 10, task.step_size, seed)
    low, high = task.workspace_low, task.workspace_high
    commands = np.diff(commanded_targets(home, actions, task.step_size, low, high), axis=0)
    site = stock.sim.model.site_name2id(
        stock.robots[0].gripper["right"].important_sites["grip_site"]
    )
    left_site = stock.sim.model.site_name2id(
        stock.robots[0].gripper["left"].important_sites["grip_site"]
    )

    def stock_eef() -> np.ndarray:
        return np.array(stock.sim.data.site_xpos[site])

    stock_state: dict[str, np.ndarray] = {}

    def stock_reset() -> None:
        stock.reset()
        stock_state["target"] = stock_eef()
        stock_state["left"] = np.array(stock.sim.data.site_xpos[left_site])
        stock_state["t"] = np.zeros(1, dtype=int)

    def stock_step(action: np.ndarray) -> None:
        # Stock's action: right arm, left arm, right and left gripper. Absolute goals: the
        # right arm's is the start plus the commanded displacements so far.
        t = int(stock_state["t"][0])
        stock_state["target"] = stock_state["target"] + commands[t]
        stock_state["t"][0] = t + 1
        full = np.zeros(stock.action_dim)
        if control.goal == "target":
            full[:3], full[3:6] = stock_state["target"], stock_state["left"]
        else:
            full[:3] = commands[t] / task.step_size
        stock.step(full)

    def ours_step(action: np.ndarray) -> None:
        world.step(action[None])

    results: dict[str, Any] = {"steps": steps, "control": dataclasses.asdict(control)}
    results["timestep"] = env.model_timestep
    with stock_nullspace_gain(control.nullspace_kp):
        runs = (
            ("ours", ours_step, env.eef_pos, world.reset),
            ("stock", stock_step, stock_eef, stock_reset),
        )
        for name, step, eef, reset in runs:
            reset()
            for action in actions[:10]:  # warm-up: compiled kernels, caches
                step(action)
            reset()
            if name == "stock":  # the warm-up's commands: the timed run starts again at 0
                stock_state["t"][0] = 0
            rate, mean, worst = _run(step, eef, actions[:steps], commands[:steps])
            results[f"{name}_steps_per_s"] = rate
            results[f"{name}_tracking_error_m"] = mean
            results[f"{name}_tracking_error_max_m"] = worst
            progress.advance(f"{name} env")
    results["ratio"] = results["ours_steps_per_s"] / results["stock_steps_per_s"]
    m, d = env.sim.model._model, env.sim.data._data
    substeps = round(env.control_timestep / env.model_timestep)
    # The ceiling: bare physics of our scene from home, the arms held by constant gravity
    # torques (without them the arm falls on the table and the contacts slow MuJoCo down).
    world.reset()
    arm = np.asarray(env.robots[0].joint_indexes)
    d.ctrl[: len(arm)] = d.qfrc_bias[arm]
    start = time.perf_counter()
    for _ in range(steps * substeps // 4):
        mujoco.mj_step(m, d)
    results["raw_mujoco_steps_per_s"] = (steps // 4) / (time.perf_counter() - start)
    progress.advance("raw MuJoCo")
    results["calibration"] = _calibration(world.release_steps, RELEASE_STEPS)
    if fidelity:
        results["fidelity"] = twin_fidelity(task, world)
        progress.advance("twin fidelity")
    world.close()
    stock.close()

    results["reference"] = reference = reference_rates()  # so that runs on other days compare
    rates = {key: results[key] for key in ("ours_steps_per_s", "stock_steps_per_s")}
    results["relative"] = relative_rates(rates, reference)
    return results


if __name__ == "__main__":
    import json

    print(json.dumps(bench_robosuite(), indent=2))
