"""Flat goal-conditioned SB3 baselines: construction, tiny runs, determinism, exact resume, and
the step-by-step driving of SB3 (rollout buffer, truncation bootstrap, replay, HER)."""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from hgrail_bench.agents.base import reach
from hgrail_bench.agents.sb3 import FlatPPO, FlatSAC, PPOParams, SACParams
from hgrail_bench.envs.gym_env import make_world
from hgrail_bench.harness.config import ConfigError, RunConfig, parse_config
from hgrail_bench.harness.protocol import UnitRun, build_agent

#: tiny models, so that every update happens within a few epochs
TINY_PARAMS: dict[str, dict[str, Any]] = {
    "flat_ppo": {"n_steps": 40, "batch_size": 20, "n_epochs": 2, "net_arch": [16]},
    "flat_sac": {
        "learning_starts": 30,
        "buffer_size": 500,
        "batch_size": 16,
        "train_freq": 4,
        "net_arch": [16],
        "her": True,
        "ent_coef": "auto",  # the learnt coefficient and its optimiser are state too
    },
}
SYSTEMS = list(TINY_PARAMS)


def tiny(system: str, epochs: int = 4, **protocol: int) -> RunConfig:
    return parse_config(
        {
            "seeds": 1,
            "protocol": {
                "epochs": epochs,
                "trials_per_epoch": 3,
                "trial_steps": 12,
                "eval_every": 2,
                **protocol,
            },
            "systems": {system: TINY_PARAMS[system]},
        }
    )


def test_systems_build_from_the_config() -> None:
    config = parse_config({"systems": {"flat_ppo": {}, "flat_sac": {"her": True}}})
    ppo = build_agent(config, "flat_ppo", 0)
    sac = build_agent(config, "flat_sac", 0)
    assert isinstance(ppo, FlatPPO) and isinstance(ppo.params, PPOParams)
    assert isinstance(sac, FlatSAC) and isinstance(sac.params, SACParams) and sac.params.her
    for agent in (ppo, sac):
        assert agent.model.observation_space.shape == (6 * 6,)
        assert agent.model.action_space.shape == (3,)
    with pytest.raises(ConfigError, match="n_step"):
        parse_config({"systems": {"flat_ppo": {"n_step": 10}}})


@pytest.mark.parametrize("system", SYSTEMS)
def test_tiny_run_trains_and_logs(system: str) -> None:
    run = UnitRun(tiny(system), system, 0)
    records = run.run()
    assert [e["epoch"] for e in records["evals"]] == [0, 2, 4]
    assert [len(epoch) for epoch in records["train"]["goal"]] == [3] * 4
    scalars = records["evals"][-1]["scalars"]
    assert scalars["sb3/n_updates"] > 0
    assert scalars["sb3/timesteps"] == sum(map(sum, records["train"]["steps"]))


@pytest.mark.parametrize("system", SYSTEMS)
def test_same_seed_same_records_and_global_generators_untouched(system: str) -> None:
    config = tiny(system)
    np.random.seed(7)
    random.seed(7)
    before = np.random.get_state()[1].copy(), random.getstate()
    first = UnitRun(config, system, 0).run()
    assert np.array_equal(np.random.get_state()[1], before[0])
    assert random.getstate() == before[1]
    np.random.seed(99)  # whatever else the process does with numpy's global generator
    assert UnitRun(config, system, 0).run() == first
    assert UnitRun(config, system, 1).run() != first


@pytest.mark.parametrize("system", SYSTEMS)
def test_resumed_run_continues_with_the_same_numbers(system: str, tmp_path: Path) -> None:
    config = tiny(system, 6, checkpoint_every=3)
    straight = UnitRun(config, system, 0).run()
    checkpoint = tmp_path / "unit.npz"
    UnitRun(config, system, 0, checkpoint).run()  # leaves the epoch-3 checkpoint behind
    resumed = UnitRun(config, system, 0, checkpoint)
    assert resumed.records["epochs_done"] == 3
    assert resumed.run() == straight


