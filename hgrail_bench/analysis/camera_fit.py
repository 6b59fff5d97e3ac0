"""The twin's camera model fitted to the robot's camera, and its fidelity to it.

:func:`fit_camera_model` turns a record of the robot's camera on the fidelity bench's
sequences (``camera_record.record_camera``) into a
:class:`~hgrail_bench.envs.camera_model.CameraModel`:

- the distance errors: the signed errors of the detected distances (camera minus simulator,
  where the cap and the wrist were both detected), their quantiles in each distance bin of the
  camera bench (a bin with too few errors takes the pooled ones), after dividing each error by
  its button's factor, the ratio of the button's mean absolute error to what its distances'
  bins give (twice: factors, then quantiles, then factors again);
- the occlusions: among the steps where a cap lay in the image, a logistic curve of the gap
  between the arm and the camera's ray to the cap, by maximum likelihood over a grid of the
  arm's length, the curve's centre and its width;
- the marker's misses: their share of the steps where the marker lay in the image (where it
  did not, the model misses it always: the robot's camera missed it at 98% of those steps).

:func:`camera_model_fidelity` replays the same sequences on the twin with the model and sets
its figures beside the robot's, as the twin's geometric fidelity does for the wrist and the
presses: the distance error (mean, 95th percentile, by distance, by family), each button's
misses, how often the two agree on a button being missed at a step, and the largest gap
between the two distributions of absolute errors (Kolmogorov-Smirnov).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ..envs.camera_model import (
    CameraModel,
    CameraModelWorld,
    arm_gaps,
    in_view,
    occlusion_chance,
)
from ..envs.ceiling import OCCLUDED, OUT_OF_VIEW, SEEN, CameraConfig
from ..envs.task import ButtonTask
from .camera_record import DISTANCE_BINS, CameraRecord, camera_figures, record_camera
from .fidelity import _press_task

#: the quantile levels of the fitted error distributions
LEVELS = tuple(float(x) for x in np.linspace(0.0, 1.0, 21))
MIN_BIN = 30  # errors a distance bin needs for quantiles of its own
ARM_LENGTHS = tuple(float(x) for x in np.arange(0.05, 0.651, 0.05))  # metres above the wrist
RADII = np.linspace(0.0, 0.2, 81)  # the occlusion curve's centre, metres
WIDTHS = np.geomspace(0.002, 0.05, 15)  # its width, metres


def _errors(record: CameraRecord) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Signed errors, true distances and button indices of the scored detections."""
    scored = ~np.isnan(record.estimated)
    buttons = np.broadcast_to(np.arange(record.status.shape[1]), record.status.shape)
    return (
        (record.estimated - record.distances)[scored],
        record.distances[scored],
        buttons[scored],
    )


def _bin_of(distances: np.ndarray) -> np.ndarray:
    return np.searchsorted(np.asarray(DISTANCE_BINS), distances, side="right") - 1


def _quantiles(errors: np.ndarray, bins: np.ndarray) -> list[list[float]]:
    pooled = np.quantile(errors, LEVELS)
    rows = []
    for k in range(len(DISTANCE_BINS)):
        mine = errors[bins == k]
        row = np.quantile(mine, LEVELS) if len(mine) >= MIN_BIN else pooled
        rows.append([round(float(q), 5) for q in row])
    return rows


def _scales(errors: np.ndarray, bins: np.ndarray, buttons: np.ndarray, n: int) -> np.ndarray:
    """Each button's mean absolute error over the mean absolute error of its errors' bins."""
    size = np.abs(errors)
    per_bin = np.array(
        [size[bins == k].mean() if (bins == k).any() else 0.0 for k in range(len(DISTANCE_BINS))]
    )
    expected = per_bin[bins]
    scales = np.ones(n)
    for b in range(n):
        mine = buttons == b
        if mine.any() and expected[mine].sum() > 0:
            scales[b] = size[mine].sum() / expected[mine].sum()
    return scales


