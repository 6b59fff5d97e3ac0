"""The robosuite backend: Baxter's right arm pressing physical buttons on a table.

:class:`BaxterButtonsEnv` is a robosuite ``ManipulationEnv``: Baxter behind a ``TableArena``,
one fixed button per task button (a grey housing and a coloured cap centred on the configured
position), the right arm under an OSC_POSITION law driven by :class:`~.baxter_osc.LeanOSC`
at every physics substep, the left arm held still. :class:`BaxterWorld` adapts it to the
backend-neutral :class:`~.world.World` interface: a press is the *onset* of contact between
the right hand and a cap, and what a press does is decided by :func:`~.task.apply_presses`.
"""

from __future__ import annotations

import json
import os
import pathlib
import sys
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

# No OpenGL unless rendering: mujoco loads the GL library named by MUJOCO_GL when first
# imported, so unless the user chose one, it loads none; render() picks OSMesa (headless) or
# GLFW (with a display) when a picture is asked for. robosuite would switch MUJOCO_GL to EGL
# on import (inherited by worker processes): the choice is restored after importing it.
_USER_GL = os.environ.get("MUJOCO_GL")
if "mujoco" not in sys.modules and _USER_GL is None:
    os.environ["MUJOCO_GL"] = "disable"

import mujoco  # noqa: E402
import robosuite  # noqa: E402

if _USER_GL is None:
    os.environ.pop("MUJOCO_GL", None)
else:
    os.environ["MUJOCO_GL"] = _USER_GL

from robosuite.controllers import load_composite_controller_config  # noqa: E402
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv  # noqa: E402
from robosuite.models.arenas import TableArena  # noqa: E402
from robosuite.models.tasks import ManipulationTask  # noqa: E402
from robosuite.utils.mjcf_utils import (  # noqa: E402
    array_to_string,
    new_body,
    new_element,
    new_geom,
)

from .baxter_osc import LeanOSC  # noqa: E402
from .camera import (  # noqa: E402
    MARKER_RADIUS,
    MARKER_RGB,
    CameraConfig,
    CameraPipeline,
    Detections,
    Frame,
    camera_config,
)
from .task import ButtonTask  # noqa: E402
from .world import BUTTON_RGB, Perception, World  # noqa: E402

# The table top sits 13 cm under the caps' default height (0.83 m, the workspace floor), so
# that the probe reaches the caps with the fingers well above them.
TABLE_TOP_Z = 0.70
STEM_RATIO = 0.6  # a cap's stem is this fraction of its radius: the probe meets the cap first
# The probe: a stylus held by the closed gripper, along the hand's axis (hand down: straight
# below the grip site). The shaft starts under the fingertips (which end 1.9 cm below the
# grip site) so that fingers and stylus never collide; the tip is a sphere.
PROBE_TOP = 0.022
PROBE_DEPTH = 0.07  # the tip's centre below the grip site
PROBE_TIP_RADIUS = 0.005
PROBE_SHAFT_RADIUS = 0.003
PROBE_DENSITY = 300.0  # kg/m^3, a light plastic stylus (about 1 g)
# The caps' contacts are read over this last fraction of each control step (the goal ramps
# over its first half, then the wrist settles): the twin reads its presses at the step's end,
# so a cap grazed in passing mid-step is not a press on either. Chosen on development
# sequences (fidelity seeds 500 and 700), not the bench's.
PRESS_WINDOW = 0.3
# A press is the onset of contact with a cap out of contact for this many control steps
# before (1: any onset). A probe pushed at a cap's centre, where the twin's wrist rests, slides
# over the slippery cap and can leave it for a single step: a real button's debounce. Chosen
# with HAND_DOWN_SEED and ArmControl.kp on development sequences of the fidelity bench's
# wider families (seeds 500 and 700; docs/robot.md); calibration stylus-2026-12-14 had 1.
RELEASE_STEPS = 2
CEILING_CAMERA = "ceiling"  # the name of the ceiling camera in the model
DIM = 0.25
# The ceiling camera's marker: a sphere this far above the grip site along the hand's axis
# (hand down: straight above it), on top of the wrist: from the ceiling the hand hangs under
# the forearm, whose top is 0.40 m above the grip site at home, so the marker stands out of
# it. Visual only: it collides with nothing and weighs nothing.
MARKER_HEIGHT = 0.41
# A right-arm posture with the hand pointing down at the default home. It seeds the home IK
# and is the nullspace posture the OSC keeps. The elbow is rolled out (e0 1.42): with the
# posture of calibration stylus-2026-12-14, (0.144, -0.483, 1.144, 1.589, -1.054, 1.187,
# -0.463), found by IK restarts scored by the scripted reaches, the elbow met the torso on
# reaches towards the midline from the side and held the wrist 5 cm short of magenta and red.
# This one is the home IK's solution from e0 2.4, chosen with RELEASE_STEPS and the gain.
HAND_DOWN_SEED = (0.062, -0.19, 1.424, 1.58, -1.38, 1.425, -0.463)


