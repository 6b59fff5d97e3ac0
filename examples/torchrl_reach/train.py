"""Train the reaching policy with TorchRL's PPO on the native batched button world.

Every goal is a skill: the env draws a goal per world at each reset (``goal="random"``), the
reward is 1 when it is pressed (``graph="independent"``: every press lights), and an episode
is one trial of 70 steps; as in the protocol's epochs, a world is reset (arm home) every 8
trials only, so that trials also start where the last one ended. Prints the success rate of
each collected batch; saves the actor's state_dict for ``ReachPolicy`` (``--set weights=...``).

    python examples/torchrl_reach/train.py --iterations 40 --out runs/torchrl-reach/policy.pt
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch
from torchrl.collectors import Collector
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

sys.path.insert(0, str(Path(__file__).resolve().parent))  # torchrl_reach, beside this file

from torchrl_reach.policy import make_actor, make_critic

from hgrail_bench.envs.torchrl_env import ButtonWorldEnv


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--iterations", type=int, default=40, help="collected batches")
    parser.add_argument("--worlds", type=int, default=256, help="B, worlds stepped together")
    parser.add_argument("--trial-steps", type=int, default=70, help="steps of an episode")
    parser.add_argument("--epochs", type=int, default=4, help="PPO epochs per batch")
    parser.add_argument("--minibatch", type=int, default=4096, help="PPO minibatch size")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/torchrl-reach/policy.pt"))
    args = parser.parse_args(argv)

    torch.manual_seed(args.seed)
    torch.set_num_threads(1)
    env = ButtonWorldEnv(
        args.worlds,
        graph="independent",
        goal="random",
        obs_mode="vector",
        max_steps=args.trial_steps,
        trials_per_reset=8,
        seed=args.seed,
    )
    n = env.task.n
    actor, critic = make_actor(n), make_critic(n)
    frames = args.worlds * args.trial_steps
    collector = Collector(
        env,
        actor,
        frames_per_batch=frames,
        total_frames=frames * args.iterations,
        auto_register_policy_transforms=False,  # the actor needs no transform of the env
    )
    advantage = GAE(gamma=0.99, lmbda=0.95, value_network=critic)
    loss_module = ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_coeff=1e-3)
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=3e-4)

    start = time.perf_counter()
    for iteration, batch in enumerate(collector):
        ended = batch["next", "done"].sum().item()
        success = batch["next", "terminated"].sum().item() / max(ended, 1)
        with torch.no_grad():
            advantage(batch)
        data = batch.reshape(-1)
        for _ in range(args.epochs):
            for index in torch.randperm(len(data)).split(args.minibatch):
                losses = loss_module(data[index])
                loss = losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]
                optimizer.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(loss_module.parameters(), 1.0)
                optimizer.step()
        collector.update_policy_weights_()
        print(
            f"iteration {iteration + 1}/{args.iterations}: success {success:.2f} "
            f"of {int(ended)} episodes ({time.perf_counter() - start:.0f} s)",
            flush=True,
        )
    collector.shutdown()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(actor.state_dict(), args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
