"""TorchRL SAC skills with seeds trained as a batch (agents/torchrl_sac.py, seed_batch.py):
a seed's numbers are the same alone and in a batch of any size, whether the batch is built
by hand or by the runner; exact resume; the batcher's rules; how the runner deals seeds."""

from __future__ import annotations

import copy
import threading
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("torchrl")

import torch

from hgrail_bench.agents import torchrl_sac
from hgrail_bench.agents.grail_torchrl import HGrailTorchRL
from hgrail_bench.agents.seed_batch import SeedBatcher
from hgrail_bench.agents.torchrl_sac import SACNetworks, TorchRLSACParams, UpdateRequest, sac_step
from hgrail_bench.harness import jobs, runner
from hgrail_bench.harness.config import RunConfig, parse_config
from hgrail_bench.harness.protocol import UnitRun, build_agent
from hgrail_bench.harness.run_dir import RunDir, Unit
from hgrail_bench.harness.scheduling import plan_jobs

TINY_SKILLS: dict[str, Any] = {
    "learning_starts": 20,
    "buffer_size": 300,
    "batch_size": 16,
    "net_arch": [16, 16],
    "wait_for_reward": False,  # so that the networks update in tiny runs
}


def tiny(seeds: int = 1, epochs: int = 4, **protocol: int) -> RunConfig:
    return parse_config(
        {
            "seeds": seeds,
            "protocol": {
                "epochs": epochs,
                "trials_per_epoch": 3,
                "trial_steps": 12,
                "eval_every": 2,
                **protocol,
            },
            "systems": {"hgrail_torchrl": {"skills": TINY_SKILLS}},
        }
    )


def _request(seed: int, params: TorchRLSACParams) -> UpdateRequest:
    g = torchrl_sac._seeded(seed, 0)
    rows = params.batch_size
    batch = {
        "observation": torch.randn(rows, 30, generator=g),
        "action": torch.rand(rows, 3, generator=g) * 2 - 1,
        "reward": (torch.rand(rows, generator=g) < 0.2).float(),
        "next_observation": torch.randn(rows, 30, generator=g),
    }
    batch["done"] = batch["reward"].clone()
    networks = SACNetworks(30, params.net_arch, g)
    return UpdateRequest(networks, batch, torch.randn(2, rows, 3, generator=g), params)


@pytest.mark.parametrize("size", [2, 3, 7])
def test_a_seeds_gradient_steps_are_the_same_alone_and_in_a_batch(size: int) -> None:
    params = TorchRLSACParams()
    alone = [_request(seed, params) for seed in range(size)]
    together = copy.deepcopy(alone)
    for _ in range(3):
        losses_alone = [sac_step([request])[0] for request in alone]
        assert sac_step(together) == losses_alone
    for one, other in zip(alone, together, strict=True):
        for name in ("actor", "critic", "target"):
            assert torch.equal(getattr(one.networks, name), getattr(other.networks, name))
        assert one.networks.updates == other.networks.updates == 3


def test_a_step_moves_the_networks_and_the_targets_follow_slowly() -> None:
    params = TorchRLSACParams()
    request = _request(0, params)
    before = copy.deepcopy(request.networks)
    critic, actor = sac_step([request])[0]
    assert critic > 0 and actor == actor  # finite
    after = request.networks
    assert not torch.equal(after.actor, before.actor)
    assert not torch.equal(after.critic, before.critic)
    moved = (after.target - before.target).abs().max()
    assert 0 < moved < (after.critic - before.critic).abs().max()


def test_the_numpy_policy_is_the_torch_policy() -> None:
    params = TorchRLSACParams()
    request = _request(1, params)
    sac_step([request])
    networks = request.networks
    policy = torchrl_sac.NumpyPolicy(networks.actor, networks.actor_layout)
    obs = request.batch["observation"]
    mean = torchrl_sac._mlp_forward(networks.actor[None], networks.actor_layout, obs[None])[0]
    expected = torch.tanh(mean[:, :3]).double().numpy()
    got = policy(obs.numpy(), True, None)  # type: ignore[arg-type]
    assert abs(got - expected).max() < 1e-5


def test_records_of_a_seed_are_the_same_alone_and_batched_by_the_runner(tmp_path: Path) -> None:
    config = tiny(seeds=3)
    batched, alone = tmp_path / "batched", tmp_path / "alone"
    runner.run(config, batched, workers=1, show_progress=False)  # one job: 3 seeds as threads
    RunDir(alone).prepare(config)
    for seed in range(3):  # each seed alone, one after the other, in this thread
        jobs.run_unit(config.resolved(), Unit("hgrail_torchrl", seed), str(alone))
    for seed in range(3):
        name = Path("raw") / "hgrail_torchrl" / f"seed_{seed:03d}.json"
        assert (alone / name).read_bytes() == (batched / name).read_bytes()
    assert (batched / "raw" / "hgrail_torchrl" / "seed_000.json").read_bytes() != (
        batched / "raw" / "hgrail_torchrl" / "seed_001.json"
    ).read_bytes()


