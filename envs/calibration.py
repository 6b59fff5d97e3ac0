"""Names of the backends' calibrations, stored with every result a run or an evaluation
makes, so that results of an older calibration are never resumed into, or kept beside, new
ones. The names are the backends' entries (``backends.py``): bump one whenever what a backend
does with an action changes."""

from __future__ import annotations

from .backends import backend


def backend_calibration(name: str) -> str:
    """The current calibration of backend ``name`` (``kinematic`` or ``robosuite``)."""
    return backend(name).calibration


def stored_calibration(name: str, stored: str | None) -> str:
    """The calibration a result was made under: ``stored``, or for results that store none
    (made before names were stored), the robot's fingers or the kinematic world as it is."""
    if stored is not None:
        return stored
    return backend(name).calibration_before_names
