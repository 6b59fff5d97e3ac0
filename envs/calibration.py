"""Names of the backends' calibrations, stored with every result a run or an evaluation
makes, so that results of an older calibration are never resumed into, or kept beside, new
ones. Bump a name whenever what a backend does with an action changes."""

from __future__ import annotations

KINEMATIC_CALIBRATION = "point-wrist-1"
# The robot (envs/baxter.py): what presses (the stylus), the caps, the press window and the
# controller's defaults. Runs made before names were stored used the fingers' calibration.
ROBOT_CALIBRATION = "stylus-2026-12-14"
ROBOT_BEFORE_NAMES = "fingers-2026-12-13"


def backend_calibration(backend: str) -> str:
    """The current calibration of ``backend`` (``kinematic`` or ``robosuite``)."""
    return ROBOT_CALIBRATION if backend == "robosuite" else KINEMATIC_CALIBRATION


def stored_calibration(backend: str, stored: str | None) -> str:
    """The calibration a result was made under: ``stored``, or for results that store none
    (made before names were stored), the robot's fingers or the kinematic world as it is."""
    if stored is not None:
        return stored
    return ROBOT_BEFORE_NAMES if backend == "robosuite" else KINEMATIC_CALIBRATION
