"""An all-SB3 hierarchy: what a user would assemble from Stable-Baselines3 alone.

A high-level SB3 ``DQN`` chooses the option (the goal whose skill runs this trial) from the
lit vector and the target; low-level SAC+HER skills (``agents/sb3_skills.py``) run it.
Targets are drawn uniformly (no intrinsic motivation); the high level is rewarded 1 when the
target is achieved, which ends the chain, and each trial is one SMDP transition discounted
by ``gamma^k`` over the ``k`` steps the option ran (SB3's DQN takes per-sample discounts
from its replay buffer, as for n-step returns).
"""

from __future__ import annotations

import copy
from typing import Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from pydantic import Field
from stable_baselines3 import DQN
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from ..envs.world import ObsMode, Perception
from .base import MAX_SIZE, Agent, Params, TaskView
from .sb3 import REPLAY_ARRAYS, SB3Generators, SpacesEnv, buffer_state, load_buffer
from .sb3_skills import SACSkillParams, SB3SkillParams, SB3Skills

SMDP_ARRAYS = (*REPLAY_ARRAYS, "discounts")


class SMDPReplayBuffer(ReplayBuffer):
    """SB3's replay buffer with a discount per transition, ``gamma^k`` for an option that ran
    ``k`` steps, returned in the samples (``discounts``), which SB3's DQN uses in place of
    ``gamma``. ``add`` reads it from ``infos[0]["discount"]``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.discounts = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        self.discounts[self.pos] = [info["discount"] for info in infos]
        super().add(obs, next_obs, action, reward, done, infos)

    def _get_samples(
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> ReplayBufferSamples:
        samples = super()._get_samples(batch_inds, env)
        discounts = self.discounts[batch_inds, 0].reshape(-1, 1)
        return samples._replace(discounts=self.to_torch(discounts))


class DQNParams(Params):
    """The high-level DQN over options (SB3 defaults scaled to option steps)."""

    learning_rate: float = Field(default=1e-3, gt=0, description="Adam learning rate")
    gamma: float = Field(
        default=0.99, gt=0, le=1, description="discount per world step (an option: gamma^k)"
    )
    net_arch: list[int] = Field(
        default_factory=lambda: [64, 64], description="hidden layer sizes of the Q-network"
    )
    buffer_size: int = Field(default=10_000, gt=0, description="replay capacity, option steps")
    learning_starts: int = Field(
        default=100, ge=0, description="uniform random options, no updates, for this many"
    )
    batch_size: int = Field(default=32, gt=0, description="minibatch size of a gradient step")
    gradient_steps: int = Field(
        default=1, gt=0, le=MAX_SIZE, description="gradient steps per option step"
    )
    target_update_interval: int = Field(
        default=100, gt=0, description="option steps between target-network copies"
    )
    exploration_steps: int = Field(
        default=1000, gt=0, description="option steps over which epsilon falls linearly"
    )
    exploration_initial_eps: float = Field(default=1.0, ge=0, le=1, description="epsilon at 0")
    exploration_final_eps: float = Field(
        default=0.05, ge=0, le=1, description="epsilon after exploration_steps"
    )


class HierSB3Params(Params):
    """The all-SB3 hierarchy: a DQN over options and SB3 skills."""

    high_level: DQNParams = Field(
        default_factory=DQNParams,
        description="DQN over (lit vector, one-hot target) -> option, reward 1 when the "
        "target is achieved, discount gamma^k per option",
    )
    skills: SB3SkillParams = Field(
        default_factory=SACSkillParams,
        description="the SB3 skill learner: {kind: sac, ...} (SAC+HER) or {kind: ppo, ...}",
    )


class HierSB3(Agent):
    """A DQN choosing options (goals) for uniformly drawn targets, over SB3 skills.

    Each chain starts with a uniform target ``g``. Every trial, the DQN chooses from
    ``(lit, one-hot g)`` the goal whose context-free skill runs (epsilon-greedy while
    learning); the transition to the state after the trial is stored with reward 1 and
    ``done`` if ``g`` was achieved during it (which ends the chain) and discount ``gamma^k``.
    The end of an epoch truncates a chain (bootstrapped, never terminal). Asked for ``g`` on
    demand, the greedy DQN chooses each trial's goal.

    Paper: Mnih et al., "Human-level control through deep reinforcement learning", 2015
    (DQN); Sutton, Precup and Singh, 1999 (options, SMDP Q-learning); skills as
    :class:`~agents.sb3_skills.SB3Skills`.

    :param task: the buttons and world geometry.
    :param params: :class:`HierSB3Params`.
    :param seed: training seed.
    """

    Params: ClassVar[type[Params]] = HierSB3Params
    params: HierSB3Params
    perception: ClassVar[ObsMode] = "vector"

    def __init__(self, task: TaskView, params: HierSB3Params, seed: int) -> None:
        super().__init__(task, params, seed)
        self.skills = SB3Skills(task, self.params.skills, False, seed)
        high_seed = (seed + 1) % 2**32
        self._generators = SB3Generators(high_seed)
        with self._generators.swapped():
            self.model = self._build(high_seed)
        self.model.set_logger(Logger(folder=None, output_formats=[]))
        self.target: int | None = None
        self.option_steps = 0
        self.trial_steps = 0
        self.activated = np.zeros(self.n, dtype=bool)
        self._chosen: tuple[np.ndarray, int] | None = None

    def _build(self, seed: int) -> DQN:
        p = self.params.high_level
        return DQN(
            "MlpPolicy",
            SpacesEnv(2 * self.n, spaces.Discrete(self.n)),
            learning_rate=p.learning_rate,
            gamma=p.gamma,
            buffer_size=p.buffer_size,
            learning_starts=p.learning_starts,
            batch_size=p.batch_size,
            train_freq=1,
            gradient_steps=p.gradient_steps,
            target_update_interval=p.target_update_interval,
            replay_buffer_class=SMDPReplayBuffer,
            policy_kwargs={"net_arch": list(p.net_arch)},
            device="cpu",
            seed=seed,
        )

    def _observation(self, lit: np.ndarray, target: int) -> np.ndarray:
        onehot = np.zeros(self.n, dtype=np.float32)
        onehot[target] = 1.0
        return np.concatenate([np.asarray(lit, dtype=np.float32), onehot])

    def epsilon(self) -> float:
        """The exploration rate after the option steps taken so far."""
        p = self.params.high_level
        progress = min(1.0, self.option_steps / p.exploration_steps)
        initial, final = p.exploration_initial_eps, p.exploration_final_eps
        return initial + progress * (final - initial)

    def _greedy(self, obs: np.ndarray) -> int:
        with th.no_grad():
            q = self.model.q_net(th.as_tensor(obs[None], device=self.model.device))
        return int(q.argmax(dim=1)[0])

    def select_goal(self, lit: np.ndarray) -> int:
        self.activated[:] = False
        self.trial_steps = 0
        if self.target is None:
            self.target = int(self.rng.integers(self.n))
        obs = self._observation(lit, self.target)
        warm_up = self.option_steps < self.params.high_level.learning_starts
        if warm_up or self.rng.random() < self.epsilon():
            goal = int(self.rng.integers(self.n))
        else:
            goal = self._greedy(obs)
        self._chosen = (obs, goal)
        return goal

    def current_target(self) -> int | None:
        return self.target

    def act(
        self, goals: np.ndarray, perception: Perception, explore: bool, rng: np.random.Generator
    ) -> np.ndarray:
        return self.skills.act(goals, perception, explore, rng)

    def observe(
        self,
        goal: int,
        perception: Perception,
        action: np.ndarray,
        next_perception: Perception,
        activated: np.ndarray,
    ) -> None:
        self.activated |= activated
        self.trial_steps += 1
        self.skills.observe(goal, perception, action, next_perception, activated)

    def end_trial(self, goal: int, success: bool, lit_before: np.ndarray, lit: np.ndarray) -> None:
        self.skills.end_trial(goal, success, lit_before, lit)
        assert self._chosen is not None and self.target is not None
        obs, chosen = self._chosen
        reached = bool(self.activated[self.target])
        p = self.params.high_level
        self.model.replay_buffer.add(  # type: ignore[union-attr]
            obs[None],
            self._observation(lit, self.target)[None],
            np.array([[chosen]]),
            np.array([float(reached)], dtype=np.float32),
            np.array([reached]),
            [{"discount": p.gamma**self.trial_steps}],
        )
        self.option_steps += 1
        self.model.num_timesteps = self.option_steps
        with self._generators.swapped():
            if self.option_steps > p.learning_starts:
                self.model.train(gradient_steps=p.gradient_steps, batch_size=p.batch_size)
            self.model._on_step()  # target-network copies every target_update_interval
        self._chosen = None
        if reached:
            self.target = None

    def end_epoch(self, epoch: int) -> None:
        self.target = None  # the chain is truncated; its last transition bootstraps

    def next_subgoal(self, target: int, lit: np.ndarray) -> int:
        return self._greedy(self._observation(lit, target))

    def scalars(self) -> dict[str, float]:
        out = {f"skills/{k}": v for k, v in self.skills.scalars().items()}
        out["high_level/epsilon"] = self.epsilon()
        out["high_level/option_steps"] = float(self.option_steps)
        for key, value in self.model.logger.name_to_value.items():
            if key.startswith("train/") and np.isfinite(value):
                out["high_level/" + key.removeprefix("train/")] = float(value)
        return out

    def state_dict(self) -> dict[str, Any]:
        skip = ("task", "params", "model", "skills")
        state = copy.deepcopy({k: v for k, v in vars(self).items() if k not in skip})
        model = self.model
        buffer = model.replay_buffer
        assert buffer is not None
        state["skills"] = self.skills.state_dict()
        state["model"] = {
            "policy": copy.deepcopy(model.policy.state_dict()),
            "optimizer": copy.deepcopy(model.policy.optimizer.state_dict()),
            "buffer": buffer_state(buffer, SMDP_ARRAYS, None if buffer.full else buffer.pos),
            "n_calls": model._n_calls,
            "n_updates": model._n_updates,
            "logged": dict(model.logger.name_to_value),
        }
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        state = copy.deepcopy(state)
        self.skills.load_state_dict(state.pop("skills"))
        saved = state.pop("model")
        vars(self).update(state)
        model = self.model
        model.policy.load_state_dict(saved["policy"])
        model.policy.optimizer.load_state_dict(saved["optimizer"])
        assert model.replay_buffer is not None
        load_buffer(model.replay_buffer, saved["buffer"])
        model._n_calls, model._n_updates = saved["n_calls"], saved["n_updates"]
        model.num_timesteps = self.option_steps
        model.logger.name_to_value.clear()
        model.logger.name_to_value.update(saved["logged"])
