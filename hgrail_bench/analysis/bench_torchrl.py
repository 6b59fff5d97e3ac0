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
"""

from __future__ import annotations

import time
from typing import Any

from ..harness.progress import Progress
from .bench import reference_rates, relative_rates

#: the Gymnasium id both collectors run
GYM_ID = "hgrail_bench/Buttons-v0"
#: what bench_torchrl times: the reference rates, the native env, the wrapped env
TORCHRL_TIMINGS = 4


def gym_env() -> Any:
    """TorchRL's ``GymEnv`` over :data:`GYM_ID` (module-level, so that ``ParallelEnv``'s
    worker processes can unpickle it; importing this package registers the id)."""
    from torchrl.envs import GymEnv

    return GymEnv(GYM_ID)


def collected_steps_per_s(env: Any, frames_per_batch: int, batches: int) -> tuple[float, float]:
    """Frames that ``Collector(env, None)`` (TorchRL's random policy) yields per second of
    wall time, and per second of this process's CPU time (which a loaded machine slows less;
    a parallel env's workers are not in it), over ``batches`` batches after an untimed one."""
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


def bench_torchrl(
    batch: int = 4096,
    native_steps: int = 50,
    native_batches: int = 10,
    workers: int = 2,
    wrapped_frames: int = 1_000,
    wrapped_batches: int = 2,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """The native and wrapped collectors' rates and their ratio.

    :param batch: B of the native env.
    :param native_steps: steps of the B worlds per collected batch.
    :param native_batches: timed batches of the native collector.
    :param workers: worker processes of the wrapped ``ParallelEnv``.
    :param wrapped_frames: frames per batch of the wrapped collectors.
    :param wrapped_batches: their timed batches.
    """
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
        "target": {"native_collected_steps_per_s": 1_000_000},
        "versions": {"torch": torch.__version__, "torchrl": _version("torchrl")},
        "reference": reference,
        "relative": relative_rates(
            {"native": native, "wrapped": wrapped, "wrapped_serial": serial}, reference
        ),
    }


def _version(distribution: str) -> str:
    from importlib import metadata

    return metadata.version(distribution)
