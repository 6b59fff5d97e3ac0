"""rl-baselines3-zoo beside the suite: its train script learns on our registered environments
(``--gym-packages hgrail_bench``) with the zoo's default hyperparameters, and saves a model."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from packaging.specifiers import SpecifierSet

ROOT = Path(__file__).resolve().parents[1]
# What `pip install rl_zoo3` needs of the packages constraints.txt pins (rl_zoo3 2.9.2 ->
# pytablewriter -> typepy[datetime]); a pin outside it makes the install ResolutionImpossible.
ZOO_NEEDS = {"python-dateutil": SpecifierSet(">=2.8.0,<3.0.0")}


def test_constraints_leave_room_for_the_zoo() -> None:
    pins = dict(
        line.split("==", 1)
        for line in (ROOT / "constraints.txt").read_text().splitlines()
        if "==" in line and not line.startswith("#")
    )
    for package, needed in ZOO_NEEDS.items():
        assert pins[package] in needed, f"{package}=={pins[package]} blocks rl_zoo3 ({needed})"


@pytest.mark.slow
@pytest.mark.parametrize(
    ("algo", "env_id", "steps"),
    [("ppo", "hgrail_bench/Buttons-v0", 4096), ("dqn", "hgrail_bench/ButtonOptions-v0", 2000)],
)
def test_the_zoo_trains_on_our_environments(
    tmp_path: Path, algo: str, env_id: str, steps: int
) -> None:
    pytest.importorskip("rl_zoo3")
    logs = tmp_path / "logs"
    command = [
        sys.executable,
        "-m",
        "rl_zoo3.train",
        "--algo",
        algo,
        "--env",
        env_id,
        "--gym-packages",
        "hgrail_bench",
        "-n",
        str(steps),
        "--seed",
        "0",
        "--log-folder",
        str(logs),
    ]
    # One thread: torch's default thread pool crawls on a busy machine (SAC through the zoo).
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    result = subprocess.run(
        command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600
    )
    assert result.returncode == 0, result.stderr[-2000:]
    name = env_id.replace("/", "-")
    model = logs / algo / f"{name}_1" / f"{name}.zip"
    assert model.exists()

    import gymnasium as gym
    import stable_baselines3

    import hgrail_bench  # noqa: F401 (registers the environments)

    loaded = getattr(stable_baselines3, algo.upper()).load(model)
    observation, _ = gym.make(env_id).reset(seed=0)
    action, _ = loaded.predict(observation, deterministic=True)
    assert gym.make(env_id).action_space.contains(action)
