"""The twin's model of the robot's ceiling camera: camera-like perception at the twin's speed.

The robot's camera (``camera.py``) loses sight of a cap when the arm hangs between the camera
and the cap, and of every cap when it leaves the image; what it detects is off by a few
millimetres to centimetres. :class:`CameraModelWorld` is the kinematic twin with that
perception, every figure of it fitted to the robot's camera (:class:`CameraModel`, fitted by
``hgrail_bench/analysis/camera_fit.py`` and committed as ``camera_model.json`` beside this
module). At every control step, for every world of the batch and every button:

- **out of view**: the cap's centre projects outside the image of the camera that
  :class:`~hgrail_bench.envs.ceiling.CameraConfig` describes (its position, where it looks,
  its field of view and image size): geometry, nothing drawn;
- **occluded**: with probability ``sigmoid((radius - gap) / width)``, where ``gap`` is the
  distance between the camera's ray to the cap's centre (a segment) and the arm (a segment
  from the probe's tip up along the hand, ``arm_length`` above the wrist);
- **the wrist's marker missed**: when it (``marker_height`` above the wrist) projects outside
  the image, and otherwise with probability ``marker_miss``;
- **the distance's error**: drawn from the robot's measured errors of detected distances at
  that true distance (their quantiles in each distance bin, interpolated), scaled by the
  button's factor; the cap is perceived that far along the line from the wrist through it, so
  that a seen cap's distance is off by exactly the draw and its offset keeps its direction.

A button or a wrist not detected is reported as the robot's camera reports it
(``CameraConfig.missing``): its last detected position (NaN until it has one; a move of the
caps forgets theirs) or NaN. The draws are made when the world steps or resets, from one
stream per world of the batch (``SeedSequence(seed).spawn(batch_size)``: world ``b`` draws
the same numbers whatever the batch's size), so the same seed gives the same perception.
"""

from __future__ import annotations

import functools
import hashlib
import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .ceiling import OCCLUDED, OUT_OF_VIEW, SEEN, CameraConfig, Detections, camera_config
from .kinematic import KinematicWorld
from .task import ButtonTask
from .world import Perception

#: the fitted model the twin loads by default (``hgrail-bench bench --backend robosuite
#: --camera --fit-twin``)
DEFAULT_MODEL = Path(__file__).with_name("camera_model.json")


def model_digest(path: str | Path | None = None) -> str:
    """The fitted model's identity: the SHA-256 (16 hex digits) of its file (default: the
    committed fit). A config with ``perception: camera_model`` hashes it, so that a refit is
    a new experiment."""
    return hashlib.sha256(Path(path or DEFAULT_MODEL).read_bytes()).hexdigest()[:16]


@dataclass(frozen=True)
class CameraModel:
    """The fitted figures of the twin's camera model.

    :param distance_bins: the lower edges of the distance bins, metres (the last is open).
    :param levels: the quantile levels of ``quantiles``, increasing from 0 to 1.
    :param quantiles: per bin, the signed error of a detected distance (camera minus
        simulator, metres) at each level.
    :param button_scale: per button name, the factor its errors are drawn with (a button the
        fit did not see: 1).
    :param arm_length: metres of the arm segment above the wrist (it starts ``cap_depth``
        below the wrist, at the probe's tip).
    :param occlusion_radius: the gap between the arm and the camera's ray at which a cap is
        hidden half of the time, metres.
    :param occlusion_width: how sharply the chance of hiding falls with the gap, metres.
    :param marker_miss: the chance that the wrist's marker is not detected in a frame where
        it lies in the image.
    :param marker_height: the marker above the wrist, metres (the robot's hand points down).
    :param cap_depth: a cap's centre below its press point (the task's position), metres.
    :param source: how the figures were made (the command, the calibration, the steps).
    """

    distance_bins: tuple[float, ...]
    levels: tuple[float, ...]
    quantiles: tuple[tuple[float, ...], ...]
    button_scale: Mapping[str, float]
    arm_length: float
    occlusion_radius: float
    occlusion_width: float
    marker_miss: float
    marker_height: float
    cap_depth: float
    source: Mapping[str, Any]

    def __post_init__(self) -> None:
        if len(self.quantiles) != len(self.distance_bins):
            raise ValueError("a camera model needs one row of quantiles per distance bin")
        if any(len(row) != len(self.levels) for row in self.quantiles):
            raise ValueError("a camera model's quantile rows need one value per level")
        if self.occlusion_width <= 0 or not 0.0 <= self.marker_miss <= 1.0:
            raise ValueError("a camera model needs occlusion_width > 0, marker_miss in [0, 1]")

    @classmethod
    def load(cls, path: str | Path = DEFAULT_MODEL) -> CameraModel:
        """The model saved at ``path`` (default: the committed fit)."""
        data = json.loads(Path(path).read_text())
        return cls(
            distance_bins=tuple(data["distance_bins"]),
            levels=tuple(data["levels"]),
            quantiles=tuple(tuple(row) for row in data["quantiles"]),
            button_scale=dict(data["button_scale"]),
            arm_length=float(data["arm_length"]),
            occlusion_radius=float(data["occlusion_radius"]),
            occlusion_width=float(data["occlusion_width"]),
            marker_miss=float(data["marker_miss"]),
            marker_height=float(data["marker_height"]),
            cap_depth=float(data["cap_depth"]),
            source=dict(data.get("source", {})),
        )

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        data["button_scale"] = dict(self.button_scale)
        data["source"] = dict(self.source)
        return data


