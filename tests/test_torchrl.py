"""The native TorchRL environments (envs/torchrl_env.py): TorchRL's spec check, the same
world as the Gymnasium envs step for step, partial resets, seeding; TorchRL's own GymEnv over
the registered ids; the collector bench; a TorchRL policy as a system; and every command of
docs/torchrl.md, run with tiny budgets."""

from __future__ import annotations

import functools
import re
import runpy
import shlex
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

pytest.importorskip("torchrl")

import gymnasium as gym
import torch
from torchrl.collectors import Collector
from torchrl.envs import GymEnv
from torchrl.envs.utils import check_env_specs

from hgrail_bench.cli.main import main
from hgrail_bench.envs import ButtonsEnv
from hgrail_bench.envs.options import ButtonOptionsEnv
from hgrail_bench.envs.torchrl_env import ButtonOptionsTorchEnv, ButtonWorldEnv
from hgrail_bench.leaderboard import schema as leaderboard_schema
from hgrail_bench.leaderboard import submissions as leaderboard
from hgrail_bench.leaderboard.agent_checker import CONTRACTS

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "torchrl.md"


@pytest.mark.parametrize(
    "kwargs",
    [{}, {"goal": "random", "obs_mode": "vector"}, {"goal": "red", "max_steps": 2}],
    ids=["no-goal", "goal-conditioned", "fixed-goal"],
)
def test_the_native_world_env_passes_torchrl_spec_check(kwargs: dict[str, Any]) -> None:
    env = ButtonWorldEnv(8, seed=0, **kwargs)
    check_env_specs(env, seed=0)
    data = env.rollout(3, break_when_any_done=False)
    assert data.batch_size == torch.Size([8, 3])
    assert data["next", "observation"].shape[-1] == (30 if kwargs.get("obs_mode") else 12)


@pytest.mark.parametrize(
    "kwargs",
    [{}, {"goal": "cyan", "mask": "unlit", "reward": "discounted"}],
    ids=["sum", "goal-discounted"],
)
def test_the_native_options_env_passes_torchrl_spec_check(kwargs: dict[str, Any]) -> None:
    env = ButtonOptionsTorchEnv(4, seed=0, **kwargs)
    check_env_specs(env, seed=0)


def test_the_native_world_steps_as_the_gymnasium_env_does() -> None:
    """B worlds in one env, each stepped as its own ``ButtonsEnv`` with the same actions:
    the same observations, rewards and terminations."""
    b, steps = 5, 40
    env = ButtonWorldEnv(b, graph="independent", goal="green", obs_mode="vector")
    singles = [ButtonsEnv(graph="independent", goal="green", obs_mode="vector") for _ in range(b)]
    data = env.reset()
    for i, single in enumerate(singles):
        obs, _ = single.reset()
        np.testing.assert_allclose(data["observation"][i].numpy(), obs, rtol=1e-6)
    rng = np.random.default_rng(0)
    done = np.zeros(b, dtype=bool)
    for _ in range(steps):
        action = rng.uniform(-1, 1, (b, 3)).astype(np.float32)
        out = env.step(data.set("action", torch.from_numpy(action)))["next"]
        for i, single in enumerate(singles):
            if done[i]:
                continue
            obs, reward, terminated, _, _ = single.step(action[i])
            np.testing.assert_allclose(out["observation"][i].numpy(), obs, rtol=1e-5, atol=1e-6)
            assert out["reward"][i].item() == reward
            assert out["terminated"][i].item() == terminated
            done[i] |= terminated
        data = out
    assert done.any(), "no world pressed its goal in 40 random steps: the test shows nothing"


def test_a_partial_reset_resets_only_the_worlds_asked() -> None:
    env = ButtonWorldEnv(4, graph="independent", goal="random", seed=3)
    data = env.reset()
    for _ in range(3):
        data = env.step(data.set("action", torch.full((4, 3), -1.0)))["next"]
    moved = data["observation"].clone()
    mask = torch.tensor([True, False, True, False])[:, None]
    # as a collector does: the current data, with the worlds to reset marked
    reset = env.reset(data.clone().set("_reset", mask))
    assert env.world.wrist[1].tolist() != env.task.home.tolist()  # the world itself kept
    fresh = ButtonWorldEnv(1).reset()["observation"][0]
    for i, asked in enumerate(mask[:, 0].tolist()):
        expected = fresh if asked else moved[i]
        torch.testing.assert_close(reset["observation"][i], expected)
        assert reset["step_count"][i].item() == (0 if asked else 3)
    assert not reset["done"].any()


