"""Gymnasium environment over any backend: one episode is one epoch of the button world."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar, Literal, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .backends import make_world, perception_problem
from .task import PRESET_GRAPHS, ButtonTask, Graph, Schedule
from .world import Perception, observation_size

GraphSpec = str | Mapping[str, Sequence[str]]
#: what an observation of :class:`ButtonsEnv` is: a perception's vector, or the camera's pixels
EnvObsMode = Literal["paper", "vector", "rgbd"]
MAX_DEPTH = 10.0  # metres: the rgbd mode's depth is clipped to it (the room is smaller)


def _graph(names: Sequence[str], spec: GraphSpec | Graph) -> Graph:
    if isinstance(spec, Graph):
        return spec
    return Graph.from_mapping(names, PRESET_GRAPHS[spec] if isinstance(spec, str) else spec)


class ButtonsEnv(gym.Env[Any, np.ndarray]):
    """The button world as a Gymnasium environment.

    ``reset()`` starts an epoch: arm home, every button off, the graph of the schedule in force
    for this epoch and the buttons where the task's moves put them (epochs count resets).
    ``info`` reports ``lit`` and ``newly_lit`` as bool arrays in button order
    (``env.unwrapped.button_names``).

    With a ``goal`` the reward is 1 when that button is achieved, which terminates the
    episode; without one, the reward is the number of buttons newly lit and the episode
    terminates when all are lit. Time limits come from ``TimeLimit`` (560 steps = one epoch
    of 8 trials of 70 steps when made through ``gymnasium.make``).

    :param backend: a name of ``backends.BACKENDS``: ``kinematic`` or ``robosuite``.
    :param graph: a preset name (``G1``, ``G2``, ``independent``) or ``{button: [preconditions]}``;
        left out, ``task``'s own graphs, or ``G1`` without a task.
    :param schedule: ``[(from_epoch, graph), ...]``; overrides ``graph`` when given.
    :param obs_mode: ``paper`` (distances and lit states), ``vector`` (adds 3-D offsets) or
        ``rgbd`` (the robot's ceiling camera: a ``Dict`` of ``rgb`` ``(H, W, 3)`` uint8 and
        ``depth`` ``(H, W, 1)`` float32 metres; implies ``perception="camera"``).
    :param perception: ``simulator`` (exact distances), ``camera`` (the robot's ceiling
        RGB-D camera's detections, ``envs/camera.py``; the camera's settings go in
        ``backend_kwargs={"ceiling": {...}}``) or ``camera_model`` (the twin's model of that
        camera, ``envs/camera_model.py``, seeded by ``reset(seed=...)``).
    :param goal: a button name to make the episode goal-directed, or ``None``.
    :param task: a full :class:`ButtonTask` (positions and their moves, workspace...) instead
        of the default; its graphs are replaced by ``graph`` or ``schedule``.
    :param backend_kwargs: passed to the backend (e.g. rendering options of the robot).
    """

    # gymnasium declares metadata an instance attribute; ruff (RUF012) wants it a ClassVar.
    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 20}  # type: ignore[misc]

    def __init__(
        self,
        backend: str = "kinematic",
        graph: GraphSpec | None = None,
        schedule: Sequence[tuple[int, GraphSpec]] | None = None,
        obs_mode: EnvObsMode = "paper",
        goal: str | None = None,
        task: ButtonTask | None = None,
        render_mode: str | None = None,
        backend_kwargs: Mapping[str, Any] | None = None,
        perception: Literal["simulator", "camera", "camera_model"] | None = None,
    ) -> None:
        base = task if task is not None else ButtonTask.default()
        names = base.names
        if schedule is None and graph is None and task is not None:
            schedule_entries = base.schedule.entries  # a task's own graphs (a generated world's)
        else:
            entries = schedule if schedule is not None else [(0, "G1" if graph is None else graph)]
            schedule_entries = tuple((int(e), _graph(names, g)) for e, g in entries)
        # The task's moves of buttons stay; its graphs are replaced by ``graph``/``schedule``.
        moves = base.schedule.moves
        self.task = dataclasses.replace(base, schedule=Schedule(schedule_entries, moves))
        if obs_mode not in ("paper", "vector", "rgbd"):
            raise ValueError(f"obs_mode must be 'paper', 'vector' or 'rgbd', not {obs_mode!r}")
        if perception is None:
            perception = "camera" if obs_mode == "rgbd" else "simulator"
        if (problem := perception_problem(backend, perception)) is not None:
            raise ValueError(problem)
        if obs_mode == "rgbd" and perception != "camera":
            raise ValueError("obs_mode='rgbd' is the camera's pixels: perception='camera'")
        if goal is not None and goal not in names:
            raise ValueError(f"unknown goal {goal!r} (known: {', '.join(names)})")
        self.button_names = names
        self.obs_mode: EnvObsMode = obs_mode
        self.perception = perception
        self.goal = None if goal is None else names.index(goal)
        self.render_mode = render_mode
        kwargs = dict(backend_kwargs or {})
        if render_mode is not None:
            kwargs["render"] = True
        if perception != "simulator":
            kwargs["perception"] = perception
        self.world = make_world(self.task, backend, 1, **kwargs)
        self.epoch = -1
        if obs_mode == "rgbd":
            camera = self.world.ceiling  # type: ignore[attr-defined]
            shape = (camera.height, camera.width)
            self.observation_space = spaces.Dict(
                {
                    "rgb": spaces.Box(0, 255, (*shape, 3), dtype=np.uint8),
                    "depth": spaces.Box(0.0, MAX_DEPTH, (*shape, 1), dtype=np.float32),
                }
            )
            self.action_space = spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)
            return
        n = self.task.n
        size = observation_size(n, obs_mode)
        high = np.full(size, self.task.max_distance, dtype=np.float32)
        low = np.zeros(size, dtype=np.float32)
        high[n : 2 * n] = 1.0
        low[2 * n :] = -self.task.max_distance
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)

    def _obs(self, perception: Perception) -> Any:
        if self.obs_mode == "rgbd":
            frame = self.world.camera_frame()  # type: ignore[attr-defined]
            depth = np.clip(frame.depth[..., None], 0.0, MAX_DEPTH)
            return {"rgb": frame.rgb.copy(), "depth": depth}
        return perception.observation(self.obs_mode)[0]

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Start the next epoch. ``options``: ``epoch`` (jump the schedule to it),
        ``lit`` (names or bool array of buttons lit at the start), ``goal`` (a button name)."""
        super().reset(seed=seed)
        if seed is not None and self.perception == "camera_model":
            self.world.seed(seed)  # type: ignore[attr-defined]
        options = options or {}
        self.epoch = int(options.get("epoch", self.epoch + 1))
        if "goal" in options:
            self.goal = (
                None if options["goal"] is None else self.button_names.index(options["goal"])
            )
        self.world.enter_epoch(self.epoch)  # the schedule's graph and button positions
        perception = self.world.reset(self._lit_option(options.get("lit")))
        lit = perception.lit[0]
        return self._obs(perception), {"lit": lit, "newly_lit": np.zeros_like(lit)}

    def _lit_option(self, lit: Any) -> np.ndarray | None:
        if lit is None:
            return None
        if len(lit) and isinstance(next(iter(lit)), str):
            mask = np.zeros(self.task.n, dtype=bool)
            mask[[self.button_names.index(name) for name in lit]] = True
            return mask
        return np.asarray(lit, dtype=bool)

    def step(self, action: np.ndarray) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        before = self.world.lit[0].copy()
        perception, activated = self.world.step(action)
        lit = perception.lit[0]
        newly_lit = lit & ~before
        if self.goal is None:
            reward, terminated = float(newly_lit.sum()), bool(lit.all())
        else:
            terminated = bool(activated[0, self.goal])
            reward = float(terminated)
        info = {"lit": lit, "newly_lit": newly_lit, "activated": activated[0]}
        return self._obs(perception), reward, terminated, False, info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self.world.render()  # type: ignore[attr-defined]

    def close(self) -> None:
        self.world.close()
