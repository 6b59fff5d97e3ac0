"""Speed and tracking of the robosuite backend against stock robosuite.

``bench_robosuite`` steps our Baxter button world and robosuite's stock ``Lift`` with Baxter
(OSC_POSITION on both arms) through the same action sequence, at the same control frequency
and physics timestep, in the same process, and reports control steps per second and how
closely each right wrist follows the commanded displacements.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

HOLD = 4  # control steps each action of the benchmark sequence is held for


def _action_sequence(home: np.ndarray, steps: int, step_size: float, seed: int) -> np.ndarray:
    """Reach-like segments: a random action held for ``HOLD`` steps, pulled back towards
    ``home`` so that the wrist stays in the air above the table (up to 5 cm per axis)."""
    rng = np.random.default_rng(seed)
    wrist = np.array(home, dtype=float)
    actions = np.empty((steps, 3))
    for t in range(steps):
        if t % HOLD == 0:
            pull = (home - wrist) / step_size / HOLD
            action = np.clip(rng.uniform(-1.0, 1.0, 3) + pull, -1.0, 1.0)
        actions[t] = action
        wrist += action * step_size
    return actions


def _run(
    step: Any, eef: Any, actions: np.ndarray, commands: np.ndarray, step_size: float
) -> tuple[float, float, float]:
    """Time ``step`` over ``actions``: ``(steps/s, mean, max tracking error in metres)``, the
    error of a step being ``|achieved - commanded|`` wrist displacement (``commands`` are the
    right-arm parts of the actions)."""
    errors = np.empty(len(actions))
    start = time.perf_counter()
    for t, action in enumerate(actions):
        before = eef()
        step(action)
        errors[t] = np.linalg.norm(eef() - before - commands[t] * step_size)
    elapsed = time.perf_counter() - start
    return len(actions) / elapsed, float(errors.mean()), float(errors.max())


def bench_robosuite(steps: int = 300, seed: int = 0) -> dict[str, Any]:
    """Control steps/s and tracking error of our env and of stock robosuite, same run.

    Ours is :class:`~hgrail_bench.envs.baxter.BaxterWorld` stepped through the ``World``
    interface (perception and contact detection included). Stock is
    ``suite.make("Lift", robots="Baxter")`` with robosuite's OSC_POSITION part config on both
    arms (world-frame deltas, so that one action means the same displacement in both; the
    frame does not change its cost), no rendering, zero action for the left arm and grippers.
    The tracking error of a step is ``|achieved - commanded|`` of the right wrist's
    displacement.

    :param steps: control steps timed in each env (after 10 warm-up steps).
    :param seed: seed of the action sequence.
    :return: ``ours_steps_per_s``, ``stock_steps_per_s``, ``ratio``, ``ours_tracking_error_m``,
        ``stock_tracking_error_m`` (means; ``*_max_m`` maxima), ``raw_mujoco_steps_per_s``
        (bare ``mj_step`` of our scene, the ceiling), ``control_freq``, ``timestep``, ``steps``.
    """
    import mujoco
    import robosuite as suite

    from hgrail_bench.envs import ButtonTask
    from hgrail_bench.envs.baxter import BaxterWorld, osc_position_config

    task = ButtonTask.default()
    world = BaxterWorld(task)
    env = world.env
    stock = suite.make(
        "Lift",
        robots="Baxter",
        controller_configs=osc_position_config("world"),
        has_renderer=False,
        has_offscreen_renderer=False,
        use_camera_obs=False,
        ignore_done=True,
        control_freq=env.control_freq,
    )
    if stock.model_timestep != env.model_timestep or stock.control_freq != env.control_freq:
        raise RuntimeError("the two envs must share the physics timestep and control frequency")
    step_size = task.step_size
    actions = _action_sequence(np.asarray(task.home), steps + 10, step_size, seed)
    # Stock's action: right-arm delta, left-arm delta, right and left gripper.
    stock_actions = np.zeros((len(actions), stock.action_dim))
    stock_actions[:, :3] = actions
    stock_site = stock.sim.model.site_name2id(
        stock.robots[0].gripper["right"].important_sites["grip_site"]
    )

    def stock_eef() -> np.ndarray:
        return np.array(stock.sim.data.site_xpos[stock_site])

    def ours_step(action: np.ndarray) -> None:
        world.step(action[None])

    results: dict[str, Any] = {"steps": steps, "control_freq": env.control_freq}
    results["timestep"] = env.model_timestep
    runs = (
        ("ours", ours_step, env.eef_pos, actions, world.reset),
        ("stock", stock.step, stock_eef, stock_actions, stock.reset),
    )
    for name, step, eef, acts, reset in runs:
        reset()
        for action in acts[:10]:  # warm-up: compiled kernels, caches
            step(action)
        reset()
        rate, mean, worst = _run(step, eef, acts[10:], actions[10:], step_size)
        results[f"{name}_steps_per_s"] = rate
        results[f"{name}_tracking_error_m"] = mean
        results[f"{name}_tracking_error_max_m"] = worst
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
    world.close()
    stock.close()
    return results


if __name__ == "__main__":
    import json

    print(json.dumps(bench_robosuite(), indent=2))
