"""The button world as native TorchRL environments (the optional extra ``torchrl``).

:class:`ButtonWorldEnv` is a batch of kinematic worlds as one TorchRL
:class:`~torchrl.envs.EnvBase` with ``batch_size=[B]``: one ``step`` steps every world at
once through :class:`~hgrail_bench.envs.kinematic.KinematicWorld` (NumPy, no Python loop over
the worlds), and a partial reset (``"_reset"``, as collectors send it) resets only the worlds
that are done. :class:`ButtonOptionsTorchEnv` is the options level
(:class:`~hgrail_bench.envs.options.ButtonOptionsEnv`) over the same batch: the action is the
goal whose skill runs one trial, with an ``action_mask`` and the SMDP facts in the tensordict.

Only this module imports torchrl and tensordict: ``pip install -c constraints.txt -e
'.[torchrl]'`` brings them, and nothing else in the suite pays their import.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from .backends import make_world, perception_problem
from .gym_env import GraphSpec, _graph
from .task import EPOCH_STEPS, TRIAL_STEPS, TRIALS_PER_EPOCH, ButtonTask, Schedule
from .world import ObsMode, Perception, World, observation_size

#: a batched skill: (goals ``(B,)`` int, perception of the ``B`` worlds) -> actions ``(B, 3)``
BatchedSkill = Callable[[np.ndarray, Perception], np.ndarray]

#: ``goal="random"``: every reset draws each world's goal uniformly (goal-conditioned use)
RANDOM_GOAL = "random"


def perception_tensordict(
    perception: Perception, goals: np.ndarray | None, obs_mode: ObsMode
) -> dict[str, torch.Tensor]:
    """The observation entries of :class:`ButtonWorldEnv` for a batch of perceptions:
    ``observation`` (``obs_mode``'s vector, as :class:`~hgrail_bench.envs.ButtonsEnv` gives
    it: the paper's ``(d_1..d_n, s_1..s_n)``, or with ``vector`` the 3-D offsets added),
    ``lit`` ``(B, n)`` bool and ``goal`` ``(B, n)``, the one-hot of ``goals`` (``-1`` or
    ``None``: no goal, all zeros).

    The same function turns the protocol's perceptions into a policy's input
    (:mod:`hgrail_bench.agents.torchrl_policy`), so that a policy trained on the env reads
    the same numbers under the protocol.
    """
    return {
        "observation": torch.from_numpy(perception.observation(obs_mode)),
        "lit": torch.from_numpy(perception.lit.copy()),
        "goal": torch.from_numpy(goal_one_hot(goals, perception.lit.shape)),
    }


def goal_one_hot(goals: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
    """``(B, n)`` float32 one-hot of ``goals`` (``(B,)``; ``-1`` or ``None``: zeros)."""
    one_hot = np.zeros(shape, dtype=np.float32)
    if goals is not None:
        rows = np.flatnonzero(goals >= 0)
        one_hot[rows, goals[rows]] = 1.0
    return one_hot


def _task(task: ButtonTask | None, graph: GraphSpec | None, epoch: int) -> ButtonTask:
    base = task if task is not None else ButtonTask.default()
    # The task's moves of buttons stay; its graphs are replaced by ``graph`` (left out: its
    # graph in force at ``epoch``, or G1 without a task).
    if graph is None and task is not None:
        chosen = base.schedule.graph_at(epoch)
    else:
        chosen = _graph(base.names, "G1" if graph is None else graph)
    schedule = Schedule(((0, chosen),), base.schedule.moves)
    task = dataclasses.replace(base, schedule=schedule)
    if epoch < 0:
        raise ValueError(f"epoch must be >= 0, not {epoch!r}")
    return task


def _done_spec(shape: tuple[int, ...], device: torch.device) -> Composite:
    flag = Categorical(2, shape=(*shape, 1), dtype=torch.bool, device=device)
    return Composite(
        done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=shape, device=device
    )


class ButtonWorldEnv(EnvBase):
    """A batch of ``B`` kinematic button worlds as a native TorchRL environment.

    One episode is one epoch of the button world, as in
    :class:`~hgrail_bench.envs.ButtonsEnv`: arm home and every button off at reset; with a
    ``goal`` the reward is 1 when that button is achieved, which terminates the episode;
    without one, the reward is the number of buttons newly lit, the episode terminating when
    all are lit. ``truncated`` after ``max_steps`` steps (560 = 8 trials of 70 steps).
    With ``trials_per_reset=K`` an episode is one trial of the protocol instead: a world is
    reset (arm home, buttons off) at every K-th episode only, and the episodes in between
    start where the last one ended, with a new goal (``max_steps=70, trials_per_reset=8``
    is the protocol's epoch of 8 trials of 70 steps).

    Observation keys: ``observation`` (``obs_mode``'s vector: the paper's ``(d, s)`` or,
    with ``vector``, the 3-D offsets added: :func:`perception_tensordict`), ``lit`` (bool),
    ``goal`` (one-hot; zeros without a goal) and ``step_count``. Action: ``(B, 3)`` in
    ``[-1, 1]``. The graph in force is the schedule's at ``epoch`` for every world (a
    non-stationary schedule is the protocol's business: :meth:`enter_epoch` changes it).

    :param batch_size: ``B``, worlds stepped together.
    :param graph: a preset name (``G1``, ``G2``, ``independent``) or ``{button: [preconditions]}``;
        left out, ``task``'s graph in force at ``epoch``, or ``G1`` without a task.
    :param goal: a button name, ``"random"`` (each reset draws each world's goal uniformly,
        for goal-conditioned learning) or ``None``.
    :param obs_mode: ``paper`` or ``vector``, what ``observation`` holds.
    :param max_steps: steps after which an episode is truncated.
    :param task: a full :class:`ButtonTask` instead of the default (its graphs replaced).
    :param epoch: the epoch whose world (graph, button positions) is in force.
    :param trials_per_reset: K, the episodes of a world between two resets of it.
    :param device: where the tensordicts live (the world steps on the CPU).
    :param seed: seeds the goal draws and the camera model's (``set_seed`` again later).
    :param backend: ``kinematic`` (the batch in NumPy) or ``robosuite`` (``batch_size`` 1).
    :param perception: ``simulator``, ``camera`` (the robot's ceiling camera) or
        ``camera_model`` (the twin's model of it).
    :param backend_kwargs: passed to the backend (e.g. ``ceiling``, the camera's settings).
    """

    def __init__(
        self,
        batch_size: int = 4096,
        graph: GraphSpec | None = None,
        goal: str | None = None,
        obs_mode: ObsMode = "paper",
        max_steps: int = EPOCH_STEPS,
        task: ButtonTask | None = None,
        epoch: int = 0,
        trials_per_reset: int = 1,
        device: torch.device | str = "cpu",
        seed: int | None = None,
        backend: str = "kinematic",
        perception: Literal["simulator", "camera", "camera_model"] = "simulator",
        backend_kwargs: dict[str, Any] | None = None,
    ) -> None:
        if trials_per_reset < 1:
            raise ValueError(f"trials_per_reset must be positive, not {trials_per_reset!r}")
        if batch_size < 1:
            raise ValueError(f"batch_size must be positive, not {batch_size!r}")
        if max_steps < 1:
            raise ValueError(f"max_steps must be positive, not {max_steps!r}")
        if obs_mode not in ("paper", "vector"):
            raise ValueError(f"obs_mode must be 'paper' or 'vector', not {obs_mode!r}")
        super().__init__(device=device, batch_size=torch.Size([batch_size]))
        self.task = _task(task, graph, epoch)
        names = self.task.names
        if goal is not None and goal != RANDOM_GOAL and goal not in names:
            raise ValueError(f"unknown goal {goal!r} (known: {', '.join(names)}, random)")
        self.button_names = names
        self.goal_mode = goal
        self.obs_mode: ObsMode = obs_mode
        self.max_steps = max_steps
        kwargs = dict(backend_kwargs or {})
        if (problem := perception_problem(backend, perception)) is not None:
            raise ValueError(problem)
        if perception != "simulator":
            kwargs["perception"] = perception
        if perception == "camera_model":
            kwargs["seed"] = seed
        self.perception = perception
        self.world: World = make_world(self.task, backend, batch_size, **kwargs)
        self.enter_epoch(epoch)
        fixed = -1 if goal in (None, RANDOM_GOAL) else names.index(goal)
        self.goals = np.full(batch_size, fixed, dtype=np.int64)
        self.steps = np.zeros(batch_size, dtype=np.int64)
        self.trials_per_reset = trials_per_reset
        #: episodes started in each world since its last reset
        self.episodes = np.zeros(batch_size, dtype=np.int64)
        self.rng = np.random.default_rng(seed)
        self._rows = np.arange(batch_size)
        self._ones = np.ones(self.task.n, dtype=np.float32)
        self._make_specs()

    def _make_specs(self) -> None:
        shape, device = tuple(self.batch_size), self.device
        n, reach = self.task.n, self.task.max_distance
        size = observation_size(n, self.obs_mode)
        high = np.full(size, reach, dtype=np.float32)
        low = np.zeros(size, dtype=np.float32)
        high[n : 2 * n] = 1.0
        low[2 * n :] = -reach

        def box(lo: Any, hi: Any, tail: tuple[int, ...]) -> Bounded:
            lo_t = torch.as_tensor(lo, dtype=torch.float32).expand(*shape, *tail).clone()
            hi_t = torch.as_tensor(hi, dtype=torch.float32).expand(*shape, *tail).clone()
            return Bounded(lo_t, hi_t, shape=(*shape, *tail), dtype=torch.float32, device=device)

        self.observation_spec = Composite(
            observation=box(low, high, (size,)),
            lit=Binary(n, shape=(*shape, n), dtype=torch.bool, device=device),
            goal=box(0.0, 1.0, (n,)),
            step_count=Bounded(
                0, self.max_steps, shape=(*shape, 1), dtype=torch.int64, device=device
            ),
            shape=shape,
            device=device,
        )
        self.action_spec = box(-1.0, 1.0, (3,))
        self.reward_spec = Unbounded(shape=(*shape, 1), dtype=torch.float32, device=device)
        self.done_spec = _done_spec(shape, device)

    def enter_epoch(self, epoch: int) -> None:
        """Put the world of ``epoch`` (its graph and button positions) in force for every
        world; it takes effect from the next press (call it between epochs, before a reset)."""
        self.world.enter_epoch(epoch)

    def _observation(self, perception: Perception, **more: torch.Tensor) -> TensorDict:
        # perceive() copied the lit state already; the goal one-hot changes only at resets.
        entries = {
            "observation": torch.from_numpy(perception.observation(self.obs_mode)),
            "lit": torch.from_numpy(perception.lit),
            "goal": self._goal,
            "step_count": torch.from_numpy(self.steps[:, None].copy()),
            **more,
        }
        return TensorDict(entries, batch_size=self.batch_size, device=self.device)

    def _reset(self, tensordict: TensorDictBase | None, **kwargs: Any) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None:
            where = np.ones(self.world.batch_size, dtype=bool)
            self.episodes[:] = 0
        else:
            where = mask.reshape(-1).cpu().numpy()
        self.episodes[where] %= self.trials_per_reset
        perception = self.world.reset_where(where & (self.episodes == 0))
        self.episodes[where] += 1
        self.steps[where] = 0
        if self.goal_mode == RANDOM_GOAL:
            self.goals[where] = self.rng.integers(self.task.n, size=int(where.sum()))
        self._goal = torch.from_numpy(goal_one_hot(self.goals, self.world.lit.shape))
        falses = torch.zeros((*self.batch_size, 1), dtype=torch.bool)
        return self._observation(
            perception, done=falses, terminated=falses.clone(), truncated=falses.clone()
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").detach().cpu().numpy()
        before = self.world.lit.copy() if self.goal_mode is None else None
        perception, activated = self.world.step(action)
        self.steps += 1
        if before is not None:
            # counts as float32 products: NumPy's reductions along a short axis are slow
            newly = (perception.lit & ~before).astype(np.float32)
            reward = newly @ self._ones
            terminated = perception.lit.astype(np.float32) @ self._ones == self.task.n
        else:
            terminated = activated[self._rows, self.goals]
            reward = terminated.astype(np.float32)
        truncated = self.steps >= self.max_steps
        return self._observation(
            perception,
            reward=torch.from_numpy(reward[:, None]),
            terminated=torch.from_numpy(terminated[:, None]),
            truncated=torch.from_numpy(truncated[:, None]),
            done=torch.from_numpy((terminated | truncated)[:, None]),
        )

    def _set_seed(self, seed: int | None) -> None:
        self.rng = np.random.default_rng(seed)
        if getattr(self, "perception", None) == "camera_model":
            self.world.seed(seed)  # type: ignore[attr-defined]


def reach_skill(step_size: float) -> BatchedSkill:
    """The scripted straight-line reach onto each world's goal (the options env's default)."""

    def skill(goals: np.ndarray, perception: Perception) -> np.ndarray:
        rows = np.arange(len(goals))
        return np.clip(perception.offsets[rows, goals] / step_size, -1.0, 1.0)

    return skill


class ButtonOptionsTorchEnv(EnvBase):
    """The options level over a batch of ``B`` kinematic worlds, as a TorchRL environment.

    The action (categorical, ``(B,)``) is the goal whose skill runs one trial in each world:
    until its goal is achieved, ``trial_steps`` steps have passed, or the episode's goal is
    achieved on the way, as in :class:`~hgrail_bench.envs.options.ButtonOptionsEnv`. The
    worlds run their trials together (a loop over the steps of a trial, never over the
    worlds); a world whose option has ended waits with a zero action, which presses nothing.

    Observation keys: ``observation`` (the lit vector as float 0/1), ``lit`` (bool),
    ``action_mask`` (the options that make sense: ``all``, or ``unlit`` buttons and the
    goal; TorchRL's ``ActionMask`` transform reads it), and the SMDP facts of the last
    option: ``option``, ``k`` (steps run), ``discount`` (``gamma^k``, what an SMDP learner
    bootstraps with), ``ended_early`` and ``achieved``. Episodes are one epoch:
    ``truncated`` after ``trials`` options.

    :param batch_size: ``B``.
    :param skills: a :data:`BatchedSkill`; default: scripted straight-line reaching.
    :param trial_steps: T, the steps after which an option times out.
    :param trials: K, the options per episode.
    :param goal: a button name, or ``None`` (reward: buttons newly lit).
    :param reward: ``sum`` of the per-step rewards, or ``discounted`` (``sum_t gamma^t r_t``).
    :param gamma: the per-step discount.
    :param mask: ``all`` or ``unlit``.
    :param graph: the dependency graph (preset name or mapping); left out, ``task``'s (at
        epoch 0), or G1 without a task.
    :param task: a full :class:`ButtonTask` instead of the default.
    :param device: where the tensordicts live.
    :param seed: unused by the scripted skills (the world is deterministic); kept for
        ``set_seed``.
    """

    def __init__(
        self,
        batch_size: int = 256,
        skills: BatchedSkill | None = None,
        trial_steps: int = TRIAL_STEPS,
        trials: int = TRIALS_PER_EPOCH,
        goal: str | None = None,
        reward: Literal["sum", "discounted"] = "sum",
        gamma: float = 0.99,
        mask: Literal["all", "unlit"] = "all",
        graph: GraphSpec | None = None,
        task: ButtonTask | None = None,
        device: torch.device | str = "cpu",
        seed: int | None = None,
    ) -> None:
        if reward not in ("sum", "discounted"):
            raise ValueError(f"reward must be 'sum' or 'discounted', not {reward!r}")
        if mask not in ("all", "unlit"):
            raise ValueError(f"mask must be 'all' or 'unlit', not {mask!r}")
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], not {gamma!r}")
        if trial_steps < 1 or trials < 1:
            raise ValueError("trial_steps and trials must be positive")
        super().__init__(device=device, batch_size=torch.Size([batch_size]))
        self.buttons = ButtonWorldEnv(batch_size, graph, goal, task=task, seed=seed)
        self.task = self.buttons.task
        self.skills = skills if skills is not None else reach_skill(self.task.step_size)
        self.trial_steps, self.trials = trial_steps, trials
        self.reward_mode, self.gamma, self.mask = reward, gamma, mask
        self.goal = self.buttons.goals[0] if goal is not None else -1
        self.trials_run = np.zeros(batch_size, dtype=np.int64)
        self._make_specs()

    def _make_specs(self) -> None:
        shape, device, n = tuple(self.batch_size), self.device, self.task.n

        def flag() -> Categorical:
            return Categorical(2, shape=(*shape, 1), dtype=torch.bool, device=device)

        self.observation_spec = Composite(
            observation=Bounded(0.0, 1.0, shape=(*shape, n), dtype=torch.float32, device=device),
            lit=Binary(n, shape=(*shape, n), dtype=torch.bool, device=device),
            action_mask=Binary(n, shape=(*shape, n), dtype=torch.bool, device=device),
            option=Bounded(-1, n - 1, shape=shape, dtype=torch.int64, device=device),
            k=Bounded(0, self.trial_steps, shape=(*shape, 1), dtype=torch.int64, device=device),
            discount=Bounded(0.0, 1.0, shape=(*shape, 1), dtype=torch.float32, device=device),
            ended_early=flag(),
            achieved=flag(),
            shape=shape,
            device=device,
        )
        self.action_spec = Categorical(n, shape=shape, dtype=torch.int64, device=device)
        self.reward_spec = Unbounded(shape=(*shape, 1), dtype=torch.float32, device=device)
        self.done_spec = _done_spec(shape, device)

    def action_masks(self) -> np.ndarray:
        """``(B, n)`` bool: the options that make sense now."""
        lit = self.buttons.world.lit
        if self.mask == "all":
            return np.ones(lit.shape, dtype=bool)
        allowed = ~lit
        if self.goal >= 0:
            allowed[:, self.goal] = True
        return allowed

    def _observation(self, facts: dict[str, np.ndarray]) -> TensorDict:
        lit = self.buttons.world.lit.copy()
        entries = {
            "observation": torch.from_numpy(lit.astype(np.float32)),
            "lit": torch.from_numpy(lit),
            "action_mask": torch.from_numpy(self.action_masks()),
            **{key: torch.from_numpy(value) for key, value in facts.items()},
        }
        return TensorDict(entries, batch_size=self.batch_size).to(self.device)

    def _reset(self, tensordict: TensorDictBase | None, **kwargs: Any) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        b = self.batch_size[0]
        where = np.ones(b, dtype=bool) if mask is None else mask.reshape(-1).cpu().numpy()
        self.buttons.world.reset_where(where)
        self.trials_run[where] = 0
        no = np.zeros((b, 1), dtype=bool)
        facts: dict[str, np.ndarray] = {
            "option": np.full(b, -1, dtype=np.int64),
            "k": np.zeros((b, 1), dtype=np.int64),
            "discount": np.ones((b, 1), dtype=np.float32),
            "ended_early": no,
            "achieved": no.copy(),
        }
        out = self._observation(facts)
        out.update({"done": torch.from_numpy(no.copy()).to(self.device)})
        out.update({"terminated": out["done"].clone(), "truncated": out["done"].clone()})
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        options = tensordict.get("action").reshape(-1).cpu().numpy().astype(np.int64)
        world, b = self.buttons.world, len(options)
        rows = np.arange(b)
        running = np.ones(b, dtype=bool)
        achieved = np.zeros(b, dtype=bool)
        terminated = np.zeros(b, dtype=bool)
        k = np.zeros(b, dtype=np.int64)
        reward = np.zeros(b, dtype=np.float64)
        perception = world.perceive()
        for t in range(self.trial_steps):
            actions = self.skills(options, perception) * running[:, None]
            before = world.lit.copy()
            perception, activated = world.step(actions)
            if self.goal < 0:
                step_reward = (perception.lit & ~before).sum(axis=1).astype(np.float64)
                over = perception.lit.all(axis=1)
            else:
                step_reward = activated[:, self.goal].astype(np.float64)
                over = activated[:, self.goal]
            discount = self.gamma**t if self.reward_mode == "discounted" else 1.0
            reward += np.where(running, step_reward * discount, 0.0)
            k += running
            achieved |= running & activated[rows, options]
            terminated |= running & over
            running &= ~(achieved | terminated)
            if not running.any():
                break
        self.trials_run += 1
        truncated = (self.trials_run >= self.trials) & ~terminated
        facts: dict[str, np.ndarray] = {
            "option": options,
            "k": k[:, None],
            "discount": (self.gamma ** k[:, None]).astype(np.float32),
            "ended_early": (k < self.trial_steps)[:, None],
            "achieved": achieved[:, None],
        }
        out = self._observation(facts)
        out.update(
            {
                "reward": torch.from_numpy(reward.astype(np.float32)[:, None]).to(self.device),
                "terminated": torch.from_numpy(terminated[:, None]).to(self.device),
                "truncated": torch.from_numpy(truncated[:, None]).to(self.device),
                "done": torch.from_numpy((terminated | truncated)[:, None]).to(self.device),
            }
        )
        return out

    def _set_seed(self, seed: int | None) -> None:
        self.buttons._set_seed(seed)