def test_with_trials_per_reset_episodes_between_resets_start_where_the_last_ended() -> None:
    env = ButtonWorldEnv(2, goal="random", max_steps=3, trials_per_reset=2, seed=0)
    collector = Collector(env, None, frames_per_batch=2 * 9, total_frames=2 * 9)
    (batch,) = list(collector)
    fresh = ButtonWorldEnv(1).reset()["observation"][0]
    starts = batch["observation"][:, [0, 3, 6]]  # the first step of each episode
    for world in range(2):
        torch.testing.assert_close(starts[world, 0], fresh)  # reset
        assert not torch.equal(starts[world, 1], fresh)  # the second trial: no reset
        torch.testing.assert_close(starts[world, 2], fresh)  # the third: reset again


def test_seeding_draws_the_same_goals_and_a_collector_resets_done_worlds() -> None:
    def goals(seed: int) -> list[int]:
        env = ButtonWorldEnv(16, goal="random")
        env.set_seed(seed)
        return env.reset()["goal"].argmax(-1).tolist()

    assert goals(1) == goals(1) != goals(2)
    env = ButtonWorldEnv(3, max_steps=4, seed=0)
    collector = Collector(env, None, frames_per_batch=3 * 10, total_frames=3 * 10)
    (batch,) = list(collector)
    counts = batch["step_count"][0, :, 0].tolist()
    assert counts == [0, 1, 2, 3, 0, 1, 2, 3, 0, 1]  # truncated after 4 steps, then reset
    assert batch["next", "truncated"][0, 3].item() and not batch["next", "done"][0, 4].item()


def test_the_env_lives_on_the_device_it_is_given() -> None:
    env = ButtonWorldEnv(2, device="cpu")
    data = env.rollout(2)
    assert env.device == torch.device("cpu") and data.device == torch.device("cpu")


def test_the_native_options_env_runs_trials_as_the_gymnasium_options_env() -> None:
    """Four worlds given four sequences of options: rewards, k and discounts as
    ``ButtonOptionsEnv`` gives them for each, world by world (scripted skills)."""
    b = 4
    env = ButtonOptionsTorchEnv(b, reward="discounted", gamma=0.9, mask="unlit", goal="blue")
    singles = [ButtonOptionsEnv(reward="discounted", gamma=0.9, goal="blue") for _ in range(b)]
    for single in singles:
        single.reset()
    data = env.reset()
    plans = np.array([[0, 1, 2, 3], [2, 0, 1, 2], [4, 5, 0, 3], [1, 1, 0, 1]])
    over = np.zeros(b, dtype=bool)
    for t in range(plans.shape[1]):
        data = env.step(data.set("action", torch.from_numpy(plans[:, t])))["next"]
        for i, single in enumerate(singles):
            if over[i]:
                continue
            _, reward, terminated, _, info = single.step(plans[i, t])
            assert data["reward"][i].item() == pytest.approx(reward)
            assert data["k"][i].item() == info["k"]
            assert data["discount"][i].item() == pytest.approx(info["discount"])
            assert data["achieved"][i].item() == info["achieved"]
            assert data["terminated"][i].item() == terminated
            over[i] |= terminated
    assert over[0] and not over[3]  # world 0 lit red, green, blue: the goal
    lit = data["lit"]
    torch.testing.assert_close(data["action_mask"][3], ~lit[3] | (torch.arange(6) == 2))


@pytest.mark.parametrize("env_id", ["hgrail_bench/Buttons-v0", "hgrail_bench/ButtonOptions-v0"])
def test_torchrl_gym_env_over_the_registered_ids(env_id: str) -> None:
    env = GymEnv(env_id)
    check_env_specs(env, seed=0)
    data = env.rollout(5)
    assert data["next", "observation"].shape[-1] == gym.make(env_id).observation_space.shape[0]


