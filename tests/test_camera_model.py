"""The twin's model of the robot's camera (``world.perception: camera_model``): the default
perception untouched, misses where the arm hides a cap, the same numbers from the same seed,
checkpoints that resume exactly, one-line config errors, and the twin's interfaces."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from hgrail_bench.cli.main import main
from hgrail_bench.envs import ButtonTask, KinematicWorld
from hgrail_bench.envs.backends import make_world
from hgrail_bench.envs.camera_model import (
    CameraModel,
    CameraModelWorld,
    in_view,
    segment_gaps,
)
from hgrail_bench.envs.ceiling import OCCLUDED, OUT_OF_VIEW, SEEN, CameraConfig
from hgrail_bench.errors import ConfigError
from hgrail_bench.harness.config import load_config, parse_config
from hgrail_bench.harness.evaluate import evaluate_final
from hgrail_bench.harness.protocol import UnitRun, UnitStopped, world_seeds

CAMERA = CameraConfig()


def _model(**changes: Any) -> CameraModel:
    """A model with no distance error and a sharp occlusion curve (the arm within 3 cm of
    the ray hides the cap), the marker never missed in the image."""
    fields: dict[str, Any] = {
        "distance_bins": (0.0,),
        "levels": (0.0, 1.0),
        "quantiles": ((0.0, 0.0),),
        "button_scale": {},
        "arm_length": 0.4,
        "occlusion_radius": 0.03,
        "occlusion_width": 0.001,
        "marker_miss": 0.0,
        "marker_height": 0.41,
        "cap_depth": 0.07,
        "source": {},
    }
    return CameraModel(**{**fields, **changes})


def _on_the_ray(task: ButtonTask, button: int, height: float) -> np.ndarray:
    """The point at ``height`` on the camera's ray to ``button``'s cap centre."""
    camera = np.array(CAMERA.position)
    cap = task.positions[button] - np.array([0.0, 0.0, 0.07])
    return cap + (camera - cap) * (height - cap[2]) / (camera[2] - cap[2])


def test_the_default_perception_is_the_plain_twin() -> None:
    task = ButtonTask.default()
    world = make_world(task, "kinematic", 2)
    assert type(world) is KinematicWorld  # the compiled paths keep running it
    config = parse_config({"systems": {"random": {}}})
    assert config.world_options() == {}
    assert "perception" not in config.resolved()["world"]  # config hashes stay
    modelled = parse_config({"world": {"perception": "camera_model"}, "systems": {"random": {}}})
    assert modelled.config_hash() != config.config_hash()


def test_segment_gaps() -> None:
    zero, up = np.zeros(3), np.array([0.0, 0.0, 1.0])
    across = np.array([[-1.0, 0.5, 0.5]]), np.array([[1.0, 0.5, 0.5]])
    assert segment_gaps(zero, up, *across)[0] == pytest.approx(0.5)
    assert segment_gaps(zero, up, up + 2.0 * up, up + 3.0 * up) == pytest.approx(2.0)


def test_the_model_misses_a_cap_when_the_wrist_is_on_its_ray() -> None:
    base = ButtonTask.default()
    green = base.names.index("green")
    task = dataclasses.replace(base, home=_on_the_ray(base, green, 1.0))
    world = CameraModelWorld(task, 1, ceiling=CAMERA, model=_model(), seed=0)
    status = world.camera_detections().status
    assert status[green] == OCCLUDED
    assert np.isnan(world.perceive().distances[0, green])  # never seen yet
    far = dataclasses.replace(base, home=np.array([0.25, 0.05, 1.1]))  # beside every ray
    marker_in_view = _model(marker_height=0.0)  # (its marker 0.41 m up leaves the image)
    clear = CameraModelWorld(far, 1, ceiling=CAMERA, model=marker_in_view, seed=0)
    assert (clear.camera_detections().status == SEEN).all()
    exact = clear.simulator_perception().distances
    np.testing.assert_allclose(clear.perceive().distances, exact)  # no error in this model


def test_last_keeps_what_was_seen_and_nan_forgets_it() -> None:
    base = ButtonTask.default()
    green = base.names.index("green")
    start = _on_the_ray(base, green, 1.0) + np.array([0.0, 0.1, 0.0])  # beside the ray
    task = dataclasses.replace(base, home=start)
    left = np.array([[0.0, -1.0, 0.0]])  # 5 cm a step: onto the ray in two steps
    for missing, hidden in (("last", False), ("nan", True)):
        ceiling = dataclasses.replace(CAMERA, missing=missing)
        world = CameraModelWorld(task, 1, ceiling=ceiling, model=_model(), seed=0)
        assert not np.isnan(world.perceive().distances[0, green])
        world.step(left)
        perception, _ = world.step(left)
        assert world.camera_detections().status[green] == OCCLUDED
        assert np.isnan(perception.distances[0, green]) == hidden


def test_a_cap_outside_the_image_is_out_of_view() -> None:
    narrow = dataclasses.replace(CAMERA, fovy=2.0)  # sees only the caps' middle
    task = ButtonTask.default()
    caps = task.positions - np.array([0.0, 0.0, 0.07])
    world = CameraModelWorld(task, 1, ceiling=narrow, model=_model(), seed=0)
    status = world.camera_detections().status
    assert (status[~in_view(narrow, caps)] == OUT_OF_VIEW).all()
    assert (status == OUT_OF_VIEW).any()


def _replay(world: CameraModelWorld, steps: int = 25) -> list[np.ndarray]:
    actions = np.random.default_rng(7).uniform(-1.0, 1.0, (steps, world.batch_size, 3))
    out = [world.reset().distances]
    for action in actions:
        out.append(world.step(action)[0].distances)
    return out


def test_same_seed_same_numbers_whatever_the_batch() -> None:
    task = ButtonTask.default()
    model = CameraModel.load()  # the committed fit
    a = _replay(CameraModelWorld(task, 3, seed=11, model=model))
    b = _replay(CameraModelWorld(task, 3, seed=11, model=model))
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    other = _replay(CameraModelWorld(task, 3, seed=12, model=model))
    assert not all(np.array_equal(x, y, equal_nan=True) for x, y in zip(a, other, strict=True))
    # world 0 of a batch of one draws what world 0 of a batch of three draws
    single = CameraModelWorld(task, 1, seed=11, model=model)
    actions = np.random.default_rng(7).uniform(-1.0, 1.0, (25, 3, 3))
    first = [single.reset().distances[0]]
    for action in actions:
        first.append(single.step(action[:1])[0].distances[0])
    for x, y in zip(first, a, strict=True):
        np.testing.assert_array_equal(x, y[0])


def test_the_committed_model_is_fitted_and_hides_caps_under_the_arm() -> None:
    model = CameraModel.load()
    assert model.source["command"].startswith("hgrail-bench bench --backend robosuite --camera")
    base = ButtonTask.default()
    green = base.names.index("green")
    task = dataclasses.replace(base, home=_on_the_ray(base, green, 1.0))
    world = CameraModelWorld(task, 200, model=model, seed=0)
    hidden = (world.camera_detections(b).status[green] == OCCLUDED for b in range(200))
    assert sum(hidden) > 100  # more often hidden than not, on the ray


def _config(perception: str = "camera_model", **world: Any) -> dict[str, Any]:
    return {
        "seeds": 1,
        "world": {"perception": perception, **world},
        "protocol": {"epochs": 3, "eval_every": 1, "checkpoint_every": 1},
        "metrics": {"bootstrap": 100},
        "systems": {"random": {}, "hgrail": {}},
    }


def test_bad_values_are_one_line_config_errors() -> None:
    with pytest.raises(ConfigError, match=r"world\.perception.*camera_model is the twin's"):
        parse_config({**_config(), "backend": "robosuite"})
    with pytest.raises(ConfigError, match=r"world\.camera\.rate_hz"):
        parse_config(_config(camera={"rate_hz": 2.5}))
    with pytest.raises(ConfigError, match=r"world\.perception"):
        parse_config(_config("camera_mode"))
    with pytest.raises(ConfigError, match=r"world\.camera\.missing"):
        parse_config(_config(camera={"missing": "zero"}))


@pytest.mark.parametrize("system", ["random", "hgrail"])
def test_a_protocol_run_is_the_same_from_the_same_seed_and_resumes_exactly(
    system: str, tmp_path: Any
) -> None:
    config = parse_config(_config())
    first = UnitRun(config, system, 0).run()
    assert UnitRun(config, system, 0).run() == first
    # stopped after every epoch and resumed from its checkpoint: the same records
    checkpoint = tmp_path / "unit.ckpt"
    for _ in range(config.protocol.epochs):
        unit = UnitRun(config, system, 0, checkpoint=checkpoint)
        try:
            resumed = unit.run(should_stop=lambda: True)
        except UnitStopped:
            continue
        break
    assert resumed == first
    plain = UnitRun(parse_config(_config("simulator")), system, 0).run()
    # random acts blind to perception; H-GRAIL's skills read the camera's distances
    assert (plain == first) == (system == "random")
    assert world_seeds(0, 0) != world_seeds(0, 1)


def test_the_twin_s_interfaces_take_camera_model() -> None:
    env = gym.make("hgrail_bench/Buttons-v0", perception="camera_model")
    first, _ = env.reset(seed=3)
    again, _ = env.reset(seed=3)
    np.testing.assert_array_equal(first, again)
    steps = [env.step(np.array([0.0, -1.0, -1.0], dtype=np.float32))[0] for _ in range(5)]
    env.reset(seed=3)
    replay = [env.step(np.array([0.0, -1.0, -1.0], dtype=np.float32))[0] for _ in range(5)]
    for x, y in zip(steps, replay, strict=True):
        np.testing.assert_array_equal(x, y)
    assert isinstance(env.unwrapped.world, CameraModelWorld)  # type: ignore[attr-defined]
    with pytest.raises(ValueError, match="camera_model"):
        gym.make("hgrail_bench/BaxterButtons-v0", perception="camera_model")
    with pytest.raises(ValueError, match="perception must be"):
        gym.make("hgrail_bench/Buttons-v0", perception="pixels")
    options = gym.make("hgrail_bench/ButtonOptions-v0", perception="camera_model")
    options.reset(seed=0)
    options.step(0)
    torchrl_env = pytest.importorskip("hgrail_bench.envs.torchrl_env")
    a = torchrl_env.ButtonWorldEnv(batch_size=4, perception="camera_model", seed=5)
    b = torchrl_env.ButtonWorldEnv(batch_size=4, perception="camera_model", seed=5)
    assert isinstance(a.world, CameraModelWorld)
    np.testing.assert_array_equal(
        a.reset()["observation"].numpy(), b.reset()["observation"].numpy()
    )


def test_exp1_camera_is_exp1_on_the_twin_with_the_camera_model() -> None:
    root = Path(__file__).resolve().parents[1]
    config = load_config(root / "configs" / "exp1_camera.yaml")
    exp1 = load_config(root / "configs" / "exp1.yaml")
    assert config.backend == "kinematic" and config.world.perception == "camera_model"
    assert config.protocol == exp1.protocol and config.seeds == 20
    assert set(config.systems) == {"hgrail", "mgrail", "bandit_mdb", "random", "oracle"}


def test_fit_twin_is_an_option_of_the_camera_bench(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "--backend", "robosuite", "--fit-twin", "model.json"]) == 2
    assert "--fit-twin is an option of the camera bench" in capsys.readouterr().err


def test_evaluating_a_final_agent_again_repeats_its_last_evaluation() -> None:
    config = parse_config(_config())
    unit = UnitRun(config, "hgrail", 0)
    records = unit.run()
    assert unit.final_state is not None and "eval_world_noise" in unit.final_state
    epoch, result = evaluate_final(config, "hgrail", 0, unit.final_state, "kinematic")
    last = records["evals"][-1]
    assert epoch == last["epoch"]
    assert list(result.task) == last["task"] and list(result.skill) == last["skill"]


def test_a_refit_is_a_new_experiment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The fitted figures are part of the world: a config of ``perception: camera_model``
    hashes them, so records made under one fit never verify under another."""
    from hgrail_bench.envs import camera_model as module

    config = load_config(Path(__file__).resolve().parents[1] / "configs" / "exp1_camera.yaml")
    before = config.config_hash()
    refit = tmp_path / "camera_model.json"
    refit.write_bytes(module.DEFAULT_MODEL.read_bytes().replace(b"0.", b"0.0", 1))
    monkeypatch.setattr(module, "DEFAULT_MODEL", refit)
    assert config.config_hash() != before
    plain = load_config(Path(__file__).resolve().parents[1] / "configs" / "exp1.yaml")
    assert "camera_model_fit" not in plain.identity()["world"]
