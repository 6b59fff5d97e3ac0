"""The robot's camera perception measured against the simulator, and what the camera costs.

``bench_camera`` replays the fidelity bench's action sequences (``fidelity.sequences``: the
bench's three families and the wider ones) on the robot with ``perception: camera`` and,
at every control step, compares the camera pipeline's detections (``envs/camera.py``) with
the simulator's positions: the error of each detected distance ``d_j`` (mean, 95th
percentile, by true distance), the wrist's error, and the share of steps each button is not
detected, by why (hidden by the arm, out of the image). Then it times, in the same process,
the robot's control steps without the camera and with it, and the frames alone. Last, the
twin's model of the camera (``camera_fit.py``; fitted to this run's detections with
``fit_twin``) replays the same sequences and is set beside the robot's camera.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..envs.backends import backend
from ..envs.task import ButtonTask
from ..harness.progress import Progress
from .camera_fit import camera_model_fidelity, fit_camera_model
from .camera_record import camera_figures, record_camera, scored_errors
from .fidelity import _press_task, reach_like_actions, sequences


def bench_camera(
    speed_steps: int = 100,
    random_trials: int = 1,
    wide_trials: int = 1,
    trial_steps: int = 70,
    width: int = 160,
    height: int = 160,
    progress: Progress | None = None,
    fit_twin: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Detection error and misses of the camera perception, and its cost; the twin's camera
    model against it.

    :param speed_steps: control steps timed with the camera off and on (reach-like actions).
    :param random_trials: sequences of the random and sweep families (``reach``: one per cap).
    :param wide_trials: sequences of each wider family (0: the bench's three only).
    :param trial_steps: steps per sequence.
    :param width: the camera's image width, pixels.
    :param height: its height.
    :param fit_twin: fit the twin's camera model to this run's detections
        (``camera_fit.py``), ``source`` being this mapping (how it was made); left out, the
        committed model (``envs/camera_model.json``) is measured.
    :return: ``distance_error`` (``mean_m``, ``p95_m``, ``count``, ``by_distance``),
        ``wrist_error``, ``goal_error_under_1cm``, ``missed`` (per button: ``share``,
        ``occluded``, ``out_of_view``; the wrist's marker under ``wrist``), ``families``
        (each family's distance error and miss share), ``speed`` (control steps/s without and
        with the camera, their ratio, frames/s of the renderer alone, the pipeline's ms per
        frame), ``camera`` (its settings), ``steps``, and ``twin_model``: ``model`` (the
        fitted figures, or the committed ones) and ``fidelity``
        (``camera_fit.camera_model_fidelity``: the twin with the model on the same sequences).
    """
    import dataclasses

    from ..envs.baxter import MARKER_HEIGHT, BaxterWorld  # late: robosuite, MuJoCo (seconds)
    from ..envs.camera import CameraConfig
    from ..envs.camera_model import CameraModel

    progress = progress or Progress("bench --camera", 3, "timings", show=False)
    task = ButtonTask.default()
    config = CameraConfig(width=width, height=height)
    world = BaxterWorld(_press_task(task), perception="camera", ceiling=config)
    runs = sequences(task, trial_steps, random_trials, 0, wide_trials)
    record = record_camera(world, runs)
    progress.advance("detections")
    results: dict[str, Any] = camera_figures(record, task.names)
    error = scored_errors(record)[0]
    results["goal_error_under_1cm"] = bool(len(error) and error.mean() < 0.01)
    results["speed"] = _speed(task, world, speed_steps, reach_like_actions, BaxterWorld)
    results["speed"]["goal_camera_at_least_half"] = results["speed"]["ratio"] >= 0.5
    progress.advance("speed")
    results["camera"] = dataclasses.asdict(config)
    results["steps"] = len(record.status)
    if fit_twin is not None:
        calibration = backend("robosuite").calibration
        source = {**fit_twin, "steps": len(record.status), "calibration": calibration}
        model = fit_camera_model(
            record, task.names, config, world.env.probe_depth, MARKER_HEIGHT, source
        )
    else:
        model = CameraModel.load()
    fidelity = camera_model_fidelity(task, runs, record, model, config)
    results["twin_model"] = {"model": model.to_json(), "fidelity": fidelity}
    world.close()
    return results


def _speed(
    task: Any, camera_world: Any, steps: int, reach_like_actions: Any, world_class: Any
) -> dict[str, Any]:
    """Control steps/s of the robot without the camera and with it (every step a frame, at
    the default rate), the renderer's frames/s and the pipeline's ms a frame."""
    actions = reach_like_actions(np.asarray(task.home, dtype=float), steps, task.step_size, 7)
    plain = world_class(task)
    rates = {}
    for name, world in (("off", plain), ("on", camera_world)):
        world.reset()
        for action in actions[:5]:  # warm-up: compiled kernels, the GL context
            world.step(action[None])
            world.perceive()
        world.reset()
        start = time.perf_counter()
        for action in actions:
            world.step(action[None])
            world.perceive()  # the camera renders when the perception is asked for
        rates[name] = steps / (time.perf_counter() - start)
    plain.close()
    camera = camera_world._camera
    frames = max(10, steps // 5)
    start = time.perf_counter()
    for _ in range(frames):
        frame = camera._render()
    render_s = (time.perf_counter() - start) / frames
    lit = np.zeros(task.n, dtype=bool)
    caps = camera_world.positions
    start = time.perf_counter()
    for _ in range(frames):
        camera.pipeline.detect(frame, lit, caps)
    pipeline_s = (time.perf_counter() - start) / frames
    return {
        "steps_per_s_camera_off": round(rates["off"], 1),
        "steps_per_s_camera_on": round(rates["on"], 1),
        "ratio": round(rates["on"] / rates["off"], 3),
        "render_frames_per_s": round(1.0 / render_s, 1),
        "pipeline_ms_per_frame": round(1000.0 * pipeline_s, 2),
        "steps": steps,
    }


def camera_view(path: str, size: int = 320, steps: int = 14) -> None:
    """Save the ceiling camera's view, detections drawn, after ``steps`` of the scripted
    reach to green (the first cap lit on the way): ``docs/img/camera_view.png``."""
    import imageio.v3 as iio

    from ..envs.baxter import BaxterWorld
    from ..envs.camera import CameraConfig, draw_detections
    from ..envs.task import ButtonTask
    from .fidelity import scripted_reaches

    task = ButtonTask.default("independent")
    world = BaxterWorld(task, perception="camera", ceiling=CameraConfig(width=size, height=size))
    try:
        world.reset()
        for action in scripted_reaches(task, 0, 70)[:steps]:
            world.step(action[None])
        image = draw_detections(world.camera_frame().rgb, world.camera_detections(), task.names)
        iio.imwrite(path, image)
    finally:
        world.close()
