"""Speed of TorchRL collection on the button world: the native batched env beside TorchRL's
own ``GymEnv`` over the registered Gymnasium id, in one run.

Both are collected by TorchRL's single-process collector (``torchrl.collectors.Collector``,
the ``SyncDataCollector`` of earlier releases) with its default random policy, on the same
task (``hgrail_bench/Buttons-v0``: G1, no goal, episodes of one epoch): the native
:class:`~hgrail_bench.envs.torchrl_env.ButtonWorldEnv` at ``batch_size=[B]``;
``ParallelEnv(workers, GymEnv("hgrail_bench/Buttons-v0"))``, one world per worker process;
and ``SerialEnv`` of as many ``GymEnv`` in this process (on a loaded 2-core machine the
workers' round trips dominate ``ParallelEnv``, and the serial one is faster). The first
batch of each is not timed (it builds the collector's buffers and, for the parallel env,
waits for the workers).

It also times ``hgrail_torchrl``'s gradient step (``agents/torchrl_sac.py:sac_step``, its
default networks and minibatch) for one seed alone and for a batch of seeds at once: the
time per seed of each, and their ratio, which is what training seeds as a batch buys.
"""

from __future__ import annotations

import os
import time
from typing import Any

from ..harness.progress import Progress
from .bench import reference_rates, relative_rates

#: the Gymnasium id both collectors run
GYM_ID = "hgrail_bench/Buttons-v0"
#: what bench_torchrl times: the reference rates, the native env, the wrapped envs, the
#: batched gradient step
TORCHRL_TIMINGS = 5


def gym_env() -> Any:
    """TorchRL's ``GymEnv`` over :data:`GYM_ID` (module-level, so that ``ParallelEnv``'s
    worker processes can unpickle it; importing this package registers the id)."""
    # torchrl is slow to import (and an optional extra): only on its bench
    from torchrl.envs import GymEnv

    return GymEnv(GYM_ID)


def collected_steps_per_s(env: Any, frames_per_batch: int, batches: int) -> tuple[float, float]:
    """Frames that ``Collector(env, None)`` (TorchRL's random policy) yields per second of
    wall time, and per second of this process's CPU time (which a loaded machine slows less;
    a parallel env's workers are not in it), over ``batches`` batches after an untimed one."""
    # torchrl is slow to import (and an optional extra): only on its bench
    from torchrl.collectors import Collector

    collector = Collector(
        env, None, frames_per_batch=frames_per_batch, total_frames=frames_per_batch * (batches + 1)
    )
    frames, start, start_cpu = 0, 0.0, 0.0
    for index, batch in enumerate(collector):
        if index == 0:
            start, start_cpu = time.perf_counter(), time.process_time()
            continue
        frames += batch.numel()
    elapsed, cpu = time.perf_counter() - start, time.process_time() - start_cpu
    collector.shutdown()  # closes the env (and a parallel env's workers)
    return frames / elapsed, frames / cpu


def gradient_step_ms(seeds: int, steps: int = 40) -> dict[str, float]:
    """``hgrail_torchrl``'s SAC gradient step for ``seeds`` seeds as one batch: ms per call
    and per seed, over ``steps`` calls after 5 untimed ones (random minibatches of its
    default shapes: 6 buttons, ``batch_size`` 128, ``net_arch`` [64, 64])."""
    # torch and torchrl are slow to import (an optional extra): only on its bench
    import torch

    from ..agents.torchrl_sac import SACNetworks, TorchRLSACParams, UpdateRequest, sac_step

    params = TorchRLSACParams()
    g = torch.Generator().manual_seed(seeds)
    rows, obs = params.batch_size, 5 * 6
    requests = []
    for _ in range(seeds):
        reward = (torch.rand(rows, generator=g) < 0.1).float()
        batch = {
            "observation": torch.randn(rows, obs, generator=g),
            "action": torch.rand(rows, 3, generator=g) * 2 - 1,
            "reward": reward,
            "next_observation": torch.randn(rows, obs, generator=g),
            "done": reward.clone(),
        }
        networks = SACNetworks(obs, params.net_arch, g)
        noise = torch.randn(2, rows, 3, generator=g)
        requests.append(UpdateRequest(networks, batch, noise, params))
    for _ in range(5):
        sac_step(requests)
    start = time.perf_counter()
    for _ in range(steps):
        sac_step(requests)
    per_call = (time.perf_counter() - start) / steps * 1e3
    return {
        "seeds": seeds,
        "ms_per_call": round(per_call, 3),
        "ms_per_seed": round(per_call / seeds, 3),
    }


