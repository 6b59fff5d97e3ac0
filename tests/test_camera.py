"""The robot's ceiling camera: settings, the detection pipeline on a drawn frame, the config
option, the robot through every interface, and the default perception left as it was."""

from __future__ import annotations

import sys
from collections.abc import Iterator

import numpy as np
import pytest

from hgrail_bench.envs import ButtonTask
from hgrail_bench.envs.camera import (
    OUT_OF_VIEW,
    SEEN,
    CameraConfig,
    CameraPipeline,
    Frame,
    camera_config,
)
from hgrail_bench.errors import ConfigError
from hgrail_bench.harness.config import RunConfig, parse_config


def test_camera_config_is_checked() -> None:
    assert camera_config(None) == CameraConfig()
    assert camera_config({"width": 32, "position": [0.5, -0.2, 2.0]}).position == (0.5, -0.2, 2.0)
    with pytest.raises(ValueError, match="missing"):
        CameraConfig(missing="zero")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="16x16"):
        CameraConfig(width=8)


def _straight_down(size: int) -> tuple[CameraConfig, Frame]:
    """A camera 1 m above the origin looking straight down, over a grey floor at z = 0."""
    config = CameraConfig(
        width=size, height=size, fovy=40.0, position=(0.0, 0.0, 1.0), look_at=(0.0, 1e-9, 0.0)
    )
    axes = config.xyaxes()
    mat = np.column_stack([axes[:3], axes[3:], np.cross(axes[:3], axes[3:])])
    rgb = np.full((size, size, 3), 120, np.uint8)
    depth = np.ones((size, size), np.float32)
    return config, Frame(rgb, depth, np.array(config.position), mat)


def _draw_sphere(
    pipeline: CameraPipeline, frame: Frame, centre: np.ndarray, radius: float, rgb: tuple
) -> None:
    """Paint a sphere's silhouette and its depths into ``frame`` (camera looking down)."""
    f, size = pipeline.config.focal(), frame.rgb.shape[0]
    u0, v0 = pipeline.project(frame, centre[None])[0]
    r_px = radius * f / (frame.cam_pos[2] - centre[2])
    vs, us = np.mgrid[0:size, 0:size] + 0.5
    rho2 = ((us - u0) ** 2 + (vs - v0) ** 2) / r_px**2
    inside = rho2 < 1.0
    frame.rgb[inside] = rgb
    top = centre[2] + radius * np.sqrt(np.clip(1.0 - rho2, 0.0, 1.0))
    frame.depth[inside] = (frame.cam_pos[2] - top)[inside]


def test_pipeline_finds_a_drawn_cap_and_the_marker() -> None:
    config, frame = _straight_down(96)
    up = np.array([0.0, 0.0, 1.0])
    pipeline = CameraPipeline(
        config, ("red", "blue"), 0.025, 0.07 * up, -0.3 * up, 0.25, (0.0, 0.2), (0.2, 0.6)
    )
    cap = np.array([0.05, -0.03, 0.05])
    _draw_sphere(pipeline, frame, cap, 0.025, (230, 40, 40))  # red, lit
    marker = np.array([-0.05, 0.04, 0.4])
    _draw_sphere(pipeline, frame, marker, 0.018, (140, 255, 0))
    caps = np.array([cap, [5.0, 0.0, 0.05]])  # blue is far out of the image
    found = pipeline.detect(frame, np.array([True, False]), caps)
    assert found.status.tolist() == [SEEN, OUT_OF_VIEW]
    assert np.linalg.norm(found.buttons[0] - (cap + 0.07 * up)) < 0.004
    assert np.linalg.norm(found.wrist - (marker - 0.3 * up)) < 0.004
    assert np.isnan(found.buttons[1]).all()
    # the same cap shown dim is not taken for lit: the sensors say which colour to look for
    assert pipeline.detect(frame, np.array([False, False]), caps).status[0] != SEEN


def test_perception_camera_is_a_config_option_of_the_robot() -> None:
    default = RunConfig(systems={"random": {}})
    assert "perception" not in default.resolved()["world"]  # config hashes stay as they were
    assert "camera" not in default.resolved()["world"]
    assert default.world_options() == {}
    data = {"backend": "robosuite", "world": {"perception": "camera", "camera": {"width": 64}}}
    config = parse_config({**data, "systems": {"random": {}}})
    options = config.world_options()
    assert options["perception"] == "camera" and options["ceiling"]["width"] == 64
    assert config.resolved()["world"]["perception"] == "camera"
    with pytest.raises(ConfigError, match=r"world\.perception"):
        parse_config({"world": {"perception": "camera"}, "systems": {"random": {}}})


