"""Speed of SB3 inside the protocol, beside SB3's own ``learn()`` loop.

Both train the same SAC (same hyperparameters, one torch thread) on the same task: goals
drawn uniformly, episode = trial (terminated on success, truncated after T steps), the world
reset every K trials. Ours is ``flat_sac`` driven step by step by the protocol
(:class:`~hgrail_bench.harness.protocol.UnitRun`); SB3's is ``SAC.learn`` on a Gymnasium env with
``flat_sac``'s observation. HER is off in both (SB3's HER needs dict observations). The
systems with SB3 skills are timed through the protocol too (evaluations included), for the
wall-time estimate of a 20-seed experiment 1.
"""

from __future__ import annotations

import time
from typing import Any, ClassVar, SupportsFloat

import gymnasium as gym
import numpy as np
import torch

from ..agents.sb3 import FlatSAC
from ..envs.kinematic import KinematicWorld
from ..envs.world import Perception
from ..harness.config import parse_config
from ..harness.progress import Progress
from ..harness.protocol import UnitRun, build_agent
from .bench import reference_rates, relative_rates

#: the speed settings of the SB3 skills (``agents/sb3_skills.py``), HER off
BENCH_SAC: dict[str, Any] = {"batch_size": 128, "train_freq": 4, "learning_starts": 1000}
EXP1_WORLD_STEPS = 20 * 500 * 8 * 70  # 20 seeds x 500 epochs x K trials x T steps: the bound


class TrialGoalEnv(gym.Env[np.ndarray, np.ndarray]):
    """One protocol trial per episode, for SB3's ``learn()``: a uniform goal, reward 1 and
    termination when it is achieved (``TimeLimit`` truncates after T steps); the world is
    reset every ``trials_per_epoch`` episodes (and by a seeded reset), as the protocol resets
    it every epoch.

    :param agent: the ``flat_sac`` agent whose observation (and task) this env uses.
    :param trials_per_epoch: K.
    """

    # gymnasium declares metadata an instance attribute; ruff (RUF012) wants it a ClassVar.
    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}  # type: ignore[misc]

    def __init__(self, agent: FlatSAC, world: KinematicWorld, trials_per_epoch: int) -> None:
        self.agent = agent
        self.world = world
        self.trials_per_epoch = trials_per_epoch
        size = agent.observation_size
        # Finite and honest: distances and offsets are at most the task's max_distance (the
        # workspace diagonal plus a margin), in length_scale units; lit and one-hot are 0/1.
        bound = max(1.0, world.task.max_distance / agent.params.length_scale)
        self.observation_space = gym.spaces.Box(-bound, bound, (size,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.episodes = 0
        self.goal = 0
        self._perception: Perception | None = None

    def _obs(self) -> np.ndarray:
        assert self._perception is not None
        return self.agent.observation(self._perception, np.array([self.goal]))[0]

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:
            self.episodes = 0  # a seeded reset starts an epoch
        if self.episodes % self.trials_per_epoch == 0:
            self._perception = self.world.reset()
        self.episodes += 1
        self.goal = int(self.np_random.integers(self.world.task.n))
        return self._obs(), {}

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        self._perception, activated = self.world.step(np.asarray(action)[None])
        achieved = bool(activated[0, self.goal])
        return self._obs(), float(achieved), achieved, False, {}


def _protocol_config(system: str, params: dict[str, Any], epochs: int) -> Any:
    return parse_config(
        {"seeds": 1, "protocol": {"epochs": epochs, "eval_every": 10}, "systems": {system: params}}
    )


def protocol_rate(system: str, params: dict[str, Any], epochs: int, evaluate: bool) -> dict:
    """Training world steps per second of ``system`` run by the protocol for ``epochs``
    epochs (with its evaluations every 10 epochs when ``evaluate``)."""
    run = UnitRun(_protocol_config(system, params, epochs), system, 0)
    start = time.perf_counter()
    if evaluate:
        run.run()
    else:
        for epoch in range(epochs):
            run.train_epoch(epoch)
    elapsed = time.perf_counter() - start
    steps = run.world.steps_taken
    return {
        "world_steps": steps,
        "seconds": round(elapsed, 2),
        "steps_per_s": round(steps / elapsed),
    }


def sb3_learn_rate(params: dict[str, Any], steps: int) -> dict:
    """World steps per second of SB3's own ``SAC.learn`` for ``steps`` steps, with the SAC
    that ``flat_sac`` builds from ``params``."""
    config = _protocol_config("flat_sac", params, 1)
    agent = build_agent(config, "flat_sac", 0)
    assert isinstance(agent, FlatSAC)
    world = KinematicWorld(config.task(), 1)
    env = gym.wrappers.TimeLimit(
        TrialGoalEnv(agent, world, config.protocol.trials_per_epoch),
        config.protocol.trial_steps,
    )
    model = agent._build(env, 0)  # the very SAC flat_sac drives, on the trial env
    start = time.perf_counter()
    model.learn(total_timesteps=steps)
    elapsed = time.perf_counter() - start
    return {
        "world_steps": steps,
        "seconds": round(elapsed, 2),
        "steps_per_s": round(steps / elapsed),
    }


def bench_sb3(
    epochs: int = 20,
    systems: tuple[str, ...] = ("hgrail_sac", "hier_sb3"),
    progress: Progress | None = None,
) -> dict:
    """Ours (``flat_sac`` in the protocol) beside SB3's ``learn()`` on the same SAC, their
    ratio, and the protocol's speed for the SB3-skill systems with the 20-seed exp1 wall time
    it implies on 2 workers (an upper bound: every trial timing out).

    :param epochs: protocol epochs timed (8 x 70 world steps at most each).
    :param systems: SB3-skill systems timed through the whole protocol.
    :param progress: told as each timing ends (``2 + len(systems)`` of them).
    """
    progress = progress or Progress("bench", 2 + len(systems), "timings", show=False)
    torch.set_num_threads(1)
    ours = protocol_rate("flat_sac", BENCH_SAC, epochs, evaluate=False)
    progress.advance("flat_sac in the protocol")
    theirs = sb3_learn_rate(BENCH_SAC, ours["world_steps"])
    progress.advance("SB3 SAC.learn()")
    result: dict[str, Any] = {
        "settings": {"sac": {**BENCH_SAC, "her": False, "net_arch": [64, 64]}, "epochs": epochs},
        "protocol_flat_sac": ours,
        "sb3_learn": theirs,
        "ratio": round(ours["steps_per_s"] / theirs["steps_per_s"], 2),
        "systems": {},
    }
    for system in systems:
        timed = protocol_rate(system, {}, epochs, evaluate=True)
        hours = EXP1_WORLD_STEPS / (2 * timed["steps_per_s"]) / 3600
        progress.advance(system)
        result["systems"][system] = {
            **timed,
            "exp1_20_seeds_2_workers_hours_at_most": round(hours, 2),
        }
    result["reference"] = reference = reference_rates()  # so that runs on other days compare
    rates = {"protocol_flat_sac": ours["steps_per_s"], "sb3_learn": theirs["steps_per_s"]}
    rates |= {name: timed["steps_per_s"] for name, timed in result["systems"].items()}
    result["relative"] = relative_rates(rates, reference)
    return result
