"""The backends of the button world, one entry each: what a config's ``backend:`` names.

A backend is a :class:`~hgrail_bench.envs.world.World` (``world.py``: ``reset``, ``step``,
``perceive``, ``render``) plus what the rest of the suite needs to know about it, here and
nowhere else: how to build it (its module imported only then: the robot's imports robosuite
and MuJoCo, seconds), whether it steps many worlds at once, the name of its calibration, what
recording frames asks of it, whether it needs an OpenGL library, its Gymnasium id, its
rough speed, and its part in the benchmark: the kinematic twin (whose figures need no
calibration stamp), the transfer target (where a twin's final agents are re-evaluated),
whether it has the ceiling camera. Adding a backend is one entry in :data:`BACKENDS`
(``docs/development.md``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, Protocol

from .kinematic import KinematicWorld
from .task import ButtonTask
from .world import World


class WorldFactory(Protocol):
    def __call__(self, task: ButtonTask, batch_size: int, **kwargs: Any) -> World: ...


@dataclass(frozen=True)
class Backend:
    """One backend.

    :param make: ``(task, batch_size, **kwargs) -> World``; the keyword arguments are the
        backend's own (``backend_kwargs`` of the Gymnasium environment).
    :param batched: it steps ``batch_size`` worlds at once (the protocol's evaluation world
        then holds one world per goal); otherwise it steps one world (``batch_size`` 1).
    :param calibration: the name stored with every result it makes, so that results of an
        older calibration are never resumed into, or kept beside, new ones. Bump it whenever
        what the backend does with an action changes.
    :param calibration_before_names: the calibration of results that store none (made before
        names were stored).
    :param render_kwargs: what ``render`` passes the world so that it can draw frames.
    :param needs_gl: it loads an OpenGL library (``MUJOCO_GL``), which ``run`` checks first.
    :param gym_id: its Gymnasium environment, registered as ``hgrail_bench/<gym_id>``.
    :param steps_per_s: world steps per second of one worker, whole protocol (training and
        evaluation): a rough figure for the budget warning of ``run``.
    :param twin: the fast kinematic twin of the robot: its figures need no calibration stamp
        (a submission trained on it names none; one trained on any other backend names the
        calibration it was trained under), and ``bench --backend`` times it as the twin;
        exactly one backend is (:func:`twin_backend`).
    :param transfer_target: where a twin's final agents are re-evaluated for a transfer score
        (``leaderboard/transfer.py``; ``bench --backend`` measures the twin's fidelity to
        it); exactly one backend is (:func:`transfer_backend`).
    :param camera: it has the ceiling RGB-D camera, so a config may ask for
        ``world.perception: camera``.
    :param camera_model: it has the model of the robot's camera fitted to it
        (``camera_model.py``), so a config may ask for ``world.perception: camera_model``.
    """

    make: WorldFactory
    batched: bool
    calibration: str
    calibration_before_names: str
    gym_id: str
    steps_per_s: float
    render_kwargs: Mapping[str, Any] = field(default_factory=dict)
    needs_gl: bool = False
    twin: bool = False
    transfer_target: bool = False
    camera: bool = False
    camera_model: bool = False


def _kinematic(
    task: ButtonTask,
    batch_size: int,
    perception: str = "simulator",
    ceiling: Any = None,
    seed: int | None = None,
    **kwargs: Any,
) -> World:
    if perception == "camera_model":  # the model of the robot's camera (camera_model.py)
        from .camera_model import CameraModelWorld

        return CameraModelWorld(task, batch_size, ceiling=ceiling, seed=seed)
    if perception != "simulator":
        raise ValueError(
            f"the twin's perception is 'simulator' or 'camera_model', not {perception!r}"
            + (" (the robot's camera: backend='robosuite')" if perception == "camera" else "")
        )
    if ceiling is not None or seed is not None:
        raise ValueError("ceiling and seed are options of the twin's perception='camera_model'")
    return KinematicWorld(task, batch_size)


def _robosuite(task: ButtonTask, batch_size: int, **kwargs: Any) -> World:
    from .baxter import BaxterWorld  # late: robosuite and MuJoCo (seconds)

    return BaxterWorld(task, **kwargs)


#: every backend, by the name a config gives: the first is the default
BACKENDS: dict[str, Backend] = {
    # the kinematic twin (kinematic.py): a point wrist, batched in NumPy. Speed: H-GRAIL on
    # exp1 (1,337 and M-GRAIL 1,249 on a shared 2-core machine: ``hgrail-bench run
    # configs/exp1.yaml --systems hgrail,mgrail --seeds 1 --epochs 20``, ``timing/``).
    "kinematic": Backend(
        make=_kinematic,
        batched=True,
        calibration="point-wrist-1",
        calibration_before_names="point-wrist-1",
        gym_id="Buttons-v0",
        steps_per_s=1300.0,
        twin=True,
        camera_model=True,
    ),
    # the robosuite Baxter (baxter.py): what presses (the stylus), the caps, the press window,
    # the press rule's release, the arm's posture and the controller's defaults; runs made
    # before names were stored used the fingers. stylus-2026-12-14: any contact onset pressed
    # and the elbow was turned in (baxter.py, RELEASE_STEPS and HAND_DOWN_SEED).
    # Speed: docs/speed.md's whole H-GRAIL run on the reference machine (158 control steps/s;
    # 279 on a faster CPU under today's calibration). It renders offscreen only
    # when asked to.
    "robosuite": Backend(
        make=_robosuite,
        batched=False,
        calibration="stylus-2026-12-24",
        calibration_before_names="fingers-2026-12-13",
        gym_id="BaxterButtons-v0",
        steps_per_s=158.0,
        render_kwargs={"render": True},
        needs_gl=True,
        transfer_target=True,
        camera=True,
    ),
}

# What a config's ``backend:`` accepts: the registry's names (a Literal, so that pydantic's
# error lists them); type checkers see a plain string.
if TYPE_CHECKING:
    BackendName = str
else:
    BackendName = Literal[tuple(BACKENDS)]


def backend(name: str) -> Backend:
    """The entry of backend ``name``.

    :raises ValueError: ``name`` is not in :data:`BACKENDS`.
    """
    if name not in BACKENDS:
        raise ValueError(f"unknown backend {name!r} (known: {', '.join(BACKENDS)})")
    return BACKENDS[name]


def transfer_backend() -> str:
    """The name of the backend a twin's final agents are re-evaluated on for a transfer
    score: the one entry of :data:`BACKENDS` with ``transfer_target``."""
    (name,) = (name for name, spec in BACKENDS.items() if spec.transfer_target)
    return name


def twin_backend() -> str:
    """The name of the kinematic twin: the one entry of :data:`BACKENDS` with ``twin``."""
    (name,) = (name for name, spec in BACKENDS.items() if spec.twin)
    return name


def camera_backends() -> list[str]:
    """The names of the backends that have the ceiling camera (``camera``)."""
    return [name for name, spec in BACKENDS.items() if spec.camera]


def camera_model_backends() -> list[str]:
    """The names of the backends with the model of the robot's camera (``camera_model``)."""
    return [name for name, spec in BACKENDS.items() if spec.camera_model]