def segment_gaps(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """The distance between segments ``a0-a1`` and ``b0-b1`` (broadcast over leading axes,
    points on the last), in closed form with the parameters clamped to the segments."""
    u, v, w = a1 - a0, b1 - b0, a0 - b0
    a, b, c = (u * u).sum(-1), (u * v).sum(-1), (v * v).sum(-1)
    d, e = (u * w).sum(-1), (v * w).sum(-1)
    denominator = a * c - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(denominator > 1e-12, (b * e - c * d) / denominator, 0.0)
    s = np.clip(s, 0.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(c > 1e-12, (b * s + e) / c, 0.0)
    t = np.clip(t, 0.0, 1.0)
    # s again for the clamped t (the nearest point of a to b's), then the gap
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.clip(np.where(a > 1e-12, (b * t - d) / a, 0.0), 0.0, 1.0)
    gap = w + s[..., None] * u - t[..., None] * v
    return np.asarray(np.sqrt((gap * gap).sum(-1)))


@functools.lru_cache(maxsize=64)
def _camera_axes(config: CameraConfig) -> np.ndarray:
    """``(3, 3)`` the camera's x, y and z axes in the world, as columns (computed once)."""
    axes = config.xyaxes()
    x, y = axes[:3], axes[3:]
    matrix = np.column_stack([x, y, np.cross(x, y)])
    matrix.flags.writeable = False
    return matrix


def project(config: CameraConfig, points: np.ndarray) -> np.ndarray:
    """``(..., 2)`` pixel coordinates ``(u, v)`` of world ``points`` ``(..., 3)`` in the image
    of ``config``'s camera (NaN behind it), as ``CameraPipeline.project`` computes them."""
    offsets = np.asarray(points, dtype=np.float64) - np.asarray(config.position)
    local = offsets @ _camera_axes(config)
    depth = -local[..., 2]
    f, h, w = config.focal(), config.height, config.width
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.stack(
            [w / 2.0 + f * local[..., 0] / depth, h / 2.0 - f * local[..., 1] / depth], -1
        )
    uv[depth <= 0] = np.nan
    return uv


def in_view(config: CameraConfig, points: np.ndarray) -> np.ndarray:
    """Whether each of ``points`` ``(..., 3)`` projects inside ``config``'s image."""
    uv = project(config, points)
    with np.errstate(invalid="ignore"):
        return np.asarray(
            (uv[..., 0] >= 0)
            & (uv[..., 0] < config.width)
            & (uv[..., 1] >= 0)
            & (uv[..., 1] < config.height)
        )


def arm_gaps(
    camera: np.ndarray | tuple[float, float, float],
    wrist: np.ndarray,
    caps: np.ndarray,
    arm_length: float,
    tip_depth: float,
) -> np.ndarray:
    """``(..., n)`` the gap between the arm (from ``tip_depth`` below each ``wrist``
    ``(..., 3)`` to ``arm_length`` above it) and the ray from ``camera`` ``(3,)`` to each cap
    centre (``caps`` ``(n, 3)``, or ``(..., n, 3)``)."""
    up = np.array([0.0, 0.0, 1.0])
    tip = (wrist - tip_depth * up)[..., None, :]
    top = (wrist + arm_length * up)[..., None, :]
    return segment_gaps(tip, top, np.asarray(camera, dtype=np.float64), caps)


def occlusion_chance(gaps: np.ndarray, radius: float, width: float) -> np.ndarray:
    """The chance that a cap is hidden, for the arm's ``gaps`` to the ray to it: the
    logistic curve of centre ``radius`` and ``width``."""
    z = np.clip((radius - gaps) / width, -50.0, 50.0)
    return np.asarray(1.0 / (1.0 + np.exp(-z)))


def distance_errors(
    model: CameraModel, distances: np.ndarray, names: tuple[str, ...], uniforms: np.ndarray
) -> np.ndarray:
    """The signed errors drawn for true ``distances`` ``(B, n)`` from ``uniforms`` (the same
    shape, in ``[0, 1)``): the inverse of the bin's measured distribution, scaled by the
    button's factor."""
    bins = np.searchsorted(np.asarray(model.distance_bins), distances, side="right") - 1
    bins = np.clip(bins, 0, len(model.distance_bins) - 1)
    levels = np.asarray(model.levels)
    table = np.asarray(model.quantiles)
    errors = np.empty_like(distances)
    for k in range(len(table)):
        where = bins == k
        errors[where] = np.interp(uniforms[where], levels, table[k])
    scale = np.array([model.button_scale.get(name, 1.0) for name in names])
    return np.asarray(errors * scale)


class CameraModelWorld(KinematicWorld):
    """The kinematic twin perceiving through the model of the robot's ceiling camera.

    :param task: buttons, home, workspace, step size and schedule.
    :param batch_size: number of worlds stepped together.
    :param ceiling: the camera (its position, view and ``missing`` policy), as the robot's.
    :param model: the fitted figures (default: the committed fit, :data:`DEFAULT_MODEL`).
    :param seed: seeds the draws (``None``: fresh entropy); :meth:`seed` again later.
    """

    def __init__(
        self,
        task: ButtonTask,
        batch_size: int = 1,
        ceiling: CameraConfig | Mapping[str, Any] | None = None,
        model: CameraModel | None = None,
        seed: int | None = None,
    ) -> None:
        self.ceiling = camera_config(ceiling)
        self.model = model if model is not None else CameraModel.load()
        n = task.n
        self._uniforms = np.zeros((batch_size, 2 * n + 1))
        self._seen_caps = np.full((batch_size, n, 3), np.nan)
        self._seen_wrist = np.full((batch_size, 3), np.nan)
        self._status = np.zeros((batch_size, n), dtype=np.int64)
        self._found_caps = np.full((batch_size, n, 3), np.nan)
        self._found_wrist = np.full((batch_size, 3), np.nan)
        self._view: Perception | None = None
        self._caps_in_view: np.ndarray | None = None
        self.seed(seed)
        super().__init__(task, batch_size)

    def seed(self, seed: int | None = None) -> None:
        """Restart the draws: world ``b`` of the batch from ``SeedSequence(seed)``'s child ``b``."""
        children = np.random.SeedSequence(seed).spawn(len(self._uniforms))
        self._rngs = [np.random.default_rng(child) for child in children]

    def noise_state(self) -> dict[str, Any]:
        """What the next perceptions depend on beside the world's geometry: the streams'
        states and what was last seen (a checkpoint's), for :meth:`set_noise_state`."""
        return {
            "rngs": [rng.bit_generator.state for rng in self._rngs],
            "seen_caps": self._seen_caps.copy(),
            "seen_wrist": self._seen_wrist.copy(),
        }

    def set_noise_state(self, state: Mapping[str, Any]) -> None:
        for rng, saved in zip(self._rngs, state["rngs"], strict=True):
            rng.bit_generator.state = saved
        self._seen_caps[:] = state["seen_caps"]
        self._seen_wrist[:] = state["seen_wrist"]

    # --- the world's hooks ------------------------------------------------------------------

    def reset(self, lit: np.ndarray | None = None) -> Perception:
        super().reset(lit)
        self._frame(np.ones(self.batch_size, dtype=bool))  # a frame of the arm at home
        return self.perceive()

    def reset_where(self, mask: np.ndarray, lit: np.ndarray | None = None) -> Perception:
        mask = np.asarray(mask, dtype=bool).reshape(self.batch_size)
        super().reset_where(mask, lit)
        self._frame(mask)
        return self.perceive()

    def _move(self, actions: np.ndarray) -> np.ndarray:
        pressed = super()._move(actions)
        self._frame(np.ones(self.batch_size, dtype=bool))
        return pressed

    def _on_positions_changed(self) -> None:
        super()._on_positions_changed()
        self._seen_caps[:] = np.nan  # what was seen of the caps is no longer where it was
        self._caps_in_view = None
        self._frame(np.zeros(self.batch_size, dtype=bool))  # the same draws, the new caps

    # --- the model --------------------------------------------------------------------------

    def _frame(self, draw: np.ndarray) -> None:
        """A frame of every world, with new draws for the worlds where ``draw`` holds (those
        that stepped or reset) and the last draws for the others (their perception stays)."""
        for b in np.flatnonzero(draw):
            self._uniforms[b] = self._rngs[b].random(self._uniforms.shape[1])
        n, model, config = self.task.n, self.model, self.ceiling
        u_hide, u_error = self._uniforms[:, :n], self._uniforms[:, n : 2 * n]
        caps = self.positions - model.cap_depth * np.array([0.0, 0.0, 1.0])
        if self._caps_in_view is None:  # the caps' pixels change only when the caps move
            self._caps_in_view = in_view(config, caps)
        visible = np.broadcast_to(self._caps_in_view, (self.batch_size, n))
        gaps = arm_gaps(config.position, self.wrist, caps, model.arm_length, model.cap_depth)
        hidden = u_hide < occlusion_chance(gaps, model.occlusion_radius, model.occlusion_width)
        self._status = np.where(visible, np.where(hidden, OCCLUDED, SEEN), OUT_OF_VIEW)
        seen = self._status == SEEN
        error = distance_errors(model, self._distances, self.task.names, u_error)
        with np.errstate(divide="ignore", invalid="ignore"):
            along = np.where(
                self._distances[..., None] > 1e-9,
                self._offsets / self._distances[..., None],
                np.array([0.0, 0.0, 1.0]),
            )
        found = self.positions[None] + error[..., None] * along
        self._found_caps = np.where(seen[..., None], found, np.nan)
        marker_point = self.wrist + model.marker_height * np.array([0.0, 0.0, 1.0])
        marker = in_view(config, marker_point) & (self._uniforms[:, 2 * n] >= model.marker_miss)
        self._found_wrist = np.where(marker[:, None], self.wrist, np.nan)
        if config.missing == "last":
            self._seen_caps[seen] = found[seen]
            self._seen_wrist[marker] = self.wrist[marker]
            caps_seen, wrist_seen = self._seen_caps, self._seen_wrist
        else:
            caps_seen, wrist_seen = self._found_caps, self._found_wrist
        offsets = caps_seen - wrist_seen[:, None, :]
        self._view = Perception(
            wrist_seen.copy(), offsets, np.linalg.norm(offsets, axis=-1), self.lit
        )

    def perceive(self) -> Perception:
        view = self._view
        if view is None:  # during the twin's own construction (its first reset draws)
            return super().perceive()
        # the binary sensors are read at every call, the camera at every step
        return Perception(
            view.wrist.copy(), view.offsets.copy(), view.distances.copy(), self.lit.copy()
        )

    def simulator_perception(self) -> Perception:
        """The wrist and the caps where the twin has them (``simulator`` perception)."""
        return super().perceive()

    def camera_detections(self, index: int = 0) -> Detections:
        """What the model detected in world ``index``'s latest frame, as the robot's pipeline
        reports it (``pixels`` left empty)."""
        return Detections(
            self._found_caps[index].copy(),
            self._status[index].copy(),
            self._found_wrist[index].copy(),
        )
