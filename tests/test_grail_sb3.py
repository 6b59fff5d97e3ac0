"""SB3 skills in the GRAIL systems and the all-SB3 hierarchy: settings, contexts, tiny runs,
determinism, exact resume, the SMDP transitions of the high level, learning a chain."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hgrail_bench.agents.grail_sb3 import BanditMDBSB3, HGrailSB3, SB3SkillSystem
from hgrail_bench.agents.hier_sb3 import HierSB3, SMDPReplayBuffer
from hgrail_bench.agents.sb3 import FlatPPO, FlatSAC
from hgrail_bench.agents.sb3_skills import SkillSAC
from hgrail_bench.envs.gym_env import make_world
from hgrail_bench.harness.config import ConfigError, RunConfig, parse_config
from hgrail_bench.harness.protocol import UnitRun, build_agent

TINY_SKILLS: dict[str, Any] = {
    "learning_starts": 30,
    "buffer_size": 500,
    "batch_size": 16,
    "train_freq": 4,
    "net_arch": [16],
    "wait_for_reward": False,  # so that the models update in tiny runs
}
#: every new system at a tiny budget, PPO skills included
TINY_PARAMS: dict[str, dict[str, Any]] = {
    "hgrail_sac": {"skills": TINY_SKILLS},
    "mgrail_sac": {"skills": TINY_SKILLS},
    "mgrail_chain_sac": {"skills": TINY_SKILLS},
    "bandit_mdb_sac": {"skills": TINY_SKILLS},
    "hgrail_ppo": {
        "type": "hgrail_sac",
        "skills": {"kind": "ppo", "n_steps": 40, "batch_size": 20, "n_epochs": 2},
    },
    "hier_sb3": {"skills": TINY_SKILLS, "high_level": {"learning_starts": 4, "batch_size": 4}},
}
SYSTEMS = list(TINY_PARAMS)
TWO_BUTTON_CHAIN: dict[str, Any] = {
    "buttons": {"red": (0.00, -0.05, 0.83), "green": (0.15, -0.20, 0.83)},
    "schedule": [{"from_epoch": 0, "graph": {"red": [], "green": ["red"]}}],
}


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


def test_skills_setting_picks_the_algorithm_and_the_context() -> None:
    config = parse_config(
        {"systems": {"hgrail_sac": {}, "bandit_mdb_sac": {}, "h": {"type": "hgrail_sac"}}}
    )
    hgrail = build_agent(config, "hgrail_sac", 0)
    bandit = build_agent(config, "bandit_mdb_sac", 0)
    assert isinstance(hgrail, HGrailSB3) and isinstance(bandit, BanditMDBSB3)
    assert isinstance(hgrail.skills.driver, FlatSAC) and hgrail.skills.driver.params.her
    # context-free: distances, offsets, one-hot goal; contextual: the lit vector too
    assert hgrail.skills.driver.model.observation_space.shape == (5 * 6,)
    assert bandit.skills.driver.model.observation_space.shape == (6 * 6,)
    assert hgrail.perception == "vector" and not hasattr(hgrail, "world_model")
    ppo = parse_config(
        {"systems": {"hgrail_sac": {"skills": {"kind": "ppo", "n_steps": 8, "batch_size": 8}}}}
    )
    assert isinstance(build_agent(ppo, "hgrail_sac", 0).skills.driver, FlatPPO)
    for bad, field in (
        ({"skills": {"kind": "td3"}}, "skills"),
        ({"skills": {"n_step": 3}}, "n_step"),
        ({"world_model": {}}, "world_model"),
    ):
        with pytest.raises(ConfigError, match=field):
            parse_config({"systems": {"hgrail_sac": bad}})


def test_the_utility_systems_keep_their_parameters() -> None:
    """The SB3-skill systems are their own classes: the utility systems' resolved params (and
    so every recorded config hash) do not change."""
    config = parse_config({"systems": {"hgrail": {}, "mgrail": {}, "bandit_mdb": {}}})
    for name in ("hgrail", "mgrail", "bandit_mdb"):
        resolved = config.resolved()["systems"][name]
        assert "kind" not in resolved["skills"] and "world_model" in resolved


@pytest.mark.parametrize("system", SYSTEMS)
def test_tiny_run_trains_and_logs(system: str) -> None:
    records = UnitRun(tiny(system), system, 0).run()
    assert [e["epoch"] for e in records["evals"]] == [0, 2, 4]
    scalars = records["evals"][-1]["scalars"]
    prefix = "skills/" if system == "hier_sb3" else ""
    assert scalars[prefix + "sb3/n_updates"] > 0
    assert scalars[prefix + "sb3/timesteps"] == sum(map(sum, records["train"]["steps"]))


@pytest.mark.parametrize("system", SYSTEMS)
def test_same_seed_same_records_and_exact_resume(system: str, tmp_path: Path) -> None:
    config = tiny(system, 6, checkpoint_every=3)
    straight = UnitRun(config, system, 0).run()
    assert UnitRun(config, system, 0).run() == straight
    assert UnitRun(config, system, 1).run() != straight
    checkpoint = tmp_path / "unit.npz"
    UnitRun(config, system, 0, checkpoint).run()  # leaves the epoch-3 checkpoint behind
    resumed = UnitRun(config, system, 0, checkpoint)
    assert resumed.records["epochs_done"] == 3
    assert resumed.run() == straight


def test_a_skill_explores_at_random_until_rewarded() -> None:
    """SAC trained on no reward drifts to a policy that never presses the button, so a goal
    never rewarded explores with uniform actions, and updates wait for the first reward."""
    config = parse_config(
        {"systems": {"hgrail_sac": {"skills": {**TINY_SKILLS, "wait_for_reward": True}}}}
    )
    agent = build_agent(config, "hgrail_sac", 0)
    assert isinstance(agent, SB3SkillSystem) and isinstance(agent.skills.driver, SkillSAC)
    driver = agent.skills.driver
    base, action = np.zeros(24), np.zeros(3)
    for _ in range(40):
        driver._add(base, base, 0, action, False)
        driver.steps += 1
    assert driver.steps > driver.params.learning_starts and not driver._update_due()
    driver._add(base, base, 1, action, True)  # green rewarded (a relabelled step, say)
    assert driver.rewarded.tolist() == [False, True, False, False, False, False]
    assert driver._update_due()
    perception = make_world(config.task(), "kinematic", 1).reset()

    def acts(goal: int) -> np.ndarray:
        return driver.act(np.array([goal]), perception, True, np.random.default_rng(3))

    uniform = np.random.default_rng(3).uniform(-1.0, 1.0, size=(1, 3))
    assert np.array_equal(acts(0), uniform)  # red: never rewarded, uniform
    assert not np.array_equal(acts(1), uniform)  # green: the policy's sample


def test_state_round_trips_into_a_fresh_agent() -> None:
    run = UnitRun(tiny("hgrail_sac"), "hgrail_sac", 0)
    run.train_epoch(0)
    run.train_epoch(1)
    agent = run.agent
    assert isinstance(agent, SB3SkillSystem)
    other = build_agent(tiny("hgrail_sac"), "hgrail_sac", 1)
    other.load_state_dict(agent.state_dict())
    assert isinstance(other, SB3SkillSystem)
    assert np.array_equal(other.subgoals.q, agent.subgoals.q)  # type: ignore[attr-defined]
    obs = np.random.default_rng(0).normal(size=(3, 30))
    rng = np.random.default_rng(0)
    mine, theirs = agent.skills.driver, other.skills.driver
    assert isinstance(mine, FlatSAC) and isinstance(theirs, FlatSAC)
    assert np.array_equal(mine.actor(obs, True, rng), theirs.actor(obs, True, rng))
    assert mine.model.replay_buffer.pos == theirs.model.replay_buffer.pos > 0  # type: ignore[union-attr]


def test_high_level_stores_smdp_transitions() -> None:
    """One transition per trial: reward and done when the target was achieved, discount
    gamma^k over the trial's k steps; a new target after success."""
    run = UnitRun(tiny("hier_sb3"), "hier_sb3", 0)
    run.train_epoch(0)
    agent = run.agent
    assert isinstance(agent, HierSB3)
    buffer = agent.model.replay_buffer
    assert isinstance(buffer, SMDPReplayBuffer) and buffer.pos == 3
    train = run.records["train"]
    gamma = agent.params.high_level.gamma
    steps = np.array(train["steps"][0])
    assert np.allclose(buffer.discounts[:3, 0], gamma**steps)
    targets = np.array(train["target"][0])
    # the target's one-hot is the second half of the observation
    assert (buffer.observations[:3, 0, 6:].argmax(axis=1) == targets).all()
    assert (buffer.actions[:3, 0, 0] == np.array(train["goal"][0])).all()
    assert (buffer.rewards[:3, 0] == buffer.dones[:3, 0]).all()
    assert agent.target is None  # the epoch's end truncates the chain


