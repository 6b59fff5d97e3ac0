"""The paper's perception on the robot: a ceiling RGB-D camera, colour detections, distances.

The paper's robot sees "the images from an RGB-D camera located on the ceiling of the room and
binary sensors associated with buttons being pushed", detects the objects and re-describes
them as distances between each object and the end effector. :class:`CameraPipeline` does
that on one RGB-D frame of the ceiling camera (:class:`CameraConfig`): each cap is found by
its colour (the colour it shows, lit or dim, which the button's binary sensor says), the
end effector by a marker of its own colour on the hand, each as the largest connected
component of its colour mask (OpenCV), among the pixels whose depth puts them at the
objects' height over the table. A detection is back-projected with the camera's intrinsics
and the depth to a 3-D centre (both objects are spheres of known radius: the centre lies
one radius below the topmost visible point, the nearest to a camera looking down), then
moved to the point the task measures from (the wrist, a cap's press point). A button not
detected is reported by :attr:`CameraConfig.missing`: its last seen distance, or NaN.

Only this module and the robot backend import OpenCV (``cv2``, which robosuite requires).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from .ceiling import (  # the camera's settings, re-exported
    MISS_REASONS,
    OCCLUDED,
    OUT_OF_VIEW,
    SEEN,
    CameraConfig,
    Detections,
    camera_config,
)
from .world import BUTTON_RGB

__all__ = [
    "MISS_REASONS",
    "OCCLUDED",
    "OUT_OF_VIEW",
    "SEEN",
    "CameraConfig",
    "CameraPipeline",
    "Detections",
    "Frame",
    "camera_config",
    "draw_detections",
    "indistinct_colours",
]

MARKER_RGB = (140, 255, 0)  # chartreuse: a hue no button and no part of Baxter has
MARKER_RADIUS = 0.018  # metres: the sphere on the back of the hand
HUE_TOLERANCE = 7  # OpenCV hue units (0..179: 2 degrees each) either side of the expected
MIN_SATURATION = 110  # of 255: the table, the floor and the arm's greys and blacks fall below
MIN_VISIBLE = 0.25  # a detection needs this fraction of the object's full silhouette


@dataclass
class Frame:
    """One RGB-D frame: ``rgb`` ``(H, W, 3)`` uint8, ``depth`` ``(H, W)`` float32 metres along
    the optical axis; ``cam_pos`` ``(3,)`` and ``cam_mat`` ``(3, 3)`` (columns: the camera's
    x, y, z axes in the world; it looks along -z)."""

    rgb: np.ndarray
    depth: np.ndarray
    cam_pos: np.ndarray
    cam_mat: np.ndarray


def _hsv(rgb: tuple[float, float, float]) -> np.ndarray:
    """OpenCV's HSV (H 0..179) of one RGB colour given in 0..255."""
    pixel = np.clip(np.array([[rgb]], dtype=np.float64), 0, 255).astype(np.uint8)
    return cv2.cvtColor(pixel, cv2.COLOR_RGB2HSV)[0, 0].astype(np.int64)


def indistinct_colours(names: Sequence[str], dim: float) -> str | None:
    """Why the camera cannot tell the buttons ``names`` apart, or ``None``: a colour too pale
    to pass the saturation floor, or two colours (lit, or dim) whose hue bands overlap (a lit
    one's with the hand's marker too). Unknown names are grey."""
    rgb = {name: np.array(BUTTON_RGB.get(name, (200, 200, 200)), dtype=float) for name in names}
    looks = {
        "lit": {name: _hsv(tuple(c)) for name, c in rgb.items()},
        "dim": {name: _hsv(tuple(dim * c + 0.05 * 255)) for name, c in rgb.items()},
    }
    for name, hsv in looks["lit"].items():
        if hsv[1] < MIN_SATURATION or looks["dim"][name][1] < MIN_SATURATION:
            return f"{name} is too pale for the camera (saturation under {MIN_SATURATION}/255)"
    looks["lit"]["the hand's marker"] = _hsv(MARKER_RGB)
    for state, hues in looks.items():
        for (a, ha), (b, hb) in itertools.combinations(hues.items(), 2):
            gap = abs(int(ha[0]) - int(hb[0]))
            if min(gap, 180 - gap) <= 2 * HUE_TOLERANCE:
                return f"{a} and {b} are too close in hue for the camera ({state})"
    return None