def _occlusion(
    record: CameraRecord, config: CameraConfig, cap_depth: float
) -> tuple[float, float, float]:
    """``(arm_length, radius, width)`` of the most likely occlusion curve."""
    in_view = record.status != OUT_OF_VIEW
    hidden = (record.status == OCCLUDED)[in_view]
    caps = record.caps - cap_depth * np.array([0.0, 0.0, 1.0])
    best = (-np.inf, 0.0, 0.0, 0.0)
    for length in ARM_LENGTHS:
        gaps = arm_gaps(config.position, record.wrist, caps, length, cap_depth)[in_view]
        for radius in RADII:
            for width in WIDTHS:
                chance = np.clip(occlusion_chance(gaps, radius, width), 1e-9, 1 - 1e-9)
                likelihood = float(np.where(hidden, np.log(chance), np.log1p(-chance)).sum())
                if likelihood > best[0]:
                    best = (likelihood, length, float(radius), float(width))
    return best[1], best[2], best[3]


def fit_camera_model(
    record: CameraRecord,
    names: tuple[str, ...],
    config: CameraConfig,
    cap_depth: float,
    marker_height: float,
    source: Mapping[str, Any],
) -> CameraModel:
    """The twin's camera model fitted to ``record`` (the robot's camera under ``config``;
    ``cap_depth``: the robot's caps' centres below their press points; ``marker_height``: its
    marker above the wrist)."""
    errors, distances, buttons = _errors(record)
    if not len(errors):
        raise ValueError("the record has no detected distance to fit the errors to")
    bins = _bin_of(distances)
    scales = _scales(errors, bins, buttons, len(names))
    quantiles = _quantiles(errors / scales[buttons], bins)
    model_scales = _scales(errors / scales[buttons], bins, buttons, len(names)) * scales
    length, radius, width = _occlusion(record, config, cap_depth)
    marker_in_view = in_view(config, record.wrist + marker_height * np.array([0.0, 0.0, 1.0]))
    return CameraModel(
        distance_bins=tuple(float(x) for x in DISTANCE_BINS),
        levels=LEVELS,
        quantiles=tuple(tuple(row) for row in quantiles),
        button_scale={
            name: round(float(s), 4) for name, s in zip(names, model_scales, strict=True)
        },
        arm_length=round(length, 4),
        occlusion_radius=round(radius, 5),
        occlusion_width=round(width, 5),
        marker_miss=round(float(np.isnan(record.wrist_error)[marker_in_view].mean()), 4),
        marker_height=float(marker_height),
        cap_depth=float(cap_depth),
        source=dict(source),
    )


def _ks(a: np.ndarray, b: np.ndarray) -> float:
    """The largest gap between the empirical distribution functions of ``a`` and ``b``."""
    if not len(a) or not len(b):
        return float("nan")
    grid = np.sort(np.concatenate([a, b]))
    fa = np.searchsorted(np.sort(a), grid, side="right") / len(a)
    fb = np.searchsorted(np.sort(b), grid, side="right") / len(b)
    return float(np.abs(fa - fb).max())


def camera_model_fidelity(
    task: ButtonTask,
    runs: dict[str, list[np.ndarray]],
    robot: CameraRecord,
    model: CameraModel,
    config: CameraConfig,
    seed: int = 0,
) -> dict[str, Any]:
    """The twin with ``model`` against the robot's camera (``robot``: its record of ``runs``):
    ``robot`` and ``twin`` (their :func:`camera_figures`), ``miss_agreement`` (the share of
    the steps and buttons where both miss or both see), ``robot_misses_caught`` (the share
    of the robot's misses the twin misses too), ``twin_misses_true`` (the share of the
    twin's misses the robot has too), ``error_ks`` (the largest gap between the
    distributions of absolute distance errors) and ``steps``."""
    twin = CameraModelWorld(_press_task(task), ceiling=config, model=model, seed=seed)
    record = record_camera(twin, runs)
    robot_missed, twin_missed = robot.status != SEEN, record.status != SEEN
    both = int((robot_missed & twin_missed).sum())
    robot_errors = np.abs(_errors(robot)[0])
    twin_errors = np.abs(_errors(record)[0])
    return {
        "robot": camera_figures(robot, task.names),
        "twin": camera_figures(record, task.names),
        "miss_agreement": round(float((robot_missed == twin_missed).mean()), 4),
        "robot_misses_caught": round(both / max(1, int(robot_missed.sum())), 4),
        "twin_misses_true": round(both / max(1, int(twin_missed.sum())), 4),
        "error_ks": round(_ks(robot_errors, twin_errors), 4),
        "steps": len(record.status),
        "seed": seed,
    }
