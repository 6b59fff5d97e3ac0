"""Flat goal-conditioned Stable-Baselines3 baselines: one PPO or SAC model for every goal,
trained with uniformly sampled goals (what a user would otherwise pick).

The protocol owns the env loop, so SB3 never calls ``learn``: its policy acts in
:meth:`~FlatSB3.act`, its buffer is filled in :meth:`~FlatSB3.observe` and its ``train()`` runs
when the buffer says so, exactly as in SB3's own ``collect_rollouts`` (PPO) and
``OffPolicyAlgorithm.learn`` (SAC). An episode is a trial: it terminates when the goal is
achieved (reward 1) and is truncated at the trial's timeout.
"""

from __future__ import annotations

import contextlib
import copy
import random
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, ClassVar, Literal, cast

import gymnasium as gym
import numpy as np
import torch as th
from pydantic import Field
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.logger import Logger

from ..envs.world import Perception
from .base import MAX_SIZE, Agent, Params, TaskView, vector_observation, with_goal_onehot
from .sb3_actor import NumpySACActor

#: SB3 array attributes of the buffers, saved and restored verbatim.
ROLLOUT_ARRAYS = (
    "observations",
    "actions",
    "rewards",
    "returns",
    "episode_starts",
    "values",
    "log_probs",
    "advantages",
)
REPLAY_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


class SB3Params(Params):
    """What the flat PPO and SAC baselines share."""

    learning_rate: float = Field(default=3e-4, gt=0, description="Adam learning rate")
    gamma: float = Field(default=0.99, gt=0, le=1, description="discount factor")
    net_arch: list[int] = Field(
        default_factory=lambda: [64, 64],
        description="hidden layer sizes of the policy and value (critic) networks",
    )
    length_scale: float = Field(
        default=0.1,
        gt=0,
        description="metres per observation unit: distances and offsets are divided by it",
    )
    device: Literal["cpu", "cuda", "auto"] = Field(default="cpu", description="torch device")


class PPOParams(SB3Params):
    """Flat goal-conditioned PPO (SB3 defaults except the smaller rollout)."""

    n_steps: int = Field(default=512, gt=1, description="steps collected between updates")
    batch_size: int = Field(default=64, gt=1, description="minibatch size of an update")
    n_epochs: int = Field(
        default=10, gt=0, le=MAX_SIZE, description="passes over the rollout per update"
    )
    gae_lambda: float = Field(default=0.95, ge=0, le=1, description="GAE lambda")
    clip_range: float = Field(default=0.2, gt=0, description="PPO clipping parameter")
    ent_coef: float = Field(default=0.0, ge=0, description="entropy bonus coefficient")


class SACParams(SB3Params):
    """Flat goal-conditioned SAC, optionally with HER-style relabelling."""

    learning_rate: float = Field(default=3e-4, gt=0, description="Adam learning rate")
    buffer_size: int = Field(default=100_000, gt=0, description="replay buffer capacity")
    learning_starts: int = Field(
        default=1000, ge=0, description="uniform random actions, no updates, for this many steps"
    )
    batch_size: int = Field(default=256, gt=0, description="minibatch size of a gradient step")
    train_freq: int = Field(default=1, gt=0, description="environment steps between updates")
    gradient_steps: int = Field(
        default=1, gt=0, le=MAX_SIZE, description="gradient steps per update"
    )
    tau: float = Field(default=0.005, gt=0, le=1, description="target network Polyak rate")
    ent_coef: str | float = Field(
        default=0.001,
        description="entropy coefficient: a fixed number, or SB3's 'auto' (learnt from 1) or "
        "'auto_<initial>'. Kept small: while ent_coef * entropy / (1 - gamma) exceeds the "
        "success reward of 1, ending an episode by success is worth less than going on",
    )
    her: bool = Field(
        default=False,
        description="also store each trial's transitions relabelled with every other goal it "
        "achieved, up to that goal's first achievement (HER, 'episode' strategy)",
    )


class SB3Generators:
    """numpy's and Python's global generator states, kept for one SB3 model and swapped in
    around each of its calls (SB3 draws minibatches and replay samples from them), so that a
    run is reproducible whatever else shares the process, which is left as it was.

    :param seed: seeds both states.
    """

    def __init__(self, seed: int) -> None:
        self.np_state: dict[str, Any] = np.random.RandomState(seed).get_state(legacy=False)
        self.py_state: tuple[Any, ...] = random.Random(seed).getstate()

    @contextmanager
    def swapped(self) -> Iterator[None]:
        """Swap the kept states in for the duration of an SB3 call."""
        saved_np, saved_py = np.random.get_state(legacy=False), random.getstate()
        np.random.set_state(self.np_state)
        random.setstate(self.py_state)
        try:
            yield
        finally:
            self.np_state, self.py_state = np.random.get_state(legacy=False), random.getstate()
            np.random.set_state(saved_np)
            random.setstate(saved_py)