@dataclass(frozen=True)
class ArmControl:
    """Settings of the right arm's OSC_POSITION controller, all robosuite controller options.

    The defaults are the benchmark's: the wrist covers a 5 cm command within its control
    step, as in the twin (``hgrail-bench bench --backend robosuite``). :meth:`stock` gives
    robosuite's defaults, under which it covers about a tenth of it.

    :param control_freq: control steps per second (robosuite: 20 Hz). At 5 Hz a full
        command is 0.25 m/s of wrist speed, which the arm's torques can follow; at 20 Hz
        (1 m/s) they cannot, whatever the gains.
    :param kp: task-space stiffness (robosuite: 150, limited to 300 by ``kp_limits``). 3000
        (calibration stylus-2026-12-14: 5000) was chosen with ``RELEASE_STEPS`` and
        ``HAND_DOWN_SEED`` on the fidelity bench's development sequences: stiffer, the probe
        is thrown off the caps it meets; softer, the wrist lags reaches that switch target.
    :param damping_ratio: task-space damping ratio (1: critical, as robosuite).
    :param nullspace_kp: stiffness of the posture term in the nullspace (robosuite: 10,
        fixed in its code). Stiffer keeps the elbow out of the torso on reaches inwards.
    :param goal: ``delta`` (robosuite's ``input_type: delta``: each step's goal is the
        *achieved* position plus the displacement) or ``target`` (the displacements are
        integrated into a commanded wrist position clipped to the workspace, as the twin's
        wrist, and sent as robosuite's ``absolute`` goal: a lag is made up for later).
    :param ramp_ratio: robosuite's linear interpolator: the goal moves from the previous one
        to the new one over this fraction of the control step (0: a step change).
    """

    control_freq: float = 5.0
    kp: float = 3000.0
    damping_ratio: float = 1.0
    nullspace_kp: float = 300.0
    goal: Literal["delta", "target"] = "target"
    ramp_ratio: float = 0.5

    @classmethod
    def stock(cls) -> ArmControl:
        """robosuite's default OSC_POSITION settings for Baxter."""
        return cls(control_freq=20.0, kp=150.0, nullspace_kp=10.0, goal="delta", ramp_ratio=0.0)


def osc_position_config(
    control: ArmControl | None = None, input_ref_frame: str = "world"
) -> dict[str, Any]:
    """robosuite's composite config for Baxter with its stock OSC_POSITION part controller on
    both arms, set as ``control`` says (robosuite's own defaults when ``None``).

    :param control: gains, goal type and interpolation; the nullspace gain is not a
        robosuite option (see :func:`stock_nullspace_gain`).
    :param input_ref_frame: ``world`` (actions are world-frame displacements, as in this
        benchmark) or ``base`` (robosuite's default, the arm base's frame).
    """
    config = load_composite_controller_config(robot="Baxter")
    part_file = (
        pathlib.Path(robosuite.__file__).parent
        / "controllers/config/default/parts/osc_position.json"
    )
    osc = json.loads(part_file.read_text())
    osc["input_ref_frame"] = input_ref_frame
    if control is not None:
        osc["kp"] = control.kp
        osc["kp_limits"] = [0, max(300.0, control.kp)]
        osc["damping_ratio"] = control.damping_ratio
        osc["input_type"] = "absolute" if control.goal == "target" else "delta"
        osc["interpolation"] = "linear" if control.ramp_ratio > 0 else None
        osc["ramp_ratio"] = control.ramp_ratio
    for arm in ("right", "left"):
        config["body_parts"][arm] = {**osc, "gripper": config["body_parts"][arm]["gripper"]}
    return config


def button_rgba(name: str, lit: bool) -> np.ndarray:
    """Cap colour: the button's colour when lit, dim when off (RGBA in [0, 1])."""
    rgb = np.array(BUTTON_RGB.get(name, (200, 200, 200)), dtype=float) / 255.0
    return np.append(rgb if lit else DIM * rgb + 0.05, 1.0)


class RenderingUnavailable(RuntimeError):
    """No OpenGL for offscreen pictures of the robot on this machine."""


def _gl_for_rendering() -> None:
    """Give mujoco a GL context class if it has none (imported with GL disabled, or with
    GLFW and no display): OSMesa, offscreen on the CPU, else GLFW with a display."""
    # mujoco's GL classes load a GL library: only when a picture is asked for
    from mujoco import gl_context

    current = getattr(gl_context, "GLContext", None)
    if current is not None and ("glfw" not in current.__module__ or os.environ.get("DISPLAY")):
        return
    if os.environ.get("DISPLAY") and current is None:
        from mujoco.glfw import GLContext as Glfw

        gl_context.GLContext = Glfw
        return
    if "OpenGL" not in sys.modules:
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    try:
        from mujoco.osmesa import GLContext as OsMesa
    except (ImportError, OSError, AttributeError) as error:
        raise RenderingUnavailable(
            "rendering the robot needs OSMesa (Debian: apt-get install libosmesa6), or a "
            f"display ({type(error).__name__})"
        ) from None
    gl_context.GLContext = OsMesa  # mujoco.Renderer looks it up at construction


