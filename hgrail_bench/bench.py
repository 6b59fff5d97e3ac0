"""Speed of the kinematic world: through the Gymnasium env, and batched."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from .envs.kinematic import KinematicWorld
from .envs.task import ButtonTask


def _timed(step: Any, count: int) -> float:
    start = time.perf_counter()
    for i in range(count):
        step(i)
    return time.perf_counter() - start


def bench_gym_env(steps: int = 100_000, seed: int = 0) -> float:
    """World steps/s of ``gymnasium.make("hgrail_bench/Buttons-v0")`` (all its wrappers),
    random actions, resets included."""
    import gymnasium as gym

    env = gym.make("hgrail_bench/Buttons-v0")
    env.reset(seed=seed)
    actions = np.random.default_rng(seed).uniform(-1, 1, (steps, 3)).astype(np.float32)

    def step(i: int) -> None:
        _, _, terminated, truncated, _ = env.step(actions[i])
        if terminated or truncated:
            env.reset()

    env.step(actions[0])  # the first step runs the passive checker
    rate = steps / _timed(step, steps)
    env.close()
    return rate


def bench_batched(batch: int = 4096, steps: int = 500, seed: int = 0) -> float:
    """World steps/s of a batch of ``batch`` kinematic worlds stepped together."""
    world = KinematicWorld(ButtonTask.default(), batch)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, (8, batch, 3))
    world.step(actions[0])
    elapsed = _timed(lambda i: world.step(actions[i % 8]), steps)
    return batch * steps / elapsed


def bench_kinematic(batch: int = 4096, gym_steps: int = 100_000, batched_steps: int = 500) -> dict:
    gym_rate = bench_gym_env(gym_steps)
    batched_rate = bench_batched(batch, batched_steps)
    return {
        "backend": "kinematic",
        "gym_env_steps_per_s": round(gym_rate),
        "batch": batch,
        "batched_steps_per_s": round(batched_rate),
        "targets": {"gym_env_steps_per_s": 30_000, "batched_steps_per_s": 2_000_000},
    }
