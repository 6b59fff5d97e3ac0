"""The robosuite Baxter backend: construction, Gymnasium checks, presses, colours, pictures."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence

import gymnasium
import numpy as np
import pytest

pytest.importorskip("robosuite")

from hgrail_bench.envs import ButtonTask
from hgrail_bench.envs.baxter import RELEASE_STEPS, BaxterWorld, button_rgba
from hgrail_bench.envs.baxter_osc import LeanOSC

pytestmark = pytest.mark.robosuite


@pytest.fixture(scope="module")
def world() -> Iterator[BaxterWorld]:
    w = BaxterWorld(ButtonTask.default("G1"))
    yield w
    w.close()


def reach(world: BaxterWorld, goal: int, steps: int = 70) -> tuple[bool, bool]:
    """The scripted straight-line reach of the oracle, aiming 1 cm under the button:
    ``(achieved, touched)``."""
    task = world.task
    aim = world.positions[goal] - np.array([0.0, 0.0, 0.01])
    p = world.perceive()
    touched = False
    for _ in range(steps):
        p, activated = world.step(np.clip((aim - p.wrist[0]) / task.step_size, -1, 1))
        touched |= bool(world._touching[goal])
        if activated[0, goal]:
            return True, True
    return False, touched


def cap_rgba(world: BaxterWorld) -> np.ndarray:
    return world.env.sim.model._model.geom_rgba[world.env._cap_geoms].copy()


def dim_rgba(world: BaxterWorld) -> np.ndarray:
    return np.array([button_rgba(name, False) for name in world.task.names])


def test_construction(world: BaxterWorld) -> None:
    p = world.reset()
    np.testing.assert_allclose(p.wrist[0], world.task.home, atol=2e-3)
    assert not p.lit.any()
    np.testing.assert_allclose(
        p.distances[0], np.linalg.norm(world.task.positions - p.wrist[0], axis=1)
    )
    assert world.env.model_timestep == 0.002 and world.env.control_freq == 5
    np.testing.assert_allclose(cap_rgba(world), dim_rgba(world))


def test_oracle_epoch_lights_all_in_order_and_reset_restores_colours(world: BaxterWorld) -> None:
    p = world.reset()
    order = world.graph.order()
    lit_order: list[int] = []
    for _trial in range(8):  # one epoch: K = 8 trials of T = 70 steps
        if p.lit[0].all():
            break
        goal = next(b for b in order if not p.lit[0, b])
        achieved, _ = reach(world, goal)
        p = world.perceive()
        if achieved:
            lit_order.append(goal)
    assert p.lit[0].all()
    assert lit_order == order
    lit_colours = np.array([button_rgba(name, True) for name in world.task.names])
    np.testing.assert_allclose(cap_rgba(world), lit_colours)
    p = world.reset()  # soft reset: model fields survive, the env restores them
    assert not p.lit.any()
    np.testing.assert_allclose(cap_rgba(world), dim_rgba(world))
    np.testing.assert_allclose(p.wrist[0], world.task.home, atol=2e-3)


def test_moved_buttons_are_pressed_where_they_are_now(world: BaxterWorld) -> None:
    """A move puts the button bodies (housing and cap) at the new positions, kept through
    soft resets; perception and presses follow, and moving back restores the scene."""
    task = world.task
    d = world.env.sim.data._data
    housings = [world.env.sim.model.geom_name2id(f"button_{n}_housing") for n in task.names]
    original = d.geom_xpos[world.env._cap_geoms].copy()
    housing_original = d.geom_xpos[housings].copy()
    moved = task.positions.copy()
    moved[[0, 5]] = task.positions[[5, 0]]  # red and magenta swap places
    moved[1] += (0.02, 0.0, 0.01)  # green: aside and 1 cm up
    try:
        world.set_positions(moved)
        p = world.reset()
        shift = moved - task.positions
        np.testing.assert_allclose(d.geom_xpos[world.env._cap_geoms], original + shift, atol=1e-9)
        np.testing.assert_allclose(d.geom_xpos[housings], housing_original + shift, atol=1e-9)
        np.testing.assert_allclose(p.distances[0], np.linalg.norm(moved - p.wrist[0], axis=1))
        assert reach(world, 0) == (True, True)  # red lights at magenta's old place
    finally:
        world.set_positions(task.positions)
        world.reset()
    np.testing.assert_allclose(d.geom_xpos[world.env._cap_geoms], original, atol=1e-9)


def test_press_without_preconditions_leaves_button_off(world: BaxterWorld) -> None:
    world.reset()
    green = world.task.names.index("green")  # needs red
    achieved, touched = reach(world, green, steps=30)
    assert touched and not achieved
    assert not world.lit.any()
    np.testing.assert_allclose(cap_rgba(world), dim_rgba(world))


def test_reset_with_lit_buttons_shows_them(world: BaxterWorld) -> None:
    lit = np.array([True, False, False, False, True, False])
    p = world.reset(lit)
    np.testing.assert_array_equal(p.lit[0], lit)
    assert np.allclose(cap_rgba(world)[0], button_rgba("red", True))
    assert np.allclose(cap_rgba(world)[1], button_rgba("green", False))


def test_lean_osc_matches_robosuite_controller(world: BaxterWorld) -> None:
    """Our compiled torque law equals robosuite's OSC_POSITION with the same settings
    (gains, absolute world-frame goal, nullspace gain) on the same state."""
    import mujoco

    from hgrail_bench.analysis.bench_robot import stock_nullspace_gain

    env = world.env
    control = env.control
    world.reset()
    for action in ([1.0, -0.5, -0.3], [-0.2, 0.8, 0.4], [0.3, 0.3, -1.0]):
        world.step(np.array(action))
    m, d = env.sim.model._model, env.sim.data._data
    mujoco.mj_step1(m, d)  # positions, velocities, inertia of the current state
    robot = env.robots[0]
    ref = robot.part_controllers["right"]  # robosuite's OSC_POSITION, absolute world goals
    ref.update_origin(*robot.composite_controller.get_controller_base_pose("right"))
    ref.interpolator_pos = ref.interpolator_ori = None  # the goal itself, not a ramp to it
    act = robot._ref_actuators_indexes_dict["right"]
    lean = LeanOSC(
        m,
        d,
        env._site,
        ref.qvel_index,
        ref.qpos_index,
        act,
        kp=control.kp,
        damping_ratio=control.damping_ratio,
        nullspace_kp=control.nullspace_kp,
        orientation="achieved",
    )
    lean.q0 = np.array(ref.initial_joint)
    target = env.eef_pos() + np.array([0.03, -0.02, 0.045])
    ref.new_update = True
    ref.set_goal(target)
    with stock_nullspace_gain(control.nullspace_kp):
        expected = np.clip(ref.run_controller(), *m.actuator_ctrlrange[act].T)
    lean.set_target(target)
    np.testing.assert_allclose(np.clip(lean.torques(), lean.low, lean.high), expected, atol=1e-8)
    saved = d.ctrl.copy()
    lean.apply()  # the compiled kernel
    np.testing.assert_allclose(d.ctrl[act], expected, atol=1e-8)
    d.ctrl[:] = saved


def test_the_compiled_controller_calls_no_blas(
    blas_calls: Callable[[str, Sequence[str]], tuple[int, list[str]]],
) -> None:
    """The controller's products are loops in a fixed order, not BLAS (OpenBLAS's SkylakeX
    kernels gave another robot trajectory than its Haswell ones on the same actions), so
    that a robot evaluation re-run on another CPU computes the same bits."""
    setup = """
