"""The robot's camera perception measured against the simulator, and what the camera costs.

``bench_camera`` replays the fidelity bench's action sequences (``fidelity.sequences``: the
bench's three families and the wider ones) on the robot with ``perception: camera`` and,
at every control step, compares the camera pipeline's detections (``envs/camera.py``) with
the simulator's positions: the error of each detected distance ``d_j`` (mean, 95th
percentile, by true distance), the wrist's error, and the share of steps each button is not
detected, by why (hidden by the arm, out of the image). Then it times, in the same process,
the robot's control steps without the camera and with it, and the frames alone.
"""

from __future__ import annotations

import itertools
import time
from typing import Any

import numpy as np

from ..harness.progress import Progress

#: the distance bins of the error table, metres (the last is open)
DISTANCE_BINS = (0.0, 0.05, 0.10, 0.20, 0.30)


def _stats(errors: np.ndarray) -> dict[str, Any]:
    if not len(errors):
        return {"count": 0}
    return {
        "mean_m": round(float(errors.mean()), 5),
        "p95_m": round(float(np.percentile(errors, 95)), 5),
        "count": len(errors),
    }


def bench_camera(
    speed_steps: int = 100,
    random_trials: int = 1,
    wide_trials: int = 1,
    trial_steps: int = 70,
    width: int = 160,
    height: int = 160,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Detection error and misses of the camera perception, and its cost.

    :param speed_steps: control steps timed with the camera off and on (reach-like actions).
    :param random_trials: sequences of the random and sweep families (``reach``: one per cap).
    :param wide_trials: sequences of each wider family (0: the bench's three only).
    :param trial_steps: steps per sequence.
    :param width: the camera's image width, pixels.
    :param height: its height.
    :return: ``distance_error`` (``mean_m``, ``p95_m``, ``count``, ``by_distance``),
        ``wrist_error``, ``goal_error_under_1cm``, ``missed`` (per button: ``share``,
        ``occluded``, ``out_of_view``; the wrist's marker under ``wrist``), ``families``
        (each family's distance error and miss share), ``speed`` (control steps/s without and
        with the camera, their ratio, frames/s of the renderer alone, the pipeline's ms per
        frame), ``camera`` (its settings) and ``steps``.
    """
    import dataclasses

    from ..envs.baxter import BaxterWorld
    from ..envs.camera import OCCLUDED, OUT_OF_VIEW, CameraConfig
    from ..envs.task import ButtonTask
    from .fidelity import _press_task, reach_like_actions, sequences

    progress = progress or Progress("bench --camera", 3, "timings", show=False)
    task = ButtonTask.default()
    config = CameraConfig(width=width, height=height)
    world = BaxterWorld(_press_task(task), perception="camera", ceiling=config)
    errors, truths, wrist_errors = [], [], []
    status_rows = []
    families: dict[str, Any] = {}
    for family, runs in sequences(task, trial_steps, random_trials, 0, wide_trials).items():
        fam_errors, fam_missed = [], []
        for actions in runs:
            world.reset()
            for action in actions:
                world.step(action[None])
                found = world.camera_detections()
                true = world.simulator_perception()
                status_rows.append(found.status)
                fam_missed.append(found.status != 0)
                if np.isnan(found.wrist[0]):
                    wrist_errors.append(np.nan)
                    continue
                wrist_errors.append(float(np.linalg.norm(found.wrist - true.wrist[0])))
                seen = ~np.isnan(found.buttons[:, 0])
                estimated = np.linalg.norm(found.buttons[seen] - found.wrist, axis=1)
                error = np.abs(estimated - true.distances[0, seen])
                errors.append(error)
                truths.append(true.distances[0, seen])
                fam_errors.append(error)
        pooled = np.concatenate(fam_errors) if fam_errors else np.zeros(0)
        families[family] = {**_stats(pooled), "missed": round(float(np.mean(fam_missed)), 4)}
    progress.advance("detections")
    error = np.concatenate(errors) if errors else np.zeros(0)
    truth = np.concatenate(truths) if truths else np.zeros(0)
    by_distance = {}
    edges = (*DISTANCE_BINS, np.inf)
    for low, high in itertools.pairwise(edges):
        label = f"{low:.2f}-{high:.2f} m" if np.isfinite(high) else f"over {low:.2f} m"
        by_distance[label] = _stats(error[(truth >= low) & (truth < high)])
    status = np.array(status_rows)
    wrist = np.array(wrist_errors)
    missed = {
        name: {
            "share": round(float((status[:, b] != 0).mean()), 4),
            "occluded": round(float((status[:, b] == OCCLUDED).mean()), 4),
            "out_of_view": round(float((status[:, b] == OUT_OF_VIEW).mean()), 4),
        }
        for b, name in enumerate(task.names)
    }
    missed["wrist"] = {"share": round(float(np.isnan(wrist).mean()), 4)}
    results: dict[str, Any] = {
        "distance_error": {**_stats(error), "by_distance": by_distance},
        "wrist_error": _stats(wrist[~np.isnan(wrist)]),
        "missed": missed,
        "families": families,
    }
    results["goal_error_under_1cm"] = bool(len(error) and error.mean() < 0.01)
    results["speed"] = _speed(task, world, speed_steps, reach_like_actions, BaxterWorld)
    results["speed"]["goal_camera_at_least_half"] = results["speed"]["ratio"] >= 0.5
    progress.advance("speed")
    results["camera"] = dataclasses.asdict(config)
    results["steps"] = len(status)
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