def test_tiny_run_trains_logs_and_resumes_exactly(tmp_path: Path) -> None:
    config = tiny(epochs=6, checkpoint_every=3)
    straight = UnitRun(config, "hgrail_torchrl", 0).run()
    scalars = straight["evals"][-1]["scalars"]
    assert scalars["torchrl/updates"] > 0
    assert scalars["torchrl/timesteps"] == sum(map(sum, straight["train"]["steps"]))
    assert UnitRun(config, "hgrail_torchrl", 1).run() != straight
    checkpoint = tmp_path / "unit.npz"
    UnitRun(config, "hgrail_torchrl", 0, checkpoint).run()  # leaves the epoch-3 checkpoint
    resumed = UnitRun(config, "hgrail_torchrl", 0, checkpoint)
    assert resumed.records["epochs_done"] == 3
    assert resumed.run() == straight


def test_the_system_is_hgrail_over_context_free_torchrl_skills() -> None:
    agent = build_agent(tiny(), "hgrail_torchrl", 0)
    assert isinstance(agent, HGrailTorchRL) and agent.trains_seeds_together
    assert agent.skills.obs_size == 5 * 6 and agent.perception == "vector"
    assert agent.stores_curriculum  # H-GRAIL's sub-goal policy


def test_the_runner_deals_a_batching_systems_seeds_into_one_job_per_worker() -> None:
    config = parse_config({"seeds": 5, "systems": {"hgrail_torchrl": {}, "hgrail": {}}})
    units = [Unit(s, k) for s in ("hgrail_torchrl", "hgrail") for k in range(5)]
    jobs = plan_jobs(config, units, workers=2, isolated=False)
    assert jobs[:2] == [
        tuple(Unit("hgrail_torchrl", k) for k in (0, 2, 4)),
        tuple(Unit("hgrail_torchrl", k) for k in (1, 3)),
    ]
    assert jobs[2:] == [(Unit("hgrail", k),) for k in range(5)]
    # isolated: every system's seeds share a sandbox per worker (isolated_batch.py)
    isolated = plan_jobs(config, units, workers=2, isolated=True)
    assert isolated == [
        tuple(Unit(s, k) for k in ks)
        for s in ("hgrail_torchrl", "hgrail")
        for ks in ((0, 2, 4), (1, 3))
    ]


def test_the_batcher_waits_for_every_member_and_runs_non_members_at_once() -> None:
    batcher = SeedBatcher()
    calls: list[list[int]] = []

    def step(items: Any) -> list[int]:
        calls.append(list(items))
        return [item * 10 for item in items]

    assert batcher.run("k", step, 4) == 40 and calls == [[4]]  # not a member: alone
    results: dict[int, list[int]] = {}

    registered = threading.Barrier(3)

    def seed(k: int, requests: int) -> None:
        with batcher.member():
            registered.wait()
            results[k] = [batcher.run("k", step, k) for _ in range(requests)]

    calls.clear()
    threads = [threading.Thread(target=seed, args=(k, 3 - k)) for k in range(3)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=10)
    assert results == {0: [0, 0, 0], 1: [10, 10], 2: [20]}
    # the first step held every seed; once a seed ended, the others went on without it
    assert sorted(calls[0]) == [0, 1, 2] and sorted(calls[1]) == [0, 1] and calls[2] == [0]


def test_a_failing_batched_step_fails_every_seed_in_it() -> None:
    batcher = SeedBatcher()
    errors: list[str] = []

    def step(items: Any) -> list[int]:
        raise RuntimeError("boom")

    registered = threading.Barrier(2)

    def seed() -> None:
        with batcher.member():
            registered.wait()
            try:
                batcher.run("k", step, 1)
            except RuntimeError as error:
                errors.append(str(error))

    threads = [threading.Thread(target=seed) for _ in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=10)
    assert errors == ["boom", "boom"]


def test_without_the_extra_the_system_is_a_one_line_error(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    from hgrail_bench.harness.config import ConfigError

    for name in [m for m in sys.modules if m.split(".")[0] in ("torchrl", "tensordict")]:
        monkeypatch.setitem(sys.modules, name, None)  # importing it now fails
    for name in [m for m in sys.modules if m.endswith(("grail_torchrl", "torchrl_sac"))]:
        monkeypatch.delitem(sys.modules, name)
    with pytest.raises(ConfigError, match=r"needs '(torchrl|tensordict)'.*hgrail-bench\[torchrl\]"):
        parse_config({"systems": {"hgrail_torchrl": {}}})


def test_a_stopped_batch_checkpoints_every_seed_and_resumes_to_the_same_records(
    tmp_path: Path,
) -> None:
    config = tiny(seeds=2, epochs=4)
    units = (Unit("hgrail_torchrl", 0), Unit("hgrail_torchrl", 1))
    straight, stopped = tmp_path / "straight", tmp_path / "stopped"
    for root in (straight, stopped):
        RunDir(root).prepare(config)
    assert jobs.run_job(config.resolved(), units, str(straight)) == []
    stop = threading.Event()

    class StopAfterTwoEpochs:
        def put(self, item: tuple[Unit, int]) -> None:
            if item[1] >= 2:
                stop.set()

    left = jobs.run_job(config.resolved(), units, str(stopped), StopAfterTwoEpochs(), stop)
    assert sorted(left, key=lambda u: u.seed_index) == list(units)  # both checkpointed
    assert all(RunDir(stopped).checkpoint(u).exists() for u in units)
    assert jobs.run_job(config.resolved(), units, str(stopped)) == []  # resumed
    for unit in units:
        name = Path("raw") / unit.system / f"{unit.stem}.json"
        assert (stopped / name).read_bytes() == (straight / name).read_bytes()
