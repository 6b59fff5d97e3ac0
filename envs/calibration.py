"""Names of the backends' calibrations, stored with every result a run or an evaluation
makes, so that results of an older calibration are never resumed into, or kept beside, new
ones. The names are the backends' entries (``backends.py``): bump one whenever what a backend
does with an action changes."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from .backends import backend

#: the key of a run's ``manifest.json`` and of an evaluation's file that holds the calibration
CALIBRATION_KEY = "calibration"


def backend_calibration(name: str) -> str:
    """The current calibration of backend ``name`` (``kinematic`` or ``robosuite``)."""
    return backend(name).calibration


def calibration_of(stored: Mapping[str, Any], name: str) -> str:
    """The calibration of backend ``name`` that a stored result was made under: what it holds
    under :data:`CALIBRATION_KEY`, or for a result that holds none (made before names were
    stored) the entry's ``calibration_before_names`` (the robot's fingers, the kinematic
    world as it is).

    :param stored: a run's ``manifest.json`` or an evaluation's file
        (``evaluations/<backend>/<system>/seed_<k>.json``), as JSON read it.
    :param name: the backend it was made on: the run's (its config's), the evaluation's own.
    """
    held: str | None = stored.get(CALIBRATION_KEY)
    return backend(name).calibration_before_names if held is None else held