def bench_torchrl(
    batch: int = 4096,
    native_steps: int = 50,
    native_batches: int = 10,
    workers: int = 2,
    wrapped_frames: int = 1_000,
    wrapped_batches: int = 2,
    batched_seeds: int = 10,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """The native and wrapped collectors' rates and their ratio.

    :param batch: B of the native env.
    :param native_steps: steps of the B worlds per collected batch.
    :param native_batches: timed batches of the native collector.
    :param workers: worker processes of the wrapped ``ParallelEnv``.
    :param wrapped_frames: frames per batch of the wrapped collectors.
    :param wrapped_batches: their timed batches.
    :param batched_seeds: the batch of seeds whose gradient step is timed beside one seed's.
    """
    # torch and torchrl are slow to import (an optional extra): only on its bench
    import torch
    from torchrl.envs import ParallelEnv, SerialEnv

    from ..envs.torchrl_env import ButtonWorldEnv

    torch.set_num_threads(1)
    progress = progress or Progress("bench --torchrl", TORCHRL_TIMINGS, "timings", show=False)
    reference = reference_rates()
    progress.advance("reference rates")
    native_env = ButtonWorldEnv(batch, seed=0)
    native, native_cpu = collected_steps_per_s(native_env, batch * native_steps, native_batches)
    progress.advance("native env")
    wrapped, _ = collected_steps_per_s(
        ParallelEnv(workers, gym_env), wrapped_frames, wrapped_batches
    )
    progress.advance("GymEnv + ParallelEnv")
    serial, serial_cpu = collected_steps_per_s(
        SerialEnv(workers, gym_env), wrapped_frames, wrapped_batches
    )
    progress.advance("GymEnv + SerialEnv")
    alone, together = gradient_step_ms(1), gradient_step_ms(batched_seeds)
    progress.advance("gradient steps, alone and batched")
    return {
        "task": GYM_ID,
        "collector": "torchrl.collectors.Collector (SyncDataCollector), random policy",
        "native": {
            "env": "hgrail_bench.envs.torchrl_env.ButtonWorldEnv",
            "batch": batch,
            "frames_per_batch": batch * native_steps,
            "collected_steps_per_s": round(native),
            "collected_steps_per_cpu_s": round(native_cpu),
        },
        "wrapped": {
            "env": f"ParallelEnv({workers}, GymEnv({GYM_ID!r}))",
            "workers": workers,
            "frames_per_batch": wrapped_frames,
            "collected_steps_per_s": round(wrapped),
        },
        "wrapped_serial": {
            "env": f"SerialEnv({workers}, GymEnv({GYM_ID!r}))",
            "frames_per_batch": wrapped_frames,
            "collected_steps_per_s": round(serial),
            "collected_steps_per_cpu_s": round(serial_cpu),
        },
        "ratio": round(native / wrapped, 1),
        "ratio_serial": round(native / serial, 1),
        "gradient_step": {
            "system": "hgrail_torchrl",
            "alone": alone,
            "batched": together,
            "ratio_per_seed": round(alone["ms_per_seed"] / together["ms_per_seed"], 2),
            "mkl_cbwr": os.environ.get("MKL_CBWR"),
        },
        "target": {"native_collected_steps_per_s": 1_000_000},
        "versions": {"torch": torch.__version__, "torchrl": _version("torchrl")},
        "reference": reference,
        "relative": relative_rates(
            {"native": native, "wrapped": wrapped, "wrapped_serial": serial}, reference
        ),
    }


def _version(distribution: str) -> str:
    # only the bench's JSON names the versions
    from importlib import metadata

    return metadata.version(distribution)