class SpacesEnv(gym.Env[np.ndarray, Any]):
    """Carries the spaces into the SB3 constructor; never stepped (the protocol steps).

    :param obs_size: length of the observation vector.
    :param action_space: default: the wrist displacement, ``Box(-1, 1, (3,))``.
    """

    observation_space: gym.spaces.Box

    def __init__(self, obs_size: int, action_space: gym.Space[Any] | None = None) -> None:
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_size,), np.float32)
        self.action_space = action_space or gym.spaces.Box(-1.0, 1.0, (3,), np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        return np.zeros(self.observation_space.shape, np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        raise NotImplementedError("the protocol owns the env loop")


class FlatSB3(Agent):
    """A single SB3 model over ``(perception, one-hot goal)``, goals drawn uniformly.

    The observation is the ``vector`` perception (distances and 3-D offsets divided by
    ``length_scale``, the lit vector) followed by a one-hot of the goal; the reward is 1 when
    the goal is achieved. Asked for a target on demand it runs the target's policy (no
    sequencing). SB3 draws from numpy's and Python's global generators (minibatch
    permutations, replay sampling); the agent keeps its own copies of their states and swaps
    them in around every SB3 call, so runs are reproducible and resumable whatever else
    shares the process. Torch's global generator is the protocol's (seeded and checkpointed
    there).

    :param task: the buttons and world geometry.
    :param params: :class:`PPOParams` or :class:`SACParams`.
    :param seed: training seed (also SB3's ``seed``).
    :param sees_lit: whether the observation holds the lit vector (``False``: context-free
        skills, as the SB3 skills of H-GRAIL and M-GRAIL are).
    """

    Params: ClassVar[type[Params]] = SB3Params
    params: SB3Params
    model: BaseAlgorithm

    def __init__(self, task: TaskView, params: SB3Params, seed: int, sees_lit: bool = True) -> None:
        super().__init__(task, params, seed)
        self.sees_lit = sees_lit
        self._generators = SB3Generators(seed)
        self.steps = 0
        with self._sb3_generators():
            self.model = self._build(SpacesEnv(self.observation_size), seed)
        self.model.set_logger(Logger(folder=None, output_formats=[]))

    def _build(self, env: gym.Env, seed: int) -> BaseAlgorithm:
        raise NotImplementedError

    def _shared_kwargs(self, seed: int) -> dict[str, Any]:
        """The constructor arguments every SB3 algorithm here takes from :class:`SB3Params`."""
        p = self.params
        return {
            "learning_rate": p.learning_rate,
            "gamma": p.gamma,
            "policy_kwargs": {"net_arch": list(p.net_arch)},
            "device": p.device,
            "seed": seed,
        }

    def _sb3_generators(self) -> contextlib.AbstractContextManager[None]:
        """Swap the agent's numpy and Python global generator states in for an SB3 call."""
        return self._generators.swapped()

    @property
    def observation_size(self) -> int:
        """``6n`` (distances, lit vector, offsets, one-hot goal), ``5n`` without the lit vector."""
        return (6 if self.sees_lit else 5) * self.n

    def base_observation(self, perception: Perception) -> np.ndarray:
        """``(B, 5n)``: distances and offsets in ``length_scale`` units, and the lit vector
        (``(B, 4n)`` without it)."""
        return vector_observation(perception, self.params.length_scale, self.sees_lit)

    def with_goals(self, base: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """``(B, 6n)``: a base observation followed by the one-hot of ``goals``."""
        return with_goal_onehot(base, goals, self.n)

    def observation(self, perception: Perception, goals: np.ndarray) -> np.ndarray:
        return self.with_goals(self.base_observation(perception), goals)

    def select_goal(self, lit: np.ndarray) -> int:
        return int(self.rng.integers(self.n))

    def greedy(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic actions of the current policy, ``(B, 3)`` in ``[-1, 1]``."""
        actions, _ = self.model.policy.predict(obs, deterministic=True)
        return np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)

    def scalars(self) -> dict[str, float]:
        out = {"sb3/timesteps": float(self.steps)}
        for key, value in self.model.logger.name_to_value.items():
            if key.startswith("train/") and np.isfinite(value):
                out["sb3/" + key.removeprefix("train/")] = float(value)
        return out

    # -- state ---------------------------------------------------------------------------
    def _model_state(self) -> dict[str, Any]:
        """The SB3 model's learning state (networks, optimisers, buffer, counters)."""
        raise NotImplementedError

    def _load_model_state(self, state: dict[str, Any]) -> None:
        raise NotImplementedError

    def state_dict(self) -> dict[str, Any]:
        skip = ("task", "params", "model")
        state = copy.deepcopy({k: v for k, v in vars(self).items() if k not in skip})
        state["model"] = self._model_state()
        state["model"]["n_updates"] = self.model._n_updates
        state["model"]["logged"] = dict(self.model.logger.name_to_value)
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        state = copy.deepcopy(state)
        model = state.pop("model")
        vars(self).update(state)
        self._load_model_state(model)
        self.model._n_updates = model["n_updates"]
        self.model.logger.name_to_value.clear()
        self.model.logger.name_to_value.update(model["logged"])


def buffer_state(buffer: Any, names: tuple[str, ...], upto: int | None) -> dict[str, Any]:
    """A copy of an SB3 buffer's arrays ``names`` (up to row ``upto``) and its position."""
    arrays = {name: getattr(buffer, name)[:upto].copy() for name in names}
    return {"arrays": arrays, "pos": buffer.pos, "full": buffer.full}


def load_buffer(buffer: Any, state: dict[str, Any]) -> None:
    """Restore what :func:`buffer_state` saved into ``buffer``."""
    for name, saved in state["arrays"].items():
        current = getattr(buffer, name)
        if current.shape == saved.shape:
            current[...] = saved
        else:
            current[: len(saved)] = saved
    buffer.pos, buffer.full = state["pos"], state["full"]


class FlatPPO(FlatSB3):
    """Flat goal-conditioned PPO driven step by step.

    Each training step runs the policy forward (action, value, log-probability) in
    :meth:`act`; :meth:`observe` stores the transition in ``model.rollout_buffer`` with the
    episode-start flags SB3 would have set. A transition is stored one step late, when it is
    known whether the trial went on: on a timeout (truncation, not termination) its reward
    gets ``gamma * V(last observation)``, as SB3 does with ``TimeLimit.truncated``. When the
    buffer is full the returns and advantages are computed from the value of the last next
    observation and ``model.train()`` runs.

    Paper: Schulman et al., "Proximal Policy Optimization Algorithms", 2017.
    Reference: Raffin et al., "Stable-Baselines3", JMLR 2021 (``OnPolicyAlgorithm``).

    :param task: the buttons and world geometry.
    :param params: :class:`PPOParams`.
    :param seed: training seed.
    """

    Params = PPOParams
    params: PPOParams
    model: PPO

    def __init__(self, task: TaskView, params: PPOParams, seed: int, sees_lit: bool = True) -> None:
        super().__init__(task, params, seed, sees_lit)
        self.episode_start = True
        self._acted: tuple[np.ndarray, np.ndarray, float, float] | None = None
        self._pending: dict[str, Any] | None = None

    def _build(self, env: gym.Env, seed: int) -> BaseAlgorithm:
        p = self.params
        return PPO(
            "MlpPolicy",
            env,
            n_steps=p.n_steps,
            batch_size=p.batch_size,
            n_epochs=p.n_epochs,
            gae_lambda=p.gae_lambda,
            clip_range=p.clip_range,
            ent_coef=p.ent_coef,
            **self._shared_kwargs(seed),
        )

    def act(
        self, goals: np.ndarray, perception: Perception, explore: bool, rng: np.random.Generator
    ) -> np.ndarray:
        obs = self.observation(perception, goals)
        if not explore:
            return self.greedy(obs)
        policy = self.model.policy
        policy.set_training_mode(False)
        with th.no_grad():
            actions, values, log_probs = policy(th.as_tensor(obs, device=self.model.device))
        raw = actions.cpu().numpy()
        self._acted = (obs[0], raw[0], float(values[0, 0]), float(log_probs[0]))
        return np.clip(raw, -1.0, 1.0).astype(np.float64)

    def _value(self, obs: np.ndarray) -> float:
        with th.no_grad():
            tensor = th.as_tensor(obs[None], device=self.model.device)
            return float(self.model.policy.predict_values(tensor)[0, 0])

    def observe(
        self,
        goal: int,
        perception: Perception,
        action: np.ndarray,
        next_perception: Perception,
        activated: np.ndarray,
    ) -> None:
        assert self._acted is not None, "observe() follows an exploring act()"
        if self._pending is not None:  # the trial went on: not the trial's last step
            self._store(**self._pending, done=False)
        obs, raw, value, log_prob = self._acted
        self._acted = None
        terminated = bool(activated[goal])
        next_obs = self.observation(next_perception, np.array([goal]))[0]
        self._pending = {
            "obs": obs,
            "action": raw,
            "reward": float(terminated),
            "value": value,
            "log_prob": log_prob,
            "next_obs": next_obs,
        }
        if terminated:
            self._store(**self._pending, done=True)
            self._pending = None

    def end_trial(self, goal: int, success: bool, lit_before: np.ndarray, lit: np.ndarray) -> None:
        if self._pending is not None:  # timeout: truncation, bootstrap from V(last obs)
            pending = self._pending
            pending["reward"] += self.params.gamma * self._value(pending["next_obs"])
            self._store(**pending, done=True)
            self._pending = None

    def _store(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: float,
        value: float,
        log_prob: float,
        next_obs: np.ndarray,
        done: bool,
    ) -> None:
        buffer = self.model.rollout_buffer
        buffer.add(
            obs[None],
            action[None],
            np.array([reward], dtype=np.float32),
            np.array([self.episode_start], dtype=np.float32),
            th.tensor([value]),
            th.tensor([log_prob]),
        )
        self.episode_start = done
        self.steps += 1
        self.model.num_timesteps = self.steps
        if buffer.full:
            last_value = th.tensor([[0.0 if done else self._value(next_obs)]])
            buffer.compute_returns_and_advantage(last_values=last_value, dones=np.array([done]))
            with self._sb3_generators():
                self.model.train()
            self.model.policy.set_training_mode(False)
            buffer.reset()

    def _model_state(self) -> dict[str, Any]:
        policy = self.model.policy
        return {
            "policy": copy.deepcopy(policy.state_dict()),
            "optimizer": copy.deepcopy(policy.optimizer.state_dict()),
            "buffer": buffer_state(self.model.rollout_buffer, ROLLOUT_ARRAYS, None),
        }

    def _load_model_state(self, state: dict[str, Any]) -> None:
        policy = self.model.policy
        policy.load_state_dict(state["policy"])
        policy.optimizer.load_state_dict(state["optimizer"])
        load_buffer(self.model.rollout_buffer, state["buffer"])
        self.model.num_timesteps = self.steps


class FlatSAC(FlatSB3):
    """Flat goal-conditioned SAC driven step by step.

    Exploring actions are uniform for the first ``learning_starts`` steps, then sampled from
    the policy, evaluated in NumPy with the actor's weights copied after every update
    (:class:`~agents.sb3_actor.NumpySACActor`: the same function, without torch's per-call
    overhead; the noise comes from the agent's generator). Every transition goes to
    ``model.replay_buffer`` with ``done`` set only on success: a timeout is a truncation,
    and the stored next observation is the real one, so the one-step target bootstraps from
    it (what SB3 achieves with ``TimeLimit.truncated``).
    After ``learning_starts`` steps, every ``train_freq`` steps ``model.train`` runs
    ``gradient_steps`` gradient steps. With ``her``, at the end of each trial its transitions
    are stored again with each other goal that lit during it, up to that goal's first
    achievement (rewarded and terminal there). The entropy coefficient is fixed and small by
    default: with SB3's learnt one (starting at 1) the soft values of going on (about
    ``ent_coef * entropy / (1 - gamma)``, 20 here) dwarf the success reward, and the policy
    learns to avoid the buttons (see docs/sb3.md).

    Paper: Haarnoja et al., "Soft Actor-Critic Algorithms and Applications", 2018; HER:
    Andrychowicz et al., "Hindsight Experience Replay", NeurIPS 2017.
    Reference: Raffin et al., "Stable-Baselines3", JMLR 2021 (``OffPolicyAlgorithm``).

    :param task: the buttons and world geometry.
    :param params: :class:`SACParams`.
    :param seed: training seed.
    """

    Params = SACParams
    params: SACParams
    model: SAC

    def __init__(self, task: TaskView, params: SACParams, seed: int, sees_lit: bool = True) -> None:
        super().__init__(task, params, seed, sees_lit)
        self._trial: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        #: the policy in NumPy for acting (torch's per-call overhead dwarfs this small MLP)
        self.actor = NumpySACActor(self.model.actor)

    def _build(self, env: gym.Env, seed: int) -> BaseAlgorithm:
        p = self.params
        return SAC(
            "MlpPolicy",
            env,
            buffer_size=p.buffer_size,
            learning_starts=p.learning_starts,
            batch_size=p.batch_size,
            tau=p.tau,
            ent_coef=p.ent_coef,
            train_freq=p.train_freq,
            gradient_steps=p.gradient_steps,
            **self._shared_kwargs(seed),
        )

    def act(
        self, goals: np.ndarray, perception: Perception, explore: bool, rng: np.random.Generator
    ) -> np.ndarray:
        obs = self.observation(perception, goals)
        if not explore:
            return self.actor(obs, True, rng)
        if self._warming_up():
            return rng.uniform(-1.0, 1.0, size=(len(goals), 3))
        return self.actor(obs, False, rng)

    def _warming_up(self) -> bool:
        """Whether exploring actions are still uniform (the first ``learning_starts``)."""
        return self.steps < self.params.learning_starts

    def _add(
        self, base: np.ndarray, next_base: np.ndarray, goal: int, action: np.ndarray, hit: bool
    ) -> None:
        goals = np.array([goal])
        buffer = cast(ReplayBuffer, self.model.replay_buffer)  # built with the model
        buffer.add(
            self.with_goals(base[None], goals),
            self.with_goals(next_base[None], goals),
            np.asarray(action, dtype=np.float32)[None],
            np.array([float(hit)], dtype=np.float32),
            np.array([hit]),
            [{}],
        )

    def observe(
        self,
        goal: int,
        perception: Perception,
        action: np.ndarray,
        next_perception: Perception,
        activated: np.ndarray,
    ) -> None:
        base = self.base_observation(perception)[0]
        next_base = self.base_observation(next_perception)[0]
        self._add(base, next_base, goal, action, bool(activated[goal]))
        if self.params.her:
            self._trial.append((base, next_base, np.array(action), np.array(activated)))
        self.steps += 1
        self.model.num_timesteps = self.steps
        p = self.params
        if self._update_due():
            with self._sb3_generators():
                self.model.train(gradient_steps=p.gradient_steps, batch_size=p.batch_size)
            self.actor.sync(self.model.actor)

    def _update_due(self) -> bool:
        """Whether ``model.train`` runs after this step: every ``train_freq`` steps once
        ``learning_starts`` steps have been taken."""
        p = self.params
        return self.steps > p.learning_starts and self.steps % p.train_freq == 0

    def end_trial(self, goal: int, success: bool, lit_before: np.ndarray, lit: np.ndarray) -> None:
        if self._trial:
            activated = np.array([step[3] for step in self._trial])
            for other in np.flatnonzero(activated.any(axis=0)):
                if other == goal:
                    continue
                first = int(np.argmax(activated[:, other]))
                for t, (base, next_base, action, _) in enumerate(self._trial[: first + 1]):
                    self._add(base, next_base, int(other), action, t == first)
        self._trial = []

    def _model_state(self) -> dict[str, Any]:
        model = self.model
        buffer = model.replay_buffer
        assert buffer is not None
        upto = None if buffer.full else buffer.pos
        state: dict[str, Any] = {
            "policy": copy.deepcopy(model.policy.state_dict()),
            "actor_optimizer": copy.deepcopy(model.actor.optimizer.state_dict()),
            "critic_optimizer": copy.deepcopy(model.critic.optimizer.state_dict()),
            "buffer": buffer_state(buffer, REPLAY_ARRAYS, upto),
        }
        if model.ent_coef_optimizer is not None:  # a learnt entropy coefficient
            log_ent_coef = cast(th.Tensor, model.log_ent_coef)  # learnt with its optimizer
            state["log_ent_coef"] = log_ent_coef.detach().clone()
            state["ent_coef_optimizer"] = copy.deepcopy(model.ent_coef_optimizer.state_dict())
        return state

    def _load_model_state(self, state: dict[str, Any]) -> None:
        model = self.model
        model.policy.load_state_dict(state["policy"])
        model.actor.optimizer.load_state_dict(state["actor_optimizer"])
        model.critic.optimizer.load_state_dict(state["critic_optimizer"])
        if model.ent_coef_optimizer is not None:
            with th.no_grad():
                cast(th.Tensor, model.log_ent_coef).copy_(state["log_ent_coef"])
            model.ent_coef_optimizer.load_state_dict(state["ent_coef_optimizer"])
        assert model.replay_buffer is not None
        load_buffer(model.replay_buffer, state["buffer"])
        model.num_timesteps = self.steps
        self.actor.sync(model.actor)
