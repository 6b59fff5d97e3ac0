"""The options wrapper: one step runs one trial of the chosen goal's skill; SMDP facts in
``info``, reward accumulation, action masks, learnt skills, and SB3 learning on it."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from stable_baselines3 import DQN, SAC

import hgrail_bench  # noqa: F401  (registers the environments)
from hgrail_bench.harness.config import parse_config
from hgrail_bench.harness.evaluate import load_final_agent
from hgrail_bench.harness.protocol import build_agent
from hgrail_bench.harness.runner import run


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


CHAIN = {"red": [], "green": ["red"]}


def _two_button_chain(**kwargs: object) -> gym.Env:
    """red, then green (green needs red); the episode's goal is green."""
    task = parse_config(
        {
            "world": {
                "buttons": {"red": (0.00, -0.05, 0.83), "green": (0.15, -0.20, 0.83)},
                "schedule": [{"from_epoch": 0, "graph": CHAIN}],
            },
            "systems": {"random": {}},
        }
    ).task()
    return gym.make(
        "hgrail_bench/ButtonOptions-v0",
        task=task,
        graph=CHAIN,
        goal="green",
        **kwargs,
    )


def test_info_reports_the_smdp_step_and_rewards_accumulate_as_configured() -> None:
    env = _two_button_chain(reward="discounted", gamma=0.9)
    env.reset(seed=0)
    _, reward, terminated, _, info = env.step(1)  # green first: times out
    assert (info["option"], info["k"], info["ended_early"], info["achieved"]) == (
        1,
        70,
        False,
        False,
    )
    assert reward == 0.0 and info["discount"] == pytest.approx(0.9**70)
    _, reward, _, _, info = env.step(0)
    assert info["ended_early"] and info["achieved"] and reward == 0.0
    _, reward, terminated, _, info = env.step(1)
    k = info["k"]
    assert terminated and info["rewards"].tolist() == [0.0] * (k - 1) + [1.0]
    assert reward == pytest.approx(0.9 ** (k - 1))
    summed = _two_button_chain()
    summed.reset(seed=0)
    summed.step(0)
    assert summed.step(1)[1] == 1.0


def test_action_masks_offer_every_option_or_the_unlit_ones() -> None:
    env = _two_button_chain()
    env.reset(seed=0)
    assert env.unwrapped.action_masks().tolist() == [True, True]
    unlit = _two_button_chain(mask="unlit")
    unlit.reset(seed=0)
    unlit.step(0)
    assert unlit.unwrapped.action_masks().tolist() == [False, True]
    with pytest.raises(ValueError, match="reward must be"):
        gym.make("hgrail_bench/ButtonOptions-v0", reward="mean")


def _greedy_chain(model: object, env: gym.Env) -> list[int]:
    obs, _ = env.reset(seed=1)
    chosen: list[int] = []
    for _ in range(2):
        kwargs = {"action_masks": env.unwrapped.action_masks()} if "Maskable" in str(model) else {}
        action, _ = model.predict(obs, deterministic=True, **kwargs)  # type: ignore[attr-defined]
        chosen.append(int(action))
        obs, _, terminated, _, _ = env.step(action)
        if terminated:
            break
    return chosen


def test_dqn_learns_the_chain_through_gymnasium_make() -> None:
    torch.set_num_threads(1)
    env = _two_button_chain()
    model = DQN(
        "MlpPolicy",
        env,
        learning_starts=100,
        exploration_fraction=0.5,
        seed=0,
        policy_kwargs={"net_arch": [32]},
        target_update_interval=50,
    )
    model.learn(1500)
    assert _greedy_chain(model, _two_button_chain()) == [0, 1]


def test_maskable_ppo_learns_the_chain_through_gymnasium_make() -> None:
    torch.set_num_threads(1)
    maskable = pytest.importorskip("sb3_contrib")
    env = _two_button_chain(mask="unlit")
    model = maskable.MaskablePPO(
        "MlpPolicy", env, n_steps=64, batch_size=32, seed=0, policy_kwargs={"net_arch": [32]}
    )
    model.learn(1024)
    assert _greedy_chain(model, _two_button_chain(mask="unlit")) == [0, 1]


def test_learnt_skills_run_as_options(tmp_path: Path) -> None:
    """A trained run's agent and an SB3 model serve as the options' skills."""
    from hgrail_bench.agents.option_skills import sb3_skill

    config = parse_config(
        {
            "seeds": 1,
            "protocol": {"epochs": 2, "trials_per_epoch": 2, "trial_steps": 5, "eval_every": 2},
            "systems": {"hgrail": {}},
        }
    )
    run(config, tmp_path / "run", workers=1, show_progress=False)
    agent = load_final_agent(tmp_path / "run", "hgrail")
    env = gym.make("hgrail_bench/ButtonOptions-v0", skills=agent, trial_steps=5)
    env.reset(seed=0)
    assert env.step(0)[4]["k"] <= 5
    sac = SAC("MlpPolicy", gym.make("hgrail_bench/Buttons-v0"), seed=0)  # (d, s): 12
    with pytest.raises(ValueError, match="observes 12 numbers"):
        sb3_skill(sac, 6)
    flat = build_agent(parse_config({"systems": {"flat_sac": {}}}), "flat_sac", 0)
    env = gym.make("hgrail_bench/ButtonOptions-v0", skills=flat.model, trial_steps=5)
    env.reset(seed=0)
    assert env.step(2)[4]["k"] <= 5
