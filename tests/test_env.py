"""The Gymnasium environment: registration, the env checker, observation modes, seeding."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import hgrail_bench  # noqa: F401  (registers the environments)


@pytest.mark.parametrize("obs_mode", ["paper", "vector"])
@pytest.mark.parametrize("goal", [None, "green"])
def test_check_env_passes(obs_mode: str, goal: str | None) -> None:
    env = gym.make("hgrail_bench/Buttons-v0", obs_mode=obs_mode, goal=goal)
    check_env(env.unwrapped, skip_render_check=False)


def test_observation_layout_and_info() -> None:
    env = gym.make("hgrail_bench/Buttons-v0", obs_mode="vector")
    obs, info = env.reset(seed=3)
    assert obs.dtype == np.float32 and obs.shape == (30,)
    assert info["lit"].shape == (6,) and not info["lit"].any()
    task = env.unwrapped.task
    assert np.allclose(obs[:6], np.linalg.norm(task.positions - task.home, axis=1), atol=1e-6)
    assert np.allclose(obs[12:].reshape(6, 3), task.positions - task.home, atol=1e-6)
    assert env.spec is not None and env.spec.max_episode_steps == 560


def test_goal_episode_terminates_with_reward_when_goal_lights() -> None:
    env = gym.make("hgrail_bench/Buttons-v0", goal="red", obs_mode="vector")
    obs, _ = env.reset(seed=0)
    for _ in range(20):
        offset = obs[12:15]
        obs, reward, terminated, _truncated, info = env.step(np.clip(offset / 0.05, -1, 1))
        if terminated:
            break
    assert terminated and reward == 1.0 and info["newly_lit"][0]


def test_reset_options_set_lit_state_and_schedule() -> None:
    env = gym.make(
        "hgrail_bench/Buttons-v0", schedule=[(0, "G1"), (2, "G2")], obs_mode="paper"
    ).unwrapped
    _, info = env.reset(options={"lit": ["red", "green"]})
    assert info["lit"].tolist() == [True, True, False, False, False, False]
    env.reset(options={"epoch": 2})
    assert env.world.graph.to_mapping()["red"] == ["green"]


def test_unknown_goal_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown goal"):
        gym.make("hgrail_bench/Buttons-v0", goal="purple")