def _chain_config(system: str, epochs: int, params: dict[str, Any]) -> RunConfig:
    return parse_config(
        {
            "seeds": 1,
            "world": TWO_BUTTON_CHAIN,
            "protocol": {"epochs": epochs, "eval_every": 10},
            "systems": {system: params, "random": {}},
        }
    )


@pytest.mark.slow
@pytest.mark.parametrize(
    ("system", "params", "epochs", "skill"),
    [
        ("hgrail_sac", {}, 100, 1.0),  # 97 s on the loaded 2-core machine
        # 178 s; green's skill is learnt from red's cap, where a chain leaves the wrist, not
        # from home (the skill-competence start): on demand both light, green alone does not
        ("hier_sb3", {"high_level": {"learning_starts": 50, "exploration_steps": 800}}, 200, 0.5),
    ],
)
def test_learns_a_two_button_chain(
    system: str, params: dict[str, Any], epochs: int, skill: float
) -> None:
    """red, then green (green needs red): from chance to lighting both on demand."""
    config = _chain_config(system, epochs, params)
    learnt = UnitRun(config, system, 0).run()
    floor = UnitRun(config, "random", 0).run()
    assert learnt["evals"][-1]["task_competence"] == 1.0
    assert learnt["evals"][-1]["skill_competence"] == skill
    assert np.mean(floor["train"]["success"][-10:]) < np.mean(learnt["train"]["success"][-10:])


def test_the_number_of_workers_does_not_change_the_records(tmp_path: Path) -> None:
    """Units of different SB3 systems share a worker process one after another with one
    worker, not with two: no global generator or torch state may leak between them."""
    from hgrail_bench.harness.run_dir import RunDir
    from hgrail_bench.harness.runner import run

    systems = ["hgrail_sac", "hier_sb3", "flat_sac"]
    data = tiny("hgrail_sac").resolved()
    data["seeds"] = 2
    data["systems"] = {name: {"type": name, **TINY_PARAMS.get(name, {})} for name in systems}
    flat = {k: v for k, v in TINY_SKILLS.items() if k != "wait_for_reward"}
    data["systems"]["flat_sac"] = {"type": "flat_sac", **flat}
    config = parse_config(data)
    records = {}
    for workers in (1, 2):
        out = tmp_path / f"workers_{workers}"
        run(config, out, workers=workers, show_progress=False)
        records[workers] = RunDir(out).load_records(config)
    assert records[1] == records[2]
    assert records[1]["hgrail_sac"][0] != records[1]["hgrail_sac"][1]