def test_a_missing_gl_names_the_package(monkeypatch: pytest.MonkeyPatch) -> None:
    from mujoco import gl_context

    from hgrail_bench.envs import baxter

    monkeypatch.delattr(gl_context, "GLContext", raising=False)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.setitem(sys.modules, "mujoco.osmesa", None)  # the import fails
    with pytest.raises(baxter.RenderingUnavailable, match="apt-get install libosmesa6"):
        baxter._gl_for_rendering()


# --- on the robot (offscreen rendering: OSMesa, or EGL with MUJOCO_GL=egl) ---------------


def _gl_or_skip() -> None:
    from hgrail_bench.envs.baxter import RenderingUnavailable, _gl_for_rendering

    try:
        _gl_for_rendering()
    except RenderingUnavailable as error:
        pytest.skip(str(error))


@pytest.fixture(scope="module")
def camera_world() -> Iterator[object]:
    from hgrail_bench.envs.baxter import BaxterWorld

    _gl_or_skip()
    world = BaxterWorld(ButtonTask.default("G1"), perception="camera")
    yield world
    world.close()


@pytest.mark.robosuite
def test_camera_distances_match_the_simulator_at_home(camera_world) -> None:
    seen = camera_world.reset()
    exact = camera_world.simulator_perception()
    assert np.abs(seen.distances - exact.distances).max() < 0.01
    assert np.array_equal(seen.lit, exact.lit)
    frame = camera_world.camera_frame()
    assert frame.rgb.shape == (160, 160, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth.shape == (160, 160) and frame.depth.dtype == np.float32


@pytest.mark.robosuite
def test_default_robot_perception_is_the_simulator_s() -> None:
    from hgrail_bench.envs.baxter import CEILING_CAMERA, BaxterWorld

    world = BaxterWorld(ButtonTask.default("G1"))
    try:
        m = world.env.sim.model._model
        import mujoco

        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, CEILING_CAMERA) == -1
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "hand_marker") == -1
        p = world.step(np.array([[0.3, -0.2, -0.5]]))[0]
        wrist = world.env.eef_pos()
        assert np.array_equal(p.wrist[0], wrist)
        assert np.array_equal(p.distances[0], np.linalg.norm(world.positions - wrist, axis=1))
        with pytest.raises(ValueError, match="perception='camera'"):
            world.camera_frame()
    finally:
        world.close()


@pytest.mark.robosuite
def test_rgbd_mode_passes_gymnasium_and_sb3_checkers() -> None:
    import gymnasium
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    _gl_or_skip()
    env = gymnasium.make(
        "hgrail_bench/BaxterButtons-v0",
        obs_mode="rgbd",
        backend_kwargs={"ceiling": {"width": 40, "height": 40}},
    )
    try:
        obs, _ = env.reset(seed=0)
        assert obs["rgb"].shape == (40, 40, 3) and obs["depth"].shape == (40, 40, 1)
        check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped, warn=True)
    finally:
        env.close()


@pytest.mark.robosuite
def test_camera_perception_through_the_gym_options_and_torchrl_envs() -> None:
    import gymnasium

    _gl_or_skip()
    ceiling = {"ceiling": {"width": 96, "height": 96}}
    env = gymnasium.make(
        "hgrail_bench/BaxterButtons-v0", perception="camera", backend_kwargs=ceiling
    )
    try:
        obs, _ = env.reset(seed=0)
        assert obs.shape == (12,) and env.unwrapped.world.perception == "camera"
        obs, *_ = env.step(np.zeros(3, dtype=np.float32))
        assert np.isfinite(obs[:6]).any()
    finally:
        env.close()
    from hgrail_bench.envs.options import ButtonOptionsEnv

    options = ButtonOptionsEnv(
        backend="robosuite", perception="camera", backend_kwargs=ceiling, trial_steps=3
    )
    try:
        options.reset(seed=0)
        _, _, _, _, info = options.step(0)
        assert info["k"] == 3 or info["achieved"]
    finally:
        options.buttons.close()
    pytest.importorskip("torchrl")
    from hgrail_bench.envs.torchrl_env import ButtonWorldEnv

    torch_env = ButtonWorldEnv(
        batch_size=1, backend="robosuite", perception="camera", backend_kwargs=ceiling
    )
    try:
        td = torch_env.reset()
        assert td["observation"].shape == (1, 12)
        td["action"] = torch_env.action_spec.zero()
        assert torch_env.step(td)["next", "observation"].shape == (1, 12)
    finally:
        torch_env.world.close()
