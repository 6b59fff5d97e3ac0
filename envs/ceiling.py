"""The ceiling camera's settings and what a frame's detections are, shared by the robot's
camera (``camera.py``, which needs OpenCV) and the twin's model of it (``camera_model.py``,
NumPy alone)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

#: why a button has no detection in a frame: seen (0), hidden by the arm (1), out of view (2)
SEEN, OCCLUDED, OUT_OF_VIEW = 0, 1, 2
MISS_REASONS = ("seen", "occluded", "out_of_view")


@dataclass(frozen=True)
class CameraConfig:
    """The ceiling camera and what the pipeline reports for a button it does not see.

    :param width: image width in pixels.
    :param height: image height in pixels.
    :param rate_hz: frames per second; at most the control frequency (5 Hz): between two
        frames the perception is the last frame's.
    :param fovy: vertical field of view, degrees.
    :param position: ``(x, y, z)`` of the camera in metres: on the ceiling (2.2 m up), above
        the table's far side from the robot, so that it sees the caps past the hand hanging
        over them (from straight above the hand, its forearm hides the cap under it).
    :param look_at: the point the optical axis goes through (the middle of the caps); the
        image's top is the world's +y.
    :param missing: what a button that is not detected reports: ``last`` (the distance and
        offset of its last detection, NaN until it has one) or ``nan`` (NaN, as a field an
        agent may not see; agents then read it as missing).
    """

    width: int = 160
    height: int = 160
    rate_hz: float = 5.0
    fovy: float = 30.0
    position: tuple[float, float, float] = (0.55, -0.2, 2.2)
    look_at: tuple[float, float, float] = (0.075, -0.2, 0.78)
    missing: Literal["last", "nan"] = "last"

    def __post_init__(self) -> None:
        if self.width < 16 or self.height < 16:
            raise ValueError(
                f"the camera needs at least 16x16 pixels, not {self.width}x{self.height}"
            )
        if not 0.0 < self.fovy < 180.0:
            raise ValueError(f"fovy must be in (0, 180) degrees, not {self.fovy}")
        if self.rate_hz <= 0:
            raise ValueError(f"rate_hz must be positive, not {self.rate_hz}")
        if np.allclose(self.position, self.look_at) or np.allclose(
            np.cross(np.subtract(self.position, self.look_at), [0.0, 1.0, 0.0]), 0.0
        ):
            raise ValueError("the camera must look at a point away from it, not along y")
        if self.missing not in ("last", "nan"):
            raise ValueError(f"missing must be 'last' or 'nan', not {self.missing!r}")

    def xyaxes(self) -> np.ndarray:
        """``(6,)`` MJCF ``xyaxes`` of the camera: its x and y axes in the world (it looks
        along its -z, from ``position`` to ``look_at``; y as close to the world's +y as
        that allows)."""
        z = np.subtract(self.position, self.look_at).astype(float)
        z /= np.linalg.norm(z)
        x = np.cross([0.0, 1.0, 0.0], z)
        x /= np.linalg.norm(x)
        return np.concatenate([x, np.cross(z, x)])

    def focal(self) -> float:
        """Focal length in pixels (MuJoCo's pixels are square; ``fovy`` is vertical)."""
        return 0.5 * self.height / float(np.tan(np.radians(self.fovy) / 2.0))


@dataclass
class Detections:
    """What one frame gave: centres ``(n, 3)`` (NaN where not detected), ``status`` ``(n,)``
    (:data:`SEEN`, :data:`OCCLUDED`, :data:`OUT_OF_VIEW`), the wrist ``(3,)`` (NaN when its
    marker is not seen), and each detection's centroid ``(n + 1, 2)`` in pixels (``u, v``;
    the marker last) for drawing."""

    buttons: np.ndarray
    status: np.ndarray
    wrist: np.ndarray
    pixels: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))


def camera_config(value: CameraConfig | Mapping[str, Any] | None) -> CameraConfig:
    """A :class:`CameraConfig` from itself, its fields as a mapping, or ``None`` (defaults)."""
    if value is None:
        return CameraConfig()
    if isinstance(value, CameraConfig):
        return value
    fields = dict(value)
    if "position" in fields:
        fields["position"] = tuple(float(x) for x in fields["position"])
    return CameraConfig(**fields)
