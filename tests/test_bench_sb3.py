"""The SB3 speed bench: its env for SB3's learn() is the protocol's trial, and the command
prints both rates and their ratio (the numbers themselves are not asserted)."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from hgrail_bench.agents.base import reach
from hgrail_bench.agents.sb3 import FlatSAC
from hgrail_bench.analysis.bench_sb3 import TrialGoalEnv
from hgrail_bench.cli.main import main
from hgrail_bench.envs.kinematic import KinematicWorld
from hgrail_bench.harness.config import parse_config
from hgrail_bench.harness.protocol import build_agent


def _env(trials_per_epoch: int = 2) -> TrialGoalEnv:
    config = parse_config({"systems": {"flat_sac": {}}})
    agent = build_agent(config, "flat_sac", 0)
    assert isinstance(agent, FlatSAC)
    return TrialGoalEnv(agent, KinematicWorld(config.task(), 1), trials_per_epoch)


def test_trial_env_passes_check_env_and_is_a_trial() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "Box observation space minimum value is -infinity"
        check_env(_env(), skip_render_check=True)
    env = _env()
    obs, _ = env.reset(seed=0)
    assert obs.shape == (36,) and obs[30 + env.goal] == 1.0  # the goal's one-hot
    world = env.world
    terminated = False
    while not terminated:  # the scripted reach achieves the goal (red and yellow need none)
        if env.goal not in (0, 4):
            env.reset()
            continue
        action = reach(world.perceive().offsets[:, env.goal], world.task.step_size)[0]
        _, reward, terminated, truncated, _ = env.step(action)
        assert not truncated
    assert reward == 1.0
    lit = world.lit.copy()
    env.reset()
    assert np.array_equal(world.lit, lit) != (env.episodes % 2 == 1)  # reset every K trials


@pytest.mark.slow
def test_bench_prints_both_rates_and_their_ratio(capsys: pytest.CaptureFixture[str]) -> None:
    main(["bench", "--sb3", "--epochs", "2", "--json"])
    result = json.loads(capsys.readouterr().out)
    ours, theirs = result["protocol_flat_sac"], result["sb3_learn"]
    assert ours["world_steps"] == theirs["world_steps"] > 0
    assert result["ratio"] == round(ours["steps_per_s"] / theirs["steps_per_s"], 2)
    assert set(result["systems"]) == {"hgrail_sac", "hier_sb3"}