def test_ppo_fills_its_rollout_buffer_and_trains() -> None:
    run = UnitRun(tiny("flat_ppo"), "flat_ppo", 0)
    agent = run.agent
    assert isinstance(agent, FlatPPO)
    before = [p.detach().clone() for p in agent.model.policy.parameters()]
    run.train_epoch(0)
    run.train_epoch(1)
    steps = sum(map(sum, run.records["train"]["steps"]))
    assert agent.model._n_updates == (steps // 40) * 2 > 0
    assert agent.model.rollout_buffer.pos == steps % 40
    after = list(agent.model.policy.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(before, after, strict=True))


def test_ppo_bootstraps_a_timeout_and_not_a_success() -> None:
    config = tiny("flat_ppo")
    agent = build_agent(config, "flat_ppo", 0)
    assert isinstance(agent, FlatPPO)
    world = make_world(config.task(), "kinematic", 1)
    perception = world.reset()
    red = np.array([0])

    def step(goal: np.ndarray, scripted: bool) -> bool:
        nonlocal perception
        action = agent.act(goal, perception, True, agent.rng)
        if scripted:
            action = reach(perception.offsets[:, goal[0]], world.task.step_size)
        else:
            action = np.zeros((1, 3))  # standing still presses nothing
        nxt, activated = world.step(action)
        agent.observe(int(goal[0]), perception, action[0], nxt, activated[0])
        perception = nxt
        return bool(activated[0, goal[0]])

    for _ in range(3):  # a trial that times out after three steps
        assert not step(red, scripted=False)
    last = agent.observation(perception, red)[0]
    agent.end_trial(0, False, perception.lit[0], perception.lit[0])
    success = False
    while not success:  # a trial that succeeds
        success = step(red, scripted=True)
    agent.end_trial(0, True, perception.lit[0], perception.lit[0])
    buffer = agent.model.rollout_buffer
    t = buffer.pos
    gamma = agent.params.gamma
    assert buffer.rewards[:2, 0].tolist() == [0.0, 0.0]
    assert buffer.rewards[2, 0] == pytest.approx(gamma * agent._value(last))
    assert buffer.rewards[3 : t - 1, 0].tolist() == [0.0] * (t - 4)
    assert buffer.rewards[t - 1, 0] == 1.0  # terminal: no bootstrap
    starts = [1.0, 0.0, 0.0, 1.0] + [0.0] * (t - 4)
    assert buffer.episode_starts[:t, 0].tolist() == starts
    assert agent.episode_start  # the next trial starts a new episode


def test_sac_relabels_other_achieved_goals() -> None:
    config = tiny("flat_sac")
    agent = build_agent(config, "flat_sac", 0)
    assert isinstance(agent, FlatSAC)
    world = make_world(config.task(), "kinematic", 1)
    perception = world.reset()
    steps = 0
    activated = np.zeros(6, dtype=bool)
    while not activated[0]:  # goal blue (2), but the scripted hand presses red (0)
        action = reach(perception.offsets[:, 0], world.task.step_size)
        nxt, lit_now = world.step(action)
        activated = lit_now[0]
        agent.observe(2, perception, action[0], nxt, activated)
        perception = nxt
        steps += 1
    buffer = agent.model.replay_buffer
    assert buffer is not None and buffer.pos == steps and buffer.dones[: buffer.pos].sum() == 0
    agent.end_trial(2, False, perception.lit[0], perception.lit[0])
    assert buffer.pos == 2 * steps  # the same steps again, for goal red
    relabelled = slice(steps, 2 * steps)
    assert (buffer.observations[relabelled, 0, 30] == 1.0).all()  # one-hot of red
    assert buffer.rewards[relabelled, 0].tolist() == [0.0] * (steps - 1) + [1.0]
    assert buffer.dones[2 * steps - 1, 0] == 1.0


@pytest.mark.slow
@pytest.mark.parametrize(
    ("system", "params", "epochs"), [("flat_ppo", {}, 40), ("flat_sac", {"her": True}, 30)]
)
def test_learns_two_independent_buttons(system: str, params: dict[str, Any], epochs: int) -> None:
    """Two buttons, no preconditions: from chance to every skill (docs/sb3.md)."""
    config = parse_config(
        {
            "seeds": 1,
            "world": {
                "buttons": {"red": (0.00, -0.05, 0.83), "yellow": (0.15, -0.20, 0.83)},
                "schedule": [{"from_epoch": 0, "graph": {"red": [], "yellow": []}}],
            },
            "protocol": {"epochs": epochs, "eval_every": 10},
            "systems": {system: params, "random": {}},
        }
    )
    learnt = UnitRun(config, system, 0).run()
    floor = UnitRun(config, "random", 0).run()
    assert learnt["evals"][-1]["skill_competence"] == 1.0
    assert np.mean(learnt["train"]["success"][-10:]) > 0.5
    assert np.mean(floor["train"]["success"][-10:]) < 0.2


def test_sac_with_a_fixed_entropy_coefficient_round_trips() -> None:
    config = parse_config({"systems": {"flat_sac": {"ent_coef": 0.01, "buffer_size": 100}}})
    agent = build_agent(config, "flat_sac", 0)
    other = build_agent(config, "flat_sac", 1)
    assert isinstance(agent, FlatSAC) and agent.model.ent_coef_optimizer is None
    other.load_state_dict(agent.state_dict())
    for a, b in zip(agent.model.policy.parameters(), other.model.policy.parameters(), strict=True):
        assert torch.equal(a, b)