class CameraPipeline:
    """Detections and their 3-D centres from the ceiling camera's frames.

    :param config: the camera.
    :param names: the buttons' names (their colours are ``world.BUTTON_RGB``'s).
    :param cap_radius: the caps' radius (spheres), metres.
    :param cap_to_press: ``(3,)`` from a cap's centre to the point the task calls its
        position (the probe's depth straight up).
    :param marker_to_wrist: ``(3,)`` from the marker's centre to the wrist (the grip site),
        with the hand pointing down as the controller holds it.
    :param dim: the brightness factor of an unlit cap (``baxter.DIM``), for its colour.
    :param cap_band: ``(low, high)`` world heights of the pixels that can be caps (the
        buttons stand on the table: their visible halves lie between the heights the task's
        caps can have).
    :param marker_band: the same for the marker (the wrist's workspace raised to it).
    """

    def __init__(
        self,
        config: CameraConfig,
        names: tuple[str, ...],
        cap_radius: float,
        cap_to_press: np.ndarray,
        marker_to_wrist: np.ndarray,
        dim: float,
        cap_band: tuple[float, float],
        marker_band: tuple[float, float],
    ) -> None:
        self.config = config
        self.names = names
        self.cap_radius = cap_radius
        self.cap_to_press = np.asarray(cap_to_press, dtype=np.float64)
        self.marker_to_wrist = np.asarray(marker_to_wrist, dtype=np.float64)
        self.cap_band, self.marker_band = cap_band, marker_band
        rgb = np.array([BUTTON_RGB.get(name, (200, 200, 200)) for name in names], dtype=float)
        # lit: the button's colour; dim: DIM of it plus 0.05 (baxter.button_rgba)
        self._hue_lit = np.array([_hsv(tuple(c))[0] for c in rgb])
        self._hue_dim = np.array([_hsv(tuple(dim * c + 0.05 * 255))[0] for c in rgb])
        self._hue_marker = int(_hsv(MARKER_RGB)[0])
        f = config.focal()
        h, w = config.height, config.width
        # a pixel's ray in the camera frame per unit of depth: (x, y, -1)
        us, vs = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
        self._ray_x = ((us - w / 2.0) / f).astype(np.float32)
        self._ray_y = (-(vs - h / 2.0) / f).astype(np.float32)
        self._kernel = np.ones((3, 3), np.uint8)

    # --- geometry --------------------------------------------------------------------------

    def project(self, frame: Frame, points: np.ndarray) -> np.ndarray:
        """``(k, 2)`` pixel coordinates ``(u, v)`` of world ``points`` ``(k, 3)`` (NaN behind
        the camera)."""
        local = (np.asarray(points, dtype=np.float64) - frame.cam_pos) @ frame.cam_mat
        depth = -local[:, 2]
        f, h, w = self.config.focal(), self.config.height, self.config.width
        with np.errstate(divide="ignore", invalid="ignore"):
            u = w / 2.0 + f * local[:, 0] / depth
            v = h / 2.0 - f * local[:, 1] / depth
        uv = np.column_stack([u, v])
        uv[depth <= 0] = np.nan
        return uv

    def back_project(self, frame: Frame, u: float, v: float, depth: float) -> np.ndarray:
        """The world point at pixel ``(u, v)`` (continuous coordinates) and ``depth``."""
        f, h, w = self.config.focal(), self.config.height, self.config.width
        local = np.array([(u - w / 2.0) / f * depth, -(v - h / 2.0) / f * depth, -depth])
        return np.asarray(frame.cam_pos + frame.cam_mat @ local)

    def heights(self, frame: Frame) -> np.ndarray:
        """``(H, W)`` world height of every pixel's surface."""
        m = frame.cam_mat
        z = m[2, 0] * self._ray_x + m[2, 1] * self._ray_y - m[2, 2]
        return np.asarray(frame.cam_pos[2] + z * frame.depth)

    # --- detection -------------------------------------------------------------------------

    def _mask(self, hsv: np.ndarray, hue: int, bright: bool, band: np.ndarray) -> np.ndarray:
        diff = np.abs(hsv[..., 0].astype(np.int16) - hue)
        diff = np.minimum(diff, 180 - diff)
        value = hsv[..., 2]
        lit = value >= 110 if bright else (value < 110) & (value >= 20)
        mask = (diff <= HUE_TOLERANCE) & (hsv[..., 1] >= MIN_SATURATION) & lit & band
        return cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, self._kernel)

    def _sphere(
        self, frame: Frame, mask: np.ndarray, radius: float
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """The centre of the sphere of ``radius`` seen as the largest component of ``mask``
        (``None`` when it shows under :data:`MIN_VISIBLE` of its silhouette), and its
        centroid in pixels."""
        count, labels, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
        if count < 2:
            return None
        best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        area = int(stats[best, cv2.CC_STAT_AREA])
        # OpenCV's centroids count from pixel centres; ours from pixel corners (project()).
        u, v = (float(c) + 0.5 for c in centroids[best])
        # The surface point on the centroid's ray: the median depth of the component's pixels
        # next to the centroid (its edges blend other surfaces), else of the whole component.
        rows, cols = np.nonzero(labels == best)
        near = (np.abs(cols + 0.5 - u) <= 1.5) & (np.abs(rows + 0.5 - v) <= 1.5)
        depths = frame.depth[rows[near], cols[near]] if near.any() else frame.depth[rows, cols]
        surface = self.back_project(frame, u, v, float(np.median(depths)))
        ray = surface - frame.cam_pos
        distance = float(np.linalg.norm(ray))
        # The centroid's ray goes through the sphere's centre, one radius behind the surface.
        full = np.pi * (radius * self.config.focal() / (distance + radius)) ** 2
        if area < MIN_VISIBLE * full:
            return None
        return surface + radius * ray / distance, np.array([u, v])

    def detect(self, frame: Frame, lit: np.ndarray, true_caps: np.ndarray) -> Detections:
        """Detect the caps and the marker in ``frame``.

        :param lit: ``(n,)`` bool, the binary sensors: which colour each cap shows.
        :param true_caps: ``(n, 3)`` the caps' centres in the simulator, used only to say why
            a cap was missed (out of the image, or in it and hidden).
        """
        hsv = cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2HSV)
        height = self.heights(frame)
        band = (height > self.cap_band[0]) & (height < self.cap_band[1])
        n = len(self.names)
        buttons = np.full((n, 3), np.nan)
        status = np.full(n, OCCLUDED, dtype=np.int64)
        pixels = np.full((n + 1, 2), np.nan)
        for b in range(n):
            hue = int(self._hue_lit[b] if lit[b] else self._hue_dim[b])
            mask = self._mask(hsv, hue, bool(lit[b]), band)
            found = self._sphere(frame, mask, self.cap_radius)
            if found is not None:
                buttons[b] = found[0] + self.cap_to_press
                pixels[b] = found[1]
                status[b] = SEEN
        uv = self.project(frame, true_caps)
        w, h = self.config.width, self.config.height
        outside = ~((uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h))
        status[(status != SEEN) & outside] = OUT_OF_VIEW
        wrist = np.full(3, np.nan)
        band = (height > self.marker_band[0]) & (height < self.marker_band[1])
        marker = self._sphere(frame, self._mask(hsv, self._hue_marker, True, band), MARKER_RADIUS)
        if marker is not None:
            wrist = marker[0] + self.marker_to_wrist
            pixels[n] = marker[1]
        return Detections(buttons, status, wrist, pixels)


def draw_detections(rgb: np.ndarray, detections: Detections, names: tuple[str, ...]) -> np.ndarray:
    """A copy of ``rgb`` with each detection circled and named (the marker as ``wrist``)."""
    image = np.ascontiguousarray(rgb.copy())
    labels = (*names, "wrist")
    for label, (u, v) in zip(labels, detections.pixels, strict=True):
        if np.isnan(u):
            continue
        centre = (int(u), int(v))
        cv2.circle(image, centre, 9, (255, 255, 255), 1, cv2.LINE_AA)
        cv2.putText(
            image,
            label,
            (centre[0] + 10, centre[1] + 4),
            cv2.FONT_HERSHEY_PLAIN,
            0.8,
            (255, 255, 255),
            1,
            cv2.LINE_AA,
        )
    return image
