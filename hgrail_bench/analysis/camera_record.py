"""A perception's detections recorded beside the simulator's truth on the fidelity bench's
sequences, and the camera bench's figures of such a record: what ``bench_camera`` reports of
the robot's camera and ``camera_fit`` of the twin's model of it, computed the same way."""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..envs.ceiling import OCCLUDED, OUT_OF_VIEW
from ..envs.world import World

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


@dataclass
class CameraRecord:
    """What a perception gave at every control step of some action sequences, beside the
    simulator's truth (``S`` steps, ``n`` buttons).

    :param family: ``(S,)`` the index of each step's family (``families``' order).
    :param families: the families' names.
    :param wrist: ``(S, 3)`` the true wrist.
    :param caps: ``(S, n, 3)`` the true press points (the task's button positions).
    :param distances: ``(S, n)`` the true distances.
    :param estimated: ``(S, n)`` the distance from this step's detections (NaN where the
        button or the wrist was not detected this step).
    :param status: ``(S, n)`` why a button was missed (``SEEN``, ``OCCLUDED``, ``OUT_OF_VIEW``).
    :param wrist_error: ``(S,)`` the detected wrist's error, metres (NaN: marker not seen).
    """

    family: np.ndarray
    families: tuple[str, ...]
    wrist: np.ndarray
    caps: np.ndarray
    distances: np.ndarray
    estimated: np.ndarray
    status: np.ndarray
    wrist_error: np.ndarray


def record_camera(world: World, runs: dict[str, list[np.ndarray]]) -> CameraRecord:
    """Replay every sequence of ``runs`` (by family) from a reset ``world`` and record, at
    every step, its detections (``world.camera_detections()``: the robot's camera, or the
    twin's camera model) beside the simulator's truth."""
    rows: dict[str, list[Any]] = {key: [] for key in CameraRecord.__dataclass_fields__}
    for index, actions in enumerate(runs.values()):
        for sequence in actions:
            world.reset()
            for action in sequence:
                world.step(action[None])
                found = world.camera_detections()  # type: ignore[attr-defined]
                true = world.simulator_perception()  # type: ignore[attr-defined]
                rows["family"].append(index)
                rows["wrist"].append(true.wrist[0])
                rows["caps"].append(true.wrist[0] + true.offsets[0])
                rows["distances"].append(true.distances[0])
                rows["estimated"].append(np.linalg.norm(found.buttons - found.wrist, axis=1))
                rows["status"].append(found.status)
                rows["wrist_error"].append(float(np.linalg.norm(found.wrist - true.wrist[0])))
    arrays = {key: np.array(value) for key, value in rows.items() if key != "families"}
    return CameraRecord(families=tuple(runs), **arrays)


def scored_errors(record: CameraRecord) -> tuple[np.ndarray, np.ndarray]:
    """The absolute distance errors of the steps where the button and the wrist were both
    detected, and the true distances there (step by step, buttons in order)."""
    scored = ~np.isnan(record.estimated)
    return np.abs(record.estimated - record.distances)[scored], record.distances[scored]


def camera_figures(record: CameraRecord, names: tuple[str, ...]) -> dict[str, Any]:
    """The camera bench's figures from a record: ``distance_error`` (``mean_m``, ``p95_m``,
    ``count``, ``by_distance``), ``wrist_error``, ``missed`` (per button: ``share``,
    ``occluded``, ``out_of_view``; the wrist's marker under ``wrist``) and ``families``
    (each family's distance error and miss share)."""
    status, wrist = record.status, record.wrist_error
    error, truth = scored_errors(record)
    scored = ~np.isnan(record.estimated)
    families = {}
    for index, family in enumerate(record.families):
        rows = record.family == index
        families[family] = {
            **_stats(np.abs(record.estimated - record.distances)[rows][scored[rows]]),
            "missed": round(float(np.mean(status[rows] != 0)), 4),
        }
    by_distance = {}
    edges = (*DISTANCE_BINS, np.inf)
    for low, high in itertools.pairwise(edges):
        label = f"{low:.2f}-{high:.2f} m" if np.isfinite(high) else f"over {low:.2f} m"
        by_distance[label] = _stats(error[(truth >= low) & (truth < high)])
    missed: dict[str, dict[str, float]] = {
        name: {
            "share": round(float((status[:, b] != 0).mean()), 4),
            "occluded": round(float((status[:, b] == OCCLUDED).mean()), 4),
            "out_of_view": round(float((status[:, b] == OUT_OF_VIEW).mean()), 4),
        }
        for b, name in enumerate(names)
    }
    missed["wrist"] = {"share": round(float(np.isnan(wrist).mean()), 4)}
    return {
        "distance_error": {**_stats(error), "by_distance": by_distance},
        "wrist_error": _stats(wrist[~np.isnan(wrist)]),
        "missed": missed,
        "families": families,
    }