class BaxterButtonsEnv(ManipulationEnv):
    """Baxter, a table and the task's buttons, stepped by a lean right-arm OSC.

    ``step(action)`` takes a world-frame displacement of the right grip site in units of
    ``step_size`` (``(3,)`` in ``[-1, 1]``) and runs one control step of
    ``control_timestep / model_timestep`` physics substeps; it returns robosuite's
    ``(obs, reward, done, info)`` with a small observation dict (``eef_pos``, ``touching``,
    ``lit``). ``touching`` is the ``(n,)`` bool contact of the right hand with each cap at any
    substep of the last ``press_window`` of the step. The reward is 0: what a press means is
    the task logic's business.

    :param task: buttons (names, cap centres), home and step size.
    :param home_qpos: right-arm joint angles at reset; ``None`` solves them so that the grip
        site starts at ``task.home``, the hand pointing straight down (``hand_down``) or in
        robosuite's home orientation (tilted 45 degrees).
    :param hand_down: see ``home_qpos``: fingertips straight below the grip site, so that a
        reach to a cap centre meets the cap with the fingertips.
    :param orientation: what the OSC holds: ``home`` (the orientation at reset) or
        ``achieved`` (robosuite's OSC_POSITION: the orientation at the start of each step).
    :param control: the arm's controller settings (:class:`ArmControl`; the benchmark's by
        default, :meth:`ArmControl.stock` for robosuite's).
    :param cap_size: ``(radius, half height)`` of each cap (metres); ``None`` matches the
        twin's press sphere (see :meth:`_button_body`).
    :param probe_depth: the probe tip's depth below the grip site (metres).
    :param press_window: the last fraction of each control step over which the caps'
        contacts are read (``touching``; see ``PRESS_WINDOW``).
    :param prune_contacts: drop contact pairs the task never needs (see
        :meth:`_prune_contacts`).
    :param jit: run the compiled controller kernel (else the NumPy reference).
    :param ceiling: add the ceiling camera (``camera.py``) and the hand's marker to the
        scene; ``None`` (default): neither, the model as it always was.
    :param kwargs: passed to ``ManipulationEnv`` (e.g. ``render_camera``).
    """

    def __init__(
        self,
        task: ButtonTask,
        home_qpos: np.ndarray | None = None,
        hand_down: bool = True,
        orientation: str = "home",
        control: ArmControl | None = None,
        cap_size: tuple[float, float] | None = None,
        probe_depth: float = PROBE_DEPTH,
        press_window: float = PRESS_WINDOW,
        prune_contacts: bool = True,
        jit: bool = True,
        ceiling: CameraConfig | None = None,
        **kwargs: Any,
    ) -> None:
        self.task = task
        self.ceiling = ceiling
        self.hand_down, self.orientation, self.jit = hand_down, orientation, jit
        self.control = ArmControl() if control is None else control
        self.goal = self.control.goal
        self.prune_contacts = prune_contacts
        self.probe_depth = probe_depth
        if not 0.0 < press_window <= 1.0:
            raise ValueError(f"press_window must be in (0, 1], got {press_window}")
        self.press_window = press_window
        tip = task.press_radius - PROBE_TIP_RADIUS
        default_cap = (tip, tip)
        self.cap_size = default_cap if cap_size is None else tuple(cap_size)
        self.target = np.zeros(3)
        self.lit = np.zeros(task.n, dtype=bool)
        self._home_qpos = None if home_qpos is None else np.asarray(home_qpos, dtype=float)
        self.osc: LeanOSC | None = None
        settings: dict[str, Any] = {
            "robots": "Baxter",
            "controller_configs": osc_position_config(self.control),
            "initialization_noise": None,
            "use_camera_obs": False,
            "has_renderer": False,
            "has_offscreen_renderer": False,
            "control_freq": self.control.control_freq,
            "lite_physics": True,
            "ignore_done": True,
            "hard_reset": False,  # soft resets keep the compiled model (and our colour fields)
            "renderer": "mujoco",
        }
        super().__init__(**{**settings, **kwargs})
        if self._home_qpos is None:
            self._home_qpos = self._solve_home(np.asarray(task.home, dtype=float))
        self.robots[0].init_qpos = np.concatenate(
            [self._home_qpos, np.asarray(self.robots[0].init_qpos)[7:]]
        )
        self.reset()

    # --- robosuite hooks -------------------------------------------------------------------

    def _check_robot_configuration(self, robots: Any) -> None:
        super()._check_robot_configuration(robots)
        names = [robots] if isinstance(robots, str) else list(robots)
        if names != ["Baxter"]:
            raise ValueError(f"BaxterButtonsEnv needs robots='Baxter', got {robots!r}")

    def _load_model(self) -> None:
        super()._load_model()
        table_size = (0.8, 0.8, 0.05)
        robot = self.robots[0].robot_model
        robot.set_base_xpos(robot.base_xpos_offset["table"](table_size[0]))
        grip_site = self.robots[0].gripper["right"].important_sites["grip_site"]
        eef = robot.worldbody.find(f".//site[@name='{grip_site}']/..")
        if eef is None:
            raise RuntimeError(f"no body carries the right grip site {grip_site!r}")
        self._add_probe(eef)
        arena = TableArena(table_full_size=table_size, table_offset=(0, 0, TABLE_TOP_Z))
        arena.set_origin([0, 0, 0])
        if self.ceiling is not None:
            self._add_ceiling_camera(arena, eef, self.ceiling)
        for name, pos in zip(self.task.names, np.asarray(self.task.positions), strict=True):
            arena.worldbody.append(self._button_body(name, pos))
        self.model = ManipulationTask(
            mujoco_arena=arena, mujoco_robots=[r.robot_model for r in self.robots]
        )

    def _button_body(self, name: str, pos: np.ndarray) -> Any:
        """A fixed mushroom button: a grey stem on the table and a slippery spherical cap.

        The twin presses a button when the wrist enters the sphere of ``press_radius`` about
        its position; here the probe's tip hangs ``probe_depth`` below the wrist, so the cap
        is that sphere lowered by ``probe_depth`` and shrunk by the tip's radius
        (``cap_size``): the tip touches it where the twin's wrist enters the sphere.
        """
        body = new_body(f"button_{name}", pos=array_to_string([pos[0], pos[1], TABLE_TOP_Z]))
        centre = max(float(pos[2]) - TABLE_TOP_Z - self.probe_depth, 1e-3)
        radius, half_height = self.cap_size
        # priority: these geoms' low friction wins over the probe's (MuJoCo otherwise takes
        # the larger), so the probe slides over a cap rather than sticking to it.
        slippery = {"friction": "0.05 0.005 0.0001", "priority": "1"}
        body.append(
            new_geom(
                f"button_{name}_housing",
                "cylinder",
                size=array_to_string([STEM_RATIO * radius, centre / 2.0]),
                pos=array_to_string([0, 0, centre / 2.0]),
                rgba=array_to_string([0.35, 0.35, 0.38, 1.0]),
                **slippery,
            )
        )
        body.append(
            new_geom(
                f"button_{name}_cap",
                "ellipsoid",
                size=array_to_string([radius, radius, half_height]),
                pos=array_to_string([0, 0, centre]),
                rgba=array_to_string(button_rgba(name, False)),
                **slippery,
            )
        )
        return body

    def _add_probe(self, body: Any) -> None:
        """The stylus: a shaft and a tip fixed to ``body``, the right gripper's eef body (whose
        z axis points along the hand, from the grip site at its origin)."""
        grey = array_to_string([0.2, 0.2, 0.22, 1.0])
        body.append(
            new_geom(
                "probe_shaft",
                "capsule",
                size=array_to_string([PROBE_SHAFT_RADIUS]),
                fromto=array_to_string([0, 0, PROBE_TOP, 0, 0, self.probe_depth]),
                rgba=grey,
                density=str(PROBE_DENSITY),
            )
        )
        body.append(
            new_geom(
                "probe_tip",
                "sphere",
                size=array_to_string([PROBE_TIP_RADIUS]),
                pos=array_to_string([0, 0, self.probe_depth]),
                rgba=grey,
                density=str(PROBE_DENSITY),
            )
        )

    def _add_ceiling_camera(self, arena: Any, eef: Any, config: CameraConfig) -> None:
        """The ceiling camera, looking straight down (image top: +y), and the hand's marker
        (``MARKER_HEIGHT`` above the grip site), which collides with nothing and has no
        mass, so that the physics is that of the scene without them."""
        arena.worldbody.append(
            new_element(
                "camera",
                CEILING_CAMERA,
                pos=array_to_string(config.position),
                xyaxes=array_to_string(config.xyaxes()),
                fovy=str(config.fovy),
            )
        )
        eef.append(
            new_geom(
                "hand_marker",
                "sphere",
                size=array_to_string([MARKER_RADIUS]),
                pos=array_to_string([0, 0, -MARKER_HEIGHT]),
                rgba=array_to_string([*(np.array(MARKER_RGB) / 255.0), 1.0]),
                contype="0",
                conaffinity="0",
                mass="0",
                group="1",
            )
        )

    def _setup_references(self) -> None:
        super()._setup_references()
        m = self.sim.model._model
        self._cap_geoms = np.array(
            [
                mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"button_{n}_cap")
                for n in self.task.names
            ]
        )
        # Which geom is which cap (or none, -1), and which geoms are the right hand: every geom
        # in the subtree of the body that carries the right gripper.
        self._geom_button = np.full(m.ngeom, -1)
        self._geom_button[self._cap_geoms] = np.arange(self.task.n)
        robot = self.robots[0]
        hand = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, robot.robot_model.eef_name["right"])
        self._geom_hand = _subtree(m, hand)[m.geom_bodyid]
        self._pruned = False
        grip_site = robot.gripper["right"].important_sites["grip_site"]
        self._site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, grip_site)
        self._button_bodies = np.array(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"button_{n}") for n in self.task.names]
        )

    def _prune_contacts(self, robot: Any) -> None:
        """Drop the contact pairs the task never needs, for speed: the left arm (held still,
        out of the right arm's reach) collides with nothing, and the scene's fixed parts
        (table, buttons, torso) only with the right arm. Everything the right arm and hand
        can touch is kept, self-collisions of the right arm included."""
        m = self.sim.model._model
        right = robot.part_controllers["right"].joint_index[0]
        left = robot.part_controllers["left"].joint_index[0]
        in_right = _subtree(m, m.jnt_bodyid[right])[m.geom_bodyid]
        in_left = _subtree(m, m.jnt_bodyid[left])[m.geom_bodyid]
        colliding = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        # Right arm: type 1, affinity 1 (itself and the scene); scene: type 2, affinity 1.
        m.geom_contype[colliding] = np.where(in_right[colliding], 1, 2)
        m.geom_conaffinity[colliding] = 1
        m.geom_contype[colliding & in_left] = 0
        m.geom_conaffinity[colliding & in_left] = 0

    def _setup_observables(self) -> OrderedDict:
        # The robot's proprioceptive observables are kept for robosuite's own reset; step()
        # returns the small dict of _observation() instead of updating them every substep.
        return super()._setup_observables()

    def _reset_internal(self) -> None:
        super()._reset_internal()
        # Model fields survive a soft reset: restore every cap's colour explicitly.
        self.lit[:] = False
        self.set_lit(self.lit)
        m, d = self.sim.model._model, self.sim.data._data
        robot = self.robots[0]
        mujoco.mj_forward(m, d)
        right, left = robot.part_controllers["right"], robot.part_controllers["left"]
        act = robot._ref_actuators_indexes_dict
        if self.prune_contacts and not self._pruned:
            self._prune_contacts(robot)
            self._pruned = True
        self.osc = LeanOSC(
            m,
            d,
            site=self._site,
            dofs=right.qvel_index,
            qpos=right.qpos_index,
            actuators=act["right"],
            kp=self.control.kp,
            damping_ratio=self.control.damping_ratio,
            nullspace_kp=self.control.nullspace_kp,
            hold_dofs=left.qvel_index,
            hold_qpos=left.qpos_index,
            hold_actuators=act["left"],
            orientation=self.orientation,
            jit=self.jit,
        )
        # Grippers closed (robosuite's GRIP command +1: right finger to its upper limit, left to
        # its lower): the fingertips then form one probe 1.4 cm under the grip site, where an
        # open gripper would straddle a cap. Position actuators: the command is held as is.
        self._gripper_actuators = np.concatenate([act["right_gripper"], act["left_gripper"]])
        ranges = m.actuator_ctrlrange[self._gripper_actuators]
        self._gripper_ctrl = np.where(np.arange(len(ranges)) % 2 == 0, ranges[:, 1], ranges[:, 0])
        d.ctrl[self._gripper_actuators] = self._gripper_ctrl
        self._substeps = round(self.control_timestep / self.model_timestep)
        self.target = self.eef_pos()

    def reward(self, action: Any = None) -> float:
        return 0.0

    # --- stepping --------------------------------------------------------------------------

    def step(self, action: np.ndarray) -> tuple[OrderedDict, float, bool, dict[str, Any]]:
        """One control step; ``action`` is a world displacement in units of ``step_size``."""
        assert self.osc is not None
        m, d, osc = self.sim.model._model, self.sim.data._data, self.osc
        delta = np.clip(np.asarray(action, dtype=float), -1.0, 1.0) * self.task.step_size
        if self.goal == "target":
            low, high = self.task.workspace_low, self.task.workspace_high
            self.target = np.clip(self.target + delta, low, high)
        touching = np.zeros(self.task.n, dtype=bool)
        ramp = max(1, round(self.control.ramp_ratio * self._substeps))
        first_read = self._substeps - max(1, round(self.press_window * self._substeps))
        for i in range(self._substeps):
            mujoco.mj_step1(m, d)
            if i == 0:  # the goal is set from the state of the first substep, as robosuite does
                start = osc.goal_pos.copy() if self.goal == "target" else self.eef_pos()
                end = self.target if self.goal == "target" else start + delta
            if i < ramp:  # robosuite's linear interpolator: the goal moves to the end over the ramp
                osc.set_target(start + (end - start) * ((i + 1) / ramp))
            osc.apply()
            mujoco.mj_step2(m, d)
            if i >= first_read and d.ncon:
                self._accumulate_touch(touching)
        self.timestep += 1
        self.cur_time += self.control_timestep
        return self._observation(touching), 0.0, False, {}

    def _accumulate_touch(self, touching: np.ndarray) -> None:
        """OR into ``touching`` the caps the right hand is in contact with now."""
        geoms = self.sim.data._data.contact.geom
        if not len(geoms):
            return
        button = self._geom_button[geoms]
        hand = self._geom_hand[geoms]
        hits = np.concatenate([button[hand[:, 1], 0], button[hand[:, 0], 1]])
        touching[hits[hits >= 0]] = True

    def touching(self) -> np.ndarray:
        """``(n,)`` bool: caps the right hand touches in the current state."""
        touching = np.zeros(self.task.n, dtype=bool)
        self._accumulate_touch(touching)
        return touching

    def _observation(self, touching: np.ndarray | None = None) -> OrderedDict:
        return OrderedDict(
            eef_pos=self.eef_pos(),
            touching=self.touching() if touching is None else touching,
            lit=self.lit.copy(),
        )

    def reset(self) -> OrderedDict:  # type: ignore[override]
        """Soft reset: arm home, every cap dim; returns the small observation dict."""
        super().reset()
        return self._observation()

    def eef_pos(self) -> np.ndarray:
        """Right grip site position (world frame)."""
        return self.sim.data._data.site_xpos[self._site].copy()

    def set_lit(self, lit: np.ndarray) -> None:
        """Show ``lit`` on the caps (model colours, seen by the renderer)."""
        self.lit[:] = lit
        rgba = self.sim.model._model.geom_rgba
        for b, name in enumerate(self.task.names):
            rgba[self._cap_geoms[b]] = button_rgba(name, bool(lit[b]))

    def set_button_positions(self, positions: np.ndarray) -> None:
        """Move the fixed buttons so that their caps are centred on ``positions`` (``(n, 3)``,
        the task's frame), at once (``mj_forward``). Each button body moves by its cap's
        displacement from the task's own position, housing included: a cap raised or lowered
        raises or lowers the whole button (fixed bodies do not collide with the table). The
        model keeps the positions through soft resets."""
        m, d = self.sim.model._model, self.sim.data._data
        shift = np.asarray(positions, dtype=float) - np.asarray(self.task.positions, dtype=float)
        base = np.column_stack([self.task.positions[:, :2], np.full(self.task.n, TABLE_TOP_Z)])
        m.body_pos[self._button_bodies] = base + shift
        mujoco.mj_forward(m, d)

    # --- home pose -------------------------------------------------------------------------

    def _solve_home(self, home: np.ndarray, restarts: int = 40) -> np.ndarray:
        """Right-arm joints putting the grip site at ``home``, free of collisions: from a
        known good posture first, then from deterministic random ones."""
        robot = self.robots[0]
        start = np.asarray(robot.init_qpos, dtype=float)[:7]
        seed = np.array(HAND_DOWN_SEED) if self.hand_down else start
        rng = np.random.default_rng(0)
        low, high = self.sim.model._model.jnt_range[robot.part_controllers["right"].joint_index].T
        for attempt in range(restarts + 1):
            posture = seed if attempt == 0 else np.clip(seed + rng.normal(0, 0.7, 7), low, high)
            q, residual, contacts = self._ik(home, posture)
            if residual < 1e-4 and contacts == 0:
                return q
        raise ValueError(f"the right arm cannot reach the home position {home.tolist()} freely")

    def _ik(self, home: np.ndarray, posture: np.ndarray, iters: int = 200) -> tuple:
        """Damped least squares on a scratch copy of the data, pulled to ``posture`` in the
        nullspace: ``(joints, residual, number of contacts there)``."""
        m = self.sim.model._model
        d = mujoco.MjData(m)
        robot = self.robots[0]
        qadr = np.asarray(robot.part_controllers["right"].qpos_index)
        vadr = np.asarray(robot.part_controllers["right"].qvel_index)
        low, high = m.jnt_range[robot.part_controllers["right"].joint_index].T
        d.qpos[robot._ref_joint_pos_indexes] = robot.init_qpos
        mujoco.mj_kinematics(m, d)
        target_ori = d.site_xmat[self._site].reshape(3, 3).copy()  # robosuite's, if not down
        d.qpos[qadr] = posture
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        err = np.zeros(6)
        down = np.array([0.0, 0.0, -1.0])
        for _ in range(iters):
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_jacSite(m, d, jacp, jacr, self._site)
            current = d.site_xmat[self._site].reshape(3, 3)
            err[:3] = home - d.site_xpos[self._site]
            rot_jac = jacr[:, vadr]
            if self.hand_down:
                # Only the approach axis (the site's z) is constrained, to point down; the yaw
                # about it is left to the posture term.
                err[3:] = np.cross(current[:, 2], down)
                rot_jac = rot_jac - np.outer(down, down) @ rot_jac
            else:
                s = (target_ori @ current.T).ravel()
                err[3:] = 0.5 * np.array([s[7] - s[5], s[2] - s[6], s[3] - s[1]])
            jac = np.vstack([jacp[:, vadr], rot_jac])
            pinv = jac.T @ np.linalg.inv(jac @ jac.T + 1e-6 * np.eye(6))
            step = 0.5 * (pinv @ err) + (np.eye(len(qadr)) - pinv @ jac) @ (
                0.2 * (posture - d.qpos[qadr])
            )
            d.qpos[qadr] = np.clip(d.qpos[qadr] + step, low, high)
        mujoco.mj_forward(m, d)
        return d.qpos[qadr].copy(), float(np.linalg.norm(err)), int(d.ncon)