@pytest.mark.slow
def test_the_bench_times_both_collectors_and_their_ratio(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """``hgrail-bench bench --torchrl --json``, with the collectors' budgets cut to a test's."""
    import json

    from hgrail_bench.analysis import bench_torchrl

    tiny = functools.partial(
        bench_torchrl.bench_torchrl,
        native_steps=5,
        native_batches=1,
        wrapped_frames=40,
        wrapped_batches=1,
        batched_seeds=3,
    )
    monkeypatch.setattr(bench_torchrl, "bench_torchrl", tiny)
    (command,) = [c for c in doc_commands() if c.startswith("hgrail-bench bench")]
    assert main([*shlex.split(command)[1:], "--batch", "64"]) == 0  # the page's command
    result = json.loads(capsys.readouterr().out)
    native = result["native"]["collected_steps_per_s"]
    wrapped = result["wrapped"]["collected_steps_per_s"]
    assert result["native"]["batch"] == 64 and native > 0 and wrapped > 0
    # the ratio is of the unrounded rates: the rounding of a small wrapped rate moves it
    assert result["ratio"] == pytest.approx(native / wrapped, rel=1 / wrapped + 0.01)
    assert result["wrapped"]["env"].startswith("ParallelEnv(2, GymEnv(")
    assert result["wrapped_serial"]["collected_steps_per_s"] > 0
    step = result["gradient_step"]
    assert step["alone"]["seeds"] == 1 and step["batched"]["seeds"] == 3
    assert step["batched"]["ms_per_call"] == pytest.approx(3 * step["batched"]["ms_per_seed"], 0.01)
    assert step["ratio_per_seed"] > 0 and step["mkl_cbwr"] == "COMPATIBLE"


def test_the_bench_without_torchrl_is_a_one_line_error(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "torchrl" else real(name)
    )
    assert main(["bench", "--torchrl"]) == 2
    error = capsys.readouterr().err.strip()
    assert error.count("\n") == 0 and "torchrl is not installed" in error


class _Concat(torch.nn.Module):
    def __init__(self, n: int) -> None:
        super().__init__()
        self.linear = torch.nn.Linear(3 * n, 3)  # the paper's (d, s) and the goal

    def forward(self, observation: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return 100.0 * self.linear(torch.cat([observation, goal], dim=-1))


def test_a_torchrl_policy_acts_on_the_envs_keys_from_the_protocols_perceptions(
    tmp_path: Path,
) -> None:
    """The adapter on a paper-perception module: the env's ``observation`` and ``goal`` built
    from a batch of perceptions, actions clipped, the trained weights loaded, and its state
    the module's tensors."""
    from tensordict.nn import TensorDictModule

    from hgrail_bench.agents.base import TaskView, perceived
    from hgrail_bench.agents.torchrl_policy import TorchRLPolicy
    from hgrail_bench.envs.kinematic import KinematicWorld
    from hgrail_bench.envs.task import ButtonTask

    class Paper(TorchRLPolicy):
        perception = "paper"

        def build_policy(self) -> TensorDictModule:
            return TensorDictModule(_Concat(6), ["observation", "goal"], ["action"])

    torch.manual_seed(0)
    weights = tmp_path / "policy.pt"
    torch.save(
        Paper(TaskView.of(ButtonTask.default(), "paper"), Paper.Params(), 0).policy.state_dict(),
        weights,
    )
    torch.manual_seed(1)  # another initialisation: the weights file must win
    agent = Paper(TaskView.of(ButtonTask.default(), "paper"), Paper.Params(weights=str(weights)), 0)
    world = KinematicWorld(ButtonTask.default(), 4)
    # offsets NaN, as the protocol gives them: a paper policy never reads them
    perception = perceived(world.perceive(), "paper")
    goals = np.array([0, 1, 2, 5])
    action = agent.act(goals, perception, False, np.random.default_rng(0))
    inputs = torch.cat(
        [torch.from_numpy(world.perceive().observation("paper")), torch.eye(6)[goals]], dim=-1
    )
    state = torch.load(weights, weights_only=True)
    expected = 100.0 * (inputs @ state["module.linear.weight"].T + state["module.linear.bias"])
    assert action.shape == (4, 3) and np.isfinite(action).all()
    np.testing.assert_allclose(action, expected.clamp(-1, 1).numpy(), rtol=1e-5, atol=1e-6)
    assert set(agent.state_dict()) == {"rng", "policy"}


# -- docs/torchrl.md, run ----------------------------------------------------------------------

#: experiment 1 shrunk to seconds: the page's commands run against this as configs/exp1.yaml
TINY_EXP1 = {
    "name": "exp1",
    "seeds": 1,
    "world": {"schedule": [{"from_epoch": 0, "graph": "G1"}]},
    "protocol": {"epochs": 2, "trials_per_epoch": 2, "trial_steps": 10, "eval_every": 1},
    "metrics": {"bootstrap": 50},
    "systems": {"hgrail": {}},
}
#: the TorchRL skills' experiment 1 shrunk the same way, two seeds (trained as one batch)
TINY_EXP1_TORCHRL = {
    **TINY_EXP1,
    "name": "exp1_torchrl",
    "seeds": 2,
    "systems": {
        "hgrail_torchrl": {
            "skills": {"learning_starts": 5, "batch_size": 8, "wait_for_reward": False}
        }
    },
}
#: the page's training budget, cut to a test's
TINY_TRAINING = {"--iterations": "2", "--worlds": "16"}


def doc_commands() -> list[str]:
    blocks = re.findall(r"```bash\n(.*?)```", DOC.read_text(), flags=re.S)
    lines = [line.strip() for block in blocks for line in block.splitlines()]
    return [line for line in lines if line and not line.startswith("#")]


def _tiny(args: list[str]) -> list[str]:
    return [TINY_TRAINING.get(prev, arg) for prev, arg in zip(["", *args[:-1]], args, strict=True)]


@pytest.fixture
def sandbox(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A working directory with a tiny configs/exp1.yaml as the official protocol, its own
    leaderboard/submissions/, and the example beside it."""
    (tmp_path / "configs").mkdir()
    (tmp_path / "configs" / "exp1.yaml").write_text(yaml.safe_dump(TINY_EXP1))
    (tmp_path / "configs" / "exp1_torchrl.yaml").write_text(yaml.safe_dump(TINY_EXP1_TORCHRL))
    exp2 = {**TINY_EXP1_TORCHRL, "name": "exp2_torchrl"}
    (tmp_path / "configs" / "exp2_torchrl.yaml").write_text(yaml.safe_dump(exp2))
    (tmp_path / "leaderboard" / "submissions").mkdir(parents=True)
    monkeypatch.setattr(leaderboard_schema, "DEFAULT_OFFICIAL_DIR", tmp_path / "configs")
    monkeypatch.setattr(
        leaderboard_schema, "DEFAULT_SUBMISSIONS_DIR", tmp_path / "leaderboard" / "submissions"
    )
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_walk_through(
    sandbox: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    commands = doc_commands()
    assert commands[0].startswith("pip install -c constraints.txt -e '.[torchrl]'")
    outputs: dict[str, str] = {}
    for command in commands[1:]:
        words = shlex.split(command)
        while "=" in words[0]:  # VAR=value before the command
            name, _, value = words.pop(0).partition("=")
            assert name == "PYTHONPATH"
            monkeypatch.syspath_prepend(str(sandbox / value))
        if words[0] == "python":
            monkeypatch.setattr(sys, "argv", _tiny(words[1:]))
            runpy.run_path(words[1], run_name="__main__")
            outputs["train"] = capsys.readouterr().out
            continue
        assert words[0] == "hgrail-bench", command
        args = words[1:]
        if args[0] == "bench":
            continue  # run by test_the_bench_times_both_collectors_and_their_ratio (slow)
        if args[0] == "run":
            args += ["--workers", "1", "--quiet"]  # one process: the example is on sys.path
        assert main(args) == 0, command
        outputs[args[0]] = capsys.readouterr().out
    assert list(outputs) == ["train", "check-agent", "run", "report", "submit", "leaderboard"]
    batched = sandbox / "runs" / "exp1_torchrl" / "raw" / "hgrail_torchrl"
    assert sorted(p.name for p in batched.iterdir()) == ["seed_000.json", "seed_001.json"]
    assert (sandbox / "runs" / "exp2_torchrl" / "raw" / "hgrail_torchrl").is_dir()
    assert "iteration 2/2: success" in outputs["train"]
    assert (sandbox / "runs" / "torchrl-reach" / "policy.pt").is_file()
    assert all(f"ok  {contract}" in outputs["check-agent"] for contract in CONTRACTS)
    assert "│ reach" in outputs["report"]
    (submission,) = (sandbox / "leaderboard" / "submissions").glob("*.json.gz")
    table = (sandbox / "leaderboard" / "README.md").read_text()
    assert "TorchRL reach (example)" in table
    # named by import path and not installed: listed, but no re-run can install its code
    assert leaderboard.verify(submission)["source"]["origin"] == "import path"