import numpy as np
from hgrail_bench.envs import ButtonTask
from hgrail_bench.envs.baxter import BaxterWorld  # first: it decides mujoco's GL library
from hgrail_bench.envs import baxter_osc

world = BaxterWorld(ButtonTask.default("G1"))
world.step(np.array([[0.5, -0.5, 0.2]]))
assert baxter_osc._osc_kernel.signatures, "the compiled controller was not used"
"""
    _, found = blas_calls(setup, ["hgrail_bench.envs.baxter_osc"])
    assert found == []


def test_check_env_passes() -> None:
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make("hgrail_bench/BaxterButtons-v0")
    try:
        check_env(env.unwrapped, skip_render_check=True)
        obs, info = env.reset(seed=0)
        assert obs.dtype == np.float32 and env.observation_space.contains(obs)
        obs, _, _, _, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
        assert set(info) >= {"lit", "newly_lit", "activated"}
    finally:
        env.close()


def test_render_frames(world: BaxterWorld) -> None:
    try:
        frame = world.render(size=(96, 128))
    except Exception as error:  # no OSMesa (or no GL at all) on this machine
        pytest.skip(f"offscreen rendering unavailable: {error}")
    assert frame.shape == (96, 128, 3) and frame.dtype == np.uint8
    world.reset()
    frames = [world.render(size=(96, 128))]
    for _ in range(3):
        world.step(np.array([0.0, 1.0, -1.0]))
        frames.append(world.render(size=(96, 128)))
    assert frames[0].std() > 5  # a scene, not a blank buffer
    assert any(not np.array_equal(frames[0], f) for f in frames[1:])  # the arm moved
    dim = world.render(size=(96, 128))
    world.reset(np.ones(world.task.n, dtype=bool))
    assert not np.array_equal(dim, world.render(size=(96, 128)))  # lit colours show


def test_wrist_covers_its_commands_within_the_step(world: BaxterWorld) -> None:
    """The action means the same on both backends: a commanded displacement is achieved
    within its control step (mean error under the 1 cm goal, a fifth of a full command)."""
    from hgrail_bench.analysis.bench_robot import commanded_targets
    from hgrail_bench.analysis.fidelity import reach_like_actions

    task = world.task
    world.reset()
    home = world.env.eef_pos()
    actions = reach_like_actions(home, 24, task.step_size, seed=3)
    commands = np.diff(
        commanded_targets(home, actions, task.step_size, task.workspace_low, task.workspace_high),
        axis=0,
    )
    errors = []
    for action, command in zip(actions, commands, strict=True):
        before = world.env.eef_pos()
        world.step(action)
        errors.append(np.linalg.norm(world.env.eef_pos() - before - command))
    assert np.linalg.norm(commands, axis=1).mean() > 0.04  # real commands, not tiny ones
    assert np.mean(errors) < 0.01


def test_twin_follows_the_robot(world: BaxterWorld) -> None:
    """The fidelity block of the bench: the twin's wrist stays within 1 cm of the robot's on
    average over the bench's own 70-step trials, and the two press the same buttons at the
    same steps: every press on reaches, at least 95% of them pooled and in the wider
    families (the issue's goal), and at least 85% in the low sweeps, where the robot's probe
    is held up by the caps it meets."""
    from hgrail_bench.analysis.fidelity import WIDE_FAMILIES, twin_fidelity

    result = twin_fidelity(world.task, world)  # 6 random, reaches, sweeps; 12 of each wider
    families = result["families"]
    assert set(families) == {"random", "reach", "sweep", *WIDE_FAMILIES}
    assert families["reach"]["twin_presses"] >= 6  # every cap is reached at least once
    own = [families[name]["wrist_gap_mean_m"] for name in ("random", "reach", "sweep")]
    assert np.mean(own) < 0.01  # as many steps in each
    assert families["reach"]["press_agreement"] == 1.0
    assert families["sweep"]["press_agreement"] >= 0.85
    assert result["wide"]["press_agreement"] >= 0.95
    assert result["press_agreement"] >= 0.95
    np.testing.assert_array_equal(
        world.graph.preconditions, world.task.schedule.graph_at(0).preconditions
    )


def test_a_press_needs_the_release_steps_out_of_contact(
    world: BaxterWorld, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The press rule reads the caps' contact per control step: with ``release_steps`` 1 any
    onset presses, with 2 a contact lost for a single step and found again does not."""
    contact = [1, 0, 1, 0, 0, 1, 1, 0, 1]  # cap 0, per control step
    n = world.task.n

    def presses(release_steps: int) -> list[int]:
        world.release_steps = release_steps
        world.reset()
        scripted = iter(contact)

        def step(action: np.ndarray) -> tuple[dict, float, bool, dict]:
            touching = np.zeros(n, dtype=bool)
            touching[0] = bool(next(scripted))
            return {"touching": touching}, 0.0, False, {}

        with monkeypatch.context() as patch:
            patch.setattr(world.env, "step", step)
            return [t for t in range(len(contact)) if world._move(np.zeros((1, 3)))[0, 0]]

    try:
        assert presses(1) == [0, 2, 5, 8]
        assert presses(2) == [0, 5]
    finally:
        world.release_steps = RELEASE_STEPS
        world.reset()
    with pytest.raises(ValueError, match="release_steps"):
        BaxterWorld(world.task, release_steps=0)


def test_robot_runs_without_any_opengl(tmp_path) -> None:
    """Robot runs load no GL library (only rendering does): MUJOCO_GL unset, one epoch of
    the protocol on the robot, and neither OpenGL nor a mujoco GL backend is imported."""
    import os
    import subprocess
    import sys

    script = (
        "import sys\n"
        "from hgrail_bench.harness.config import parse_config\n"
        "from hgrail_bench.harness.protocol import UnitRun\n"
        "config = parse_config({'seeds': 1, 'backend': 'robosuite', 'systems': {'oracle': {}},"
        " 'protocol': {'epochs': 1, 'eval_every': 1}})\n"
        "records = UnitRun(config, 'oracle', 0).run()\n"
        "assert records['evals'][-1]['task_competence'] == 1.0, records['evals'][-1]\n"
        "gl = [m for m in sys.modules if m == 'OpenGL' or m.startswith(('mujoco.osmesa',"
        " 'mujoco.egl', 'mujoco.glfw'))]\n"
        "assert not gl, gl\n"
        "print('ok')\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    done = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().endswith("ok")


def test_a_generated_world_of_twelve_buttons_is_built_and_pressed_on_the_robot() -> None:
    """Every cap of a generated world stands on the table, coloured, where the robot reaches
    it (``envs/layout.py``; all 20 table cells were pressed by the oracle on the robot)."""
    task = ButtonTask.generated(12, 5, None)
    robot = BaxterWorld(task)
    try:
        robot.reset()
        assert len(robot.env._cap_geoms) == 12
        np.testing.assert_allclose(cap_rgba(robot), dim_rgba(robot))
        far = int(np.argmax(task.positions[:, 0] - task.positions[:, 1]))  # the farthest cell
        achieved, _ = reach(robot, far)
        assert achieved
    finally:
        robot.close()