def _subtree(m: mujoco.MjModel, root: int) -> np.ndarray:
    """``(nbody,)`` bool: the bodies in the subtree of body ``root``."""
    inside = np.arange(m.nbody) == root
    while True:  # a body is inside when its parent is: spread down one level a pass
        grown = inside | (inside[m.body_parentid] & (np.arange(m.nbody) > 0))
        if np.array_equal(grown, inside):
            return inside
        inside = grown


class BaxterWorld(World):
    """The robosuite Baxter as a :class:`World` of batch size 1.

    :param task: buttons, home, workspace, step size and schedule.
    :param render: create the offscreen renderer now (fail early when GL is missing).
    :param camera: a camera of the model (``frontview``, ``birdview``, ``agentview``,
        ``sideview``) or ``None`` for a free camera looking at the buttons.
    :param release_steps: a cap is pressed by the onset of contact after this many control
        steps out of contact (``RELEASE_STEPS``, the official calibration's; 1: any onset).
    :param perception: ``simulator`` (default): the wrist and the caps where the simulator
        has them; ``camera``: the paper's, the ceiling camera's detections
        (:mod:`~hgrail_bench.envs.camera`) with the lit states of the buttons' sensors.
    :param ceiling: the ceiling camera of ``camera`` perception (a :class:`CameraConfig` or
        its fields as a mapping); ``None``: :class:`CameraConfig`'s defaults.
    :param env_kwargs: passed to :class:`BaxterButtonsEnv`.
    """

    def __init__(
        self,
        task: ButtonTask,
        render: bool = False,
        camera: str | None = None,
        release_steps: int = RELEASE_STEPS,
        perception: Literal["simulator", "camera"] = "simulator",
        ceiling: CameraConfig | Mapping[str, Any] | None = None,
        **env_kwargs: Any,
    ) -> None:
        super().__init__(task, batch_size=1)
        if release_steps < 1:
            raise ValueError(f"release_steps must be at least 1, got {release_steps}")
        if perception not in ("simulator", "camera"):
            raise ValueError(f"perception must be 'simulator' or 'camera', not {perception!r}")
        self.release_steps = release_steps
        self.perception = perception
        self.ceiling: CameraConfig | None = None
        if perception == "camera":
            self.ceiling = camera_config(ceiling)
            env_kwargs["ceiling"] = self.ceiling
        elif ceiling is not None:
            raise ValueError("a ceiling camera is an option of perception='camera'")
        self.env = BaxterButtonsEnv(task, **env_kwargs)
        self.camera = camera
        self._low = np.asarray(task.workspace_low, dtype=np.float64)
        self._high = np.asarray(task.workspace_high, dtype=np.float64)
        self._touching = np.zeros(task.n, dtype=bool)
        self._released = np.zeros(task.n, dtype=np.int64)  # control steps out of contact
        self._renderer: mujoco.Renderer | None = None
        self._render_size: tuple[int, int] = (0, 0)
        if render:
            self._get_renderer(240, 240)
        self._camera: _CeilingCamera | None = None
        if self.ceiling is not None:
            self._camera = _CeilingCamera(self, self.ceiling)
        self.reset()

    def reset(self, lit: np.ndarray | None = None) -> Perception:
        self.env.reset()
        self.lit = self._initial_lit(lit)
        self.env.set_lit(self.lit[0])
        self._rearm(self.env.touching())
        if self._camera is not None:
            self._camera.restart()
        return self.perceive()

    def _rearm(self, touching: np.ndarray) -> None:
        """Contact now that is not a press (a reset, a cap moved onto the hand): the caps
        touched wait for their release; the others may be pressed at once."""
        self._touching = touching
        self._released = np.where(touching, 0, self.release_steps)

    def _move(self, actions: np.ndarray) -> np.ndarray:
        if self.env.goal == "target":  # the env integrates and clips the commanded position
            obs, _, _, _ = self.env.step(actions[0])
        else:
            wrist = self.env.eef_pos()
            # The goal is clipped to the workspace, as the kinematic twin clips the wrist.
            step = np.clip(actions[0], -1.0, 1.0) * self.task.step_size
            target = np.clip(wrist + step, self._low, self._high)
            obs, _, _, _ = self.env.step((target - wrist) / self.task.step_size)
        touching = obs["touching"]
        # Contact onset after a release of release_steps control steps (1: any onset), like
        # the kinematic edge trigger.
        pressed = touching & (self._released >= self.release_steps)
        self._released = np.where(touching, 0, self._released + 1)
        self._touching = touching
        if self._camera is not None:
            self._camera.tick()
        return pressed[None]

    def _on_lit_changed(self, activated: np.ndarray) -> None:
        if activated.any():
            self.env.set_lit(self.lit[0])

    def _on_positions_changed(self) -> None:
        self.env.set_button_positions(self.positions)
        self._rearm(self.env.touching())  # a cap moved onto the hand is not a press
        if self._camera is not None:
            self._camera.restart(moved=True)

    def perceive(self) -> Perception:
        if self._camera is not None:
            return self._camera.perceive()
        return self.simulator_perception()

    def simulator_perception(self) -> Perception:
        """The wrist and the caps where the simulator has them (``simulator`` perception)."""
        wrist = self.env.eef_pos()[None]
        offsets = self.positions[None] - wrist[:, None, :]
        return Perception(wrist, offsets, np.linalg.norm(offsets, axis=-1), self.lit.copy())

    def camera_frame(self) -> Frame:
        """The ceiling camera's latest frame (``camera`` perception only)."""
        if self._camera is None:
            raise ValueError("the ceiling camera is an option of perception='camera'")
        return self._camera.frame()

    def camera_detections(self) -> Detections:
        """What the latest frame's pipeline detected (``camera`` perception only)."""
        if self._camera is None:
            raise ValueError("the ceiling camera is an option of perception='camera'")
        return self._camera.detections()

    def _get_renderer(self, height: int, width: int) -> mujoco.Renderer:
        if self._renderer is None or self._render_size != (height, width):
            _gl_for_rendering()
            if self._renderer is not None:
                self._renderer.close()
            m = self.env.sim.model._model
            # The offscreen buffer must hold the frame; robosuite's default is 640x480.
            m.vis.global_.offwidth = max(m.vis.global_.offwidth, width)
            m.vis.global_.offheight = max(m.vis.global_.offheight, height)
            try:
                self._renderer = mujoco.Renderer(m, height, width)
            except Exception as error:  # the GL library loads, but no context can be made
                raise RenderingUnavailable(
                    f"no OpenGL context for rendering the robot ({type(error).__name__}: "
                    f"{error}); Debian: apt-get install libosmesa6"
                ) from None
            self._render_size = (height, width)
        return self._renderer

    def render(self, index: int = 0, size: int | tuple[int, int] = 240) -> np.ndarray:
        """An offscreen RGB frame of the robot: ``(H, W, 3)`` uint8 (``size`` is ``H = W`` or
        ``(H, W)``)."""
        if index != 0:
            raise IndexError("the robosuite backend has a single world (index 0)")
        height, width = (size, size) if isinstance(size, int) else size
        renderer = self._get_renderer(int(height), int(width))
        d = self.env.sim.data._data
        if self.camera is not None:
            renderer.update_scene(d, camera=self.camera)
        else:
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FREE
            cam.lookat[:] = (0.08, -0.2, 0.86)
            cam.distance, cam.azimuth, cam.elevation = 1.1, 200.0, -35.0
            renderer.update_scene(d, camera=cam)
        return renderer.render().copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if getattr(self, "_camera", None) is not None:
            self._camera.close()  # type: ignore[union-attr]
            self._camera = None
        env = getattr(self, "env", None)
        if env is not None:
            env.close()
            self.env = None  # type: ignore[assignment]


