"""Speed of the kinematic world: through the Gymnasium env, and batched."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..envs.kinematic import KinematicWorld
from ..envs.task import ButtonTask
from ..harness.progress import Progress

#: what bench_kinematic times: the reference rates, the Gymnasium env, the batched world
KINEMATIC_TIMINGS = 3


def _timed(step: Any, count: int) -> float:
    start = time.perf_counter()
    for i in range(count):
        step(i)
    return time.perf_counter() - start


def bench_gym_env(steps: int = 100_000, seed: int = 0) -> float:
    """World steps/s of ``gymnasium.make("hgrail_bench/Buttons-v0")`` (all its wrappers),
    random actions, resets included."""
    # gymnasium's registry is only needed by these benches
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


def cartpole_steps_per_s(steps: int = 20_000, seed: int = 0) -> float:
    """Steps/s of Gymnasium's ``CartPole-v1`` through ``gymnasium.make`` (all its wrappers),
    random actions, resets included: a reference that moves with the machine's load."""
    # gymnasium's registry is only needed by these benches
    import gymnasium as gym

    env = gym.make("CartPole-v1")
    env.reset(seed=seed)
    actions = np.random.default_rng(seed).integers(0, 2, steps)

    def step(i: int) -> None:
        _, _, terminated, truncated, _ = env.step(int(actions[i]))
        if terminated or truncated:
            env.reset()

    env.step(int(actions[0]))  # the first step runs the passive checker
    rate = steps / _timed(step, steps)
    env.close()
    return rate


#: the fixed NumPy reference kernel: a world-model-sized forward pass on 32 candidates
NUMPY_KERNEL = "tanh(x @ w1 + b1) @ w2 + b2, x (32, 9), 32 tanh units, 6 outputs, float64"


def numpy_kernel_calls_per_s(calls: int = 20_000, seed: int = 0) -> float:
    """Calls/s of :data:`NUMPY_KERNEL`: small-array NumPy, the learners' kind of work."""
    rng = np.random.default_rng(seed)
    x, w1, b1 = rng.normal(size=(32, 9)), rng.normal(size=(9, 32)), rng.normal(size=32)
    w2, b2 = rng.normal(size=(32, 6)), rng.normal(size=6)

    def call(_: int) -> None:
        np.tanh(x @ w1 + b1) @ w2 + b2

    call(0)
    return calls / _timed(call, calls)


def reference_rates() -> dict[str, Any]:
    """The references every bench measures in its own run, so that figures taken on
    different days (or under different loads) compare through them."""
    return {
        "cartpole_v1_steps_per_s": round(cartpole_steps_per_s()),
        "numpy_kernel_calls_per_s": round(numpy_kernel_calls_per_s()),
        "numpy_kernel": NUMPY_KERNEL,
    }


def relative_rates(rates: dict[str, float], reference: dict[str, Any]) -> dict[str, Any]:
    """Each rate (per second) divided by each reference rate of the same run."""
    return {
        key: {
            "per_cartpole_step": round(rate / reference["cartpole_v1_steps_per_s"], 4),
            "per_numpy_kernel_call": round(rate / reference["numpy_kernel_calls_per_s"], 4),
        }
        for key, rate in rates.items()
    }


def bench_kinematic(
    batch: int = 4096,
    gym_steps: int = 100_000,
    batched_steps: int = 500,
    progress: Progress | None = None,
) -> dict:
    """The kinematic world's speeds (``progress``: told as each of the 3 timings ends)."""
    progress = progress or Progress("bench", KINEMATIC_TIMINGS, "timings", show=False)
    reference = reference_rates()
    progress.advance("reference rates")
    gym_rate = bench_gym_env(gym_steps)
    progress.advance("gymnasium env")
    batched_rate = bench_batched(batch, batched_steps)
    progress.advance("batched world")
    return {
        "backend": "kinematic",
        "gym_env_steps_per_s": round(gym_rate),
        "batch": batch,
        "batched_steps_per_s": round(batched_rate),
        "targets": {"gym_env_steps_per_s": 30_000, "batched_steps_per_s": 2_000_000},
        "reference": reference,
        "relative": relative_rates(
            {"gym_env_steps_per_s": gym_rate, "batched_steps_per_s": batched_rate}, reference
        ),
    }