#: what a world perceives: the simulator's positions, the robot's ceiling camera, or the twin's
#: model of that camera
PERCEPTIONS = ("simulator", "camera", "camera_model")


def perception_problem(name: str, perception: str) -> str | None:
    """Why backend ``name`` cannot perceive as ``perception`` asks, or ``None``."""
    if perception not in PERCEPTIONS:
        known = ", ".join(repr(p) for p in PERCEPTIONS)
        return f"perception must be one of {known}, not {perception!r}"
    if perception == "camera" and name not in camera_backends():
        robot = " or ".join(repr(b) for b in camera_backends())
        return f"perception='camera' is the robot's (backend={robot})"
    if perception == "camera_model" and name not in camera_model_backends():
        twin = " or ".join(repr(b) for b in camera_model_backends())
        return f"perception='camera_model' is the twin's model of the robot camera (backend={twin})"
    return None


def make_world(task: ButtonTask, name: str, batch_size: int = 1, **kwargs: Any) -> World:
    """Build backend ``name`` (its module is imported only when asked for).

    :raises ValueError: an unknown backend, or a batch of worlds from one that steps one.
    """
    spec = backend(name)
    if batch_size != 1 and not spec.batched:
        raise ValueError(f"the {name} backend steps one world at a time (batch_size=1)")
    return spec.make(task, batch_size, **kwargs)