def _cap_band(task: ButtonTask, probe_depth: float, radius: float) -> tuple[float, float]:
    """The heights the caps' visible surfaces can have (the upper half of each cap, wherever
    the task's schedule puts it): where the pipeline looks for them."""
    heights = [float(z) for z in np.asarray(task.positions)[:, 2]]
    heights += [float(pos[2]) for _, moved in task.schedule.moves for pos in moved.values()]
    return min(heights) - probe_depth - 0.005, max(heights) - probe_depth + radius + 0.02


class _CeilingCamera:
    """The ceiling camera of a :class:`BaxterWorld` with ``camera`` perception: its frames at
    ``rate_hz``, rendered when the perception is next asked for, the pipeline's detections,
    and what is reported for a button not seen (``CameraConfig.missing``)."""

    def __init__(self, world: BaxterWorld, config: CameraConfig) -> None:
        self.world, self.config = world, config
        env = world.env
        self._period = env.control_freq / config.rate_hz  # control steps between frames
        if self._period < 1.0 - 1e-9:
            raise ValueError(
                f"rate_hz {config.rate_hz} is above the control frequency {env.control_freq} Hz"
            )
        m = env.sim.model._model
        self._cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, CEILING_CAMERA)
        self._renderer: mujoco.Renderer | None = None
        radius = float(env.cap_size[0])
        up = np.array([0.0, 0.0, 1.0])
        self.pipeline = CameraPipeline(
            config,
            world.task.names,
            cap_radius=radius,
            cap_to_press=env.probe_depth * up,
            marker_to_wrist=-MARKER_HEIGHT * up,
            dim=DIM,
            cap_band=_cap_band(world.task, env.probe_depth, radius),
            marker_band=(
                float(world.task.workspace_low[2]) + MARKER_HEIGHT - 0.03,
                float(world.task.workspace_high[2]) + MARKER_HEIGHT + 0.05,
            ),
        )
        n = world.task.n
        self._seen_buttons = np.full((n, 3), np.nan)  # last detected press points
        self._seen_wrist = np.full(3, np.nan)
        self._frame: Frame | None = None
        self._detections: Detections | None = None
        self._perception: Perception | None = None
        self._since = 0.0

    def restart(self, moved: bool = False) -> None:
        """A reset (the arm back home) or, ``moved``, a move of the caps (what was seen of
        them is no longer where it was): a frame now."""
        if moved:
            self._seen_buttons[:] = np.nan
        self._since = 0.0
        self._perception = None

    def tick(self) -> None:
        """A control step has passed: a new frame is due every ``control_freq / rate_hz``."""
        self._since += 1.0
        if self._since >= self._period - 1e-9:
            self._since -= self._period
            self._perception = None

    def _render(self) -> Frame:
        env = self.world.env
        m, d = env.sim.model._model, env.sim.data._data
        if self._renderer is None:
            _gl_for_rendering()
            m.vis.global_.offwidth = max(m.vis.global_.offwidth, self.config.width)
            m.vis.global_.offheight = max(m.vis.global_.offheight, self.config.height)
            # One sample a pixel (no blend of colours and depths at objects' edges); no
            # shadows, reflections or sky: a third of the cost of a frame on a CPU.
            m.vis.quality.offsamples = 0
            try:
                self._renderer = mujoco.Renderer(m, self.config.height, self.config.width)
            except Exception as error:  # the GL library loads, but no context can be made
                raise RenderingUnavailable(
                    f"no OpenGL context for the ceiling camera ({type(error).__name__}: "
                    f"{error}); Debian: apt-get install libosmesa6"
                ) from None
            for flag in ("mjRND_SHADOW", "mjRND_REFLECTION", "mjRND_SKYBOX"):
                self._renderer.scene.flags[getattr(mujoco.mjtRndFlag, flag)] = 0
        renderer = self._renderer
        renderer.update_scene(d, camera=self._cam)
        rgb = renderer.render().copy()
        renderer.enable_depth_rendering()
        depth = renderer.render().astype(np.float32)
        renderer.disable_depth_rendering()
        return Frame(
            rgb, depth, d.cam_xpos[self._cam].copy(), d.cam_xmat[self._cam].reshape(3, 3).copy()
        )

    def _update(self) -> Perception:
        world = self.world
        self._frame = self._render()
        caps = world.positions - world.env.probe_depth * np.array([0.0, 0.0, 1.0])
        found = self.pipeline.detect(self._frame, world.lit[0], caps)
        self._detections = found
        seen = ~np.isnan(found.buttons[:, 0])
        last = self.config.missing == "last"
        if last:
            self._seen_buttons[seen] = found.buttons[seen]
            if not np.isnan(found.wrist[0]):
                self._seen_wrist = found.wrist.copy()
            buttons, wrist = self._seen_buttons.copy(), self._seen_wrist.copy()
        else:
            buttons, wrist = found.buttons, found.wrist
        offsets = buttons[None] - wrist[None, None, :]
        return Perception(wrist[None], offsets, np.linalg.norm(offsets, axis=-1), world.lit.copy())

    def perceive(self) -> Perception:
        if self._perception is None:
            self._perception = self._update()
        p = self._perception
        # the binary sensors are read at every call, the camera only at its rate
        return Perception(
            p.wrist.copy(), p.offsets.copy(), p.distances.copy(), self.world.lit.copy()
        )

    def frame(self) -> Frame:
        self.perceive()
        assert self._frame is not None
        return self._frame

    def detections(self) -> Detections:
        self.perceive()
        assert self._detections is not None
        return self._detections

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
