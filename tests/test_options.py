"""The options wrapper: one step runs one trial of the chosen goal's skill."""

from __future__ import annotations

import gymnasium as gym
from gymnasium.utils.env_checker import check_env

import hgrail_bench  # noqa: F401  (registers the environments)


def test_check_env_passes() -> None:
    check_env(gym.make("hgrail_bench/ButtonOptions-v0").unwrapped, skip_render_check=True)


def test_options_chain_preconditions_with_scripted_skills() -> None:
    env = gym.make("hgrail_bench/ButtonOptions-v0", goal="cyan")
    env.reset(seed=0)
    _, reward, terminated, _, info = env.step(3)  # cyan first: its preconditions are off
    assert not info["achieved"] and info["steps"] == 70 and reward == 0.0
    for option in (0, 1, 2):  # red, green, blue
        _, reward, terminated, _, info = env.step(option)
        assert info["achieved"] and not terminated
    _, reward, terminated, _, info = env.step(3)
    assert terminated and reward == 1.0 and info["lit"][:4].all()


def test_an_epoch_is_eight_options() -> None:
    env = gym.make("hgrail_bench/ButtonOptions-v0")
    env.reset(seed=0)
    truncated = False
    for i in range(8):
        _, _, terminated, truncated, _ = env.step(3)
        assert not terminated and (truncated == (i == 7))
