"""TorchRL SAC skills whose seeds train as a batch: every goal's skill is one goal-conditioned
squashed-Gaussian SAC policy with hindsight relabelling, its transitions in TorchRL's
``ReplayBuffer`` (``LazyTensorStorage``, the seed's own generator), its networks TorchRL
``MLP`` modules whose parameters are stacked over the seeds of the process, and its gradient
steps one batched computation for all of them (``torch.baddbmm``; ``agents/seed_batch.py``).

The loss is SAC's (Haarnoja et al. 2018, fixed entropy coefficient, twin critics with
Polyak-averaged targets, as ``hgrail_sac``'s SB3 SAC computes it), written as a function of
the parameters and of the Gaussian noise: TorchRL's ``SACLoss`` draws its noise from torch's
global generator inside the loss, which batched over seeds would make a seed's draws depend
on which other seeds share its batch. Here each seed draws its noise from its own generator,
so a seed's numbers are the same alone and in any batch.

Schedules as ``hgrail_sac``'s skills (``SACSkillParams``): uniform actions for the first
``learning_starts`` steps, then one gradient step of ``batch_size`` every ``train_freq``
steps; a goal never rewarded explores uniformly. One difference, on purpose: a trial's
transitions (and their relabellings) enter the buffer when the trial ends, as in HER's
episode storage, so the batched steps of a trial never wait on the buffer's writes.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from pydantic import Field
from tensordict import TensorDict
from torch import Tensor, nn
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.modules import MLP

from ..envs.world import Perception
from .base import Params, TaskView, vector_observation, with_goal_onehot
from .seed_batch import BATCHER

logging.getLogger("torchrl").setLevel(logging.WARNING)  # not a line per buffer built

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0  # SB3's bounds on the policy's log std
ADAM_BETAS, ADAM_EPS = (0.9, 0.999), 1e-8


class TorchRLSACParams(Params):
    """SAC+HER skills trained with TorchRL, seeds batched; the defaults are those of
    ``hgrail_sac``'s SB3 skills (``SACSkillParams``)."""

    learning_rate: float = Field(default=3e-4, gt=0, description="Adam learning rate")
    gamma: float = Field(default=0.99, gt=0, le=1, description="discount factor")
    net_arch: list[int] = Field(
        default_factory=lambda: [64, 64],
        description="hidden layer sizes of the policy and of each critic",
    )
    length_scale: float = Field(
        default=0.1,
        gt=0,
        description="metres per observation unit: distances and offsets are divided by it",
    )
    buffer_size: int = Field(default=100_000, gt=0, description="replay buffer capacity")
    learning_starts: int = Field(
        default=1000, ge=0, description="uniform random actions, no updates, for this many steps"
    )
    batch_size: int = Field(default=128, gt=0, description="minibatch size of a gradient step")
    train_freq: int = Field(default=4, gt=0, description="environment steps between updates")
    tau: float = Field(default=0.005, gt=0, le=1, description="target network Polyak rate")
    ent_coef: float = Field(
        default=0.001,
        ge=0,
        description="entropy coefficient (fixed and small, as hgrail_sac's: docs/sb3.md)",
    )
    her: bool = Field(
        default=True,
        description="also store each trial relabelled with every other goal it achieved, up "
        "to that goal's first achievement (HER, 'episode' strategy)",
    )
    wait_for_reward: bool = Field(
        default=True,
        description="a goal never rewarded yet explores with uniform actions, and no update "
        "runs before the first reward",
    )


def _seeded(seed: int, stream: int) -> torch.Generator:
    """A torch generator of its own for ``stream`` of ``seed`` (networks and noise: 0;
    replay sampling: 1)."""
    state = np.random.SeedSequence([seed, stream]).generate_state(2, dtype=np.uint32)
    return torch.Generator().manual_seed(int(state[0]) << 32 | int(state[1]))


def _mlp(in_features: int, out_features: int, hidden: Sequence[int], g: torch.Generator) -> MLP:
    """A ReLU MLP with torch's default ``nn.Linear`` initialisation, drawn from ``g``."""
    net = MLP(
        in_features=in_features,
        out_features=out_features,
        num_cells=list(hidden),
        activation_class=nn.ReLU,
    )
    with torch.no_grad():
        for layer in net.modules():
            if isinstance(layer, nn.Linear):
                nn.init.kaiming_uniform_(layer.weight, a=math.sqrt(5), generator=g)
                bound = 1.0 / math.sqrt(layer.in_features)
                nn.init.uniform_(layer.bias, -bound, bound, generator=g)
    return net


Tensors = dict[str, Tensor]

#: one layer's place in a flat parameter vector: (offset, out_features, in_features)
Layout = list[tuple[int, int, int]]


def _layout(module: nn.Module) -> Layout:
    """Where each ``nn.Linear`` of ``module`` sits in ``parameters_to_vector(module)``:
    its weight ``(out, in)`` row-major, then its bias."""
    layout, offset = [], 0
    for layer in module.modules():
        if isinstance(layer, nn.Linear):
            layout.append((offset, layer.out_features, layer.in_features))
            offset += layer.out_features * (layer.in_features + 1)
    return layout


def _flat(module: nn.Module) -> Tensor:
    return nn.utils.parameters_to_vector(module.parameters()).detach().clone()


class SACNetworks:
    """One seed's learning state, flat: the policy's parameters, the twin critics' (one row
    each) and their Polyak targets, Adam's moments, and the update count. The networks
    are TorchRL ``MLP`` modules, initialised from the seed's generator; a flat vector makes
    a batched step a handful of tensor operations whatever the number of layers.

    :param obs_size: the observation's length.
    :param hidden: hidden layer sizes.
    :param generator: draws the initial weights (policy, critic 1, critic 2).
    """

    def __init__(self, obs_size: int, hidden: Sequence[int], generator: torch.Generator) -> None:
        actor = _mlp(obs_size, 6, hidden, generator)  # mean (3), log std (3)
        critics = [_mlp(obs_size + 3, 1, hidden, generator) for _ in range(2)]
        self.actor_layout, self.critic_layout = _layout(actor), _layout(critics[0])
        self.actor = _flat(actor)
        self.critic = torch.stack([_flat(c) for c in critics])
        self.target = self.critic.clone()
        self.adam = {
            "actor_m": torch.zeros_like(self.actor),
            "actor_v": torch.zeros_like(self.actor),
            "critic_m": torch.zeros_like(self.critic),
            "critic_v": torch.zeros_like(self.critic),
        }
        self.updates = 0

    def state(self) -> dict[str, Any]:
        return {
            "actor": self.actor,
            "critic": self.critic,
            "target": self.target,
            "adam": self.adam,
            "updates": self.updates,
        }

    def load(self, state: dict[str, Any]) -> None:
        self.actor = state["actor"].detach().clone()
        self.critic = state["critic"].detach().clone()
        self.target = state["target"].detach().clone()
        self.adam = {name: t.detach().clone() for name, t in state["adam"].items()}
        self.updates = int(state["updates"])


# -- the loss over a batch of seeds: leading dimension S (seeds), or S x 2 (twin critics) --
def _mlp_forward(flat: Tensor, layout: Layout, x: Tensor) -> Tensor:
    """A ReLU MLP of each row of ``flat`` ``(N, P)`` on its own inputs ``x`` ``(N, B, in)``:
    batched matrix products, so that each row's numbers do not depend on ``N``."""
    for i, (offset, out, inp) in enumerate(layout):
        weight = flat[:, offset : offset + out * inp].reshape(-1, out, inp)
        bias = flat[:, offset + out * inp : offset + out * (inp + 1)]
        x = torch.baddbmm(bias.unsqueeze(1), x, weight.transpose(1, 2))
        if i < len(layout) - 1:
            x = torch.relu(x)
    return x


def _policy(actor: Tensor, layout: Layout, obs: Tensor, noise: Tensor) -> tuple[Tensor, Tensor]:
    """The squashed Gaussian's action ``tanh(mean + std * noise)`` and its log-probability
    (SB3's: the Gaussian's, less ``log(1 - tanh^2 + 1e-6)`` per dimension)."""
    out = _mlp_forward(actor, layout, obs)
    mean, log_std = out[..., :3], out[..., 3:].clamp(LOG_STD_MIN, LOG_STD_MAX)
    action = (mean + log_std.exp() * noise).tanh()
    gaussian = (-0.5 * noise * noise - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
    return action, gaussian - (1.0 - action * action + 1e-6).log().sum(-1)


def _q_values(critic: Tensor, layout: Layout, obs: Tensor, action: Tensor) -> Tensor:
    """Both critics' values ``(S, 2, B)`` of ``critic`` ``(S, 2, P)``."""
    seeds, batch = obs.shape[0], obs.shape[1]
    x = torch.cat([obs, action], dim=-1).unsqueeze(1).expand(seeds, 2, batch, -1)
    flat = critic.reshape(seeds * 2, -1)
    q = _mlp_forward(flat, layout, x.reshape(seeds * 2, batch, -1))
    return q.reshape(seeds, 2, batch)


def _adam(
    params: Tensor, grads: Tensor, m: Tensor, v: Tensor, steps: Sequence[int], lr: float
) -> tuple[Tensor, Tensor, Tensor]:
    """Adam, element by element with plain products and sums (no fused kernels, whose
    rounding could depend on where a seed sits in the batch); one step count per seed."""
    b1, b2 = ADAM_BETAS
    shape = (-1,) + (1,) * (params.dim() - 1)
    correction1 = torch.tensor([1.0 - b1**t for t in steps], dtype=torch.float32).view(shape)
    correction2 = torch.tensor([1.0 - b2**t for t in steps], dtype=torch.float32).view(shape)
    m = m * b1 + grads * (1.0 - b1)
    v = v * b2 + (grads * grads) * (1.0 - b2)
    step = ((m / correction1) * lr) / ((v / correction2).sqrt() + ADAM_EPS)
    return params - step, m, v


class UpdateRequest:
    """One seed's gradient step: its networks, its minibatch and its noise."""

    def __init__(
        self, networks: SACNetworks, batch: Tensors, noise: Tensor, params: TorchRLSACParams
    ) -> None:
        self.networks, self.batch, self.noise, self.params = networks, batch, noise, params


def sac_step(requests: Sequence[UpdateRequest]) -> list[tuple[float, float]]:
    """One SAC gradient step of each request's seed, all in one batched computation: the
    critics (Adam), then the policy against the updated critics (Adam), then the targets'
    Polyak average. The losses are summed over seeds for ``backward``, so each seed's
    gradient is its own loss's. Returns each seed's critic and policy losses."""
    p = requests[0].params
    nets = [r.networks for r in requests]
    actor_layout, critic_layout = nets[0].actor_layout, nets[0].critic_layout
    actor = torch.stack([n.actor for n in nets])
    critic = torch.stack([n.critic for n in nets])
    target = torch.stack([n.target for n in nets])
    adam = {name: torch.stack([n.adam[name] for n in nets]) for name in nets[0].adam}
    batch = {k: torch.stack([r.batch[k] for r in requests]) for k in requests[0].batch}
    noise = torch.stack([r.noise for r in requests])
    steps = [n.updates + 1 for n in nets]
    obs = batch["observation"]

    with torch.no_grad():
        next_action, next_log_prob = _policy(
            actor, actor_layout, batch["next_observation"], noise[:, 0]
        )
        next_q = _q_values(target, critic_layout, batch["next_observation"], next_action)
        soft = torch.minimum(next_q[:, 0], next_q[:, 1]) - p.ent_coef * next_log_prob
        target_q = batch["reward"] + (1.0 - batch["done"]) * p.gamma * soft
    critic.requires_grad_(True)
    q = _q_values(critic, critic_layout, obs, batch["action"])
    errors = (q - target_q.unsqueeze(1)) ** 2
    critic_losses = 0.5 * errors[:, 0].mean(-1) + 0.5 * errors[:, 1].mean(-1)
    (critic_grad,) = torch.autograd.grad(critic_losses.sum(), critic)
    critic, adam["critic_m"], adam["critic_v"] = _adam(
        critic.detach(), critic_grad, adam["critic_m"], adam["critic_v"], steps, p.learning_rate
    )

    actor.requires_grad_(True)
    action, log_prob = _policy(actor, actor_layout, obs, noise[:, 1])
    q_pi = _q_values(critic, critic_layout, obs, action)
    actor_losses = (p.ent_coef * log_prob - torch.minimum(q_pi[:, 0], q_pi[:, 1])).mean(-1)
    (actor_grad,) = torch.autograd.grad(actor_losses.sum(), actor)
    actor, adam["actor_m"], adam["actor_v"] = _adam(
        actor.detach(), actor_grad, adam["actor_m"], adam["actor_v"], steps, p.learning_rate
    )
    target = target * (1.0 - p.tau) + critic * p.tau
    for i, n in enumerate(nets):
        n.actor, n.critic, n.target = actor[i], critic[i], target[i]
        n.adam = {name: stacked[i] for name, stacked in adam.items()}
        n.updates += 1
    return [
        (float(c), float(a))
        for c, a in zip(critic_losses.detach(), actor_losses.detach(), strict=True)
    ]


class NumpyPolicy:
    """The policy in NumPy for acting one world step at a time (torch's per-call overhead
    dwarfs this small MLP): the same function, weights copied after every update; the
    noise comes from the caller's NumPy generator.

    :param actor: the flat policy parameters; ``layout`` says where each layer is.
    """

    def __init__(self, actor: Tensor, layout: Layout) -> None:
        self.layout = layout
        self.sync(actor)

    def sync(self, actor: Tensor) -> None:
        flat = actor.detach().numpy().astype(np.float64)
        self.layers = [
            (
                flat[offset : offset + out * inp].reshape(out, inp).T,
                flat[offset + out * inp : offset + out * (inp + 1)],
            )
            for offset, out, inp in self.layout
        ]

    def __call__(
        self, obs: np.ndarray, deterministic: bool, rng: np.random.Generator
    ) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float64)
        for w, b in self.layers[:-1]:
            x = np.maximum(x @ w + b, 0.0)
        out = x @ self.layers[-1][0] + self.layers[-1][1]
        mean = out[:, :3]
        if deterministic:
            return np.tanh(mean)
        log_std = np.clip(out[:, 3:], LOG_STD_MIN, LOG_STD_MAX)
        return np.tanh(mean + np.exp(log_std) * rng.standard_normal(mean.shape))


def _step_key(params: TorchRLSACParams, obs_size: int) -> tuple[Any, ...]:
    """Requests batch together only with the same maths and shapes."""
    return (
        "sac",
        obs_size,
        tuple(params.net_arch),
        params.batch_size,
        params.learning_rate,
        params.gamma,
        params.tau,
        params.ent_coef,
    )


class TorchRLSACSkills:
    """Every goal's skill as one goal-conditioned SAC policy (HER), trained with TorchRL
    and batched over the seeds of the process.

    :param task: the buttons and world geometry.
    :param params: :class:`TorchRLSACParams`.
    :param context: whether the policy sees the lit vector (Bandit-MDB's skills).
    :param seed: seeds the networks, the update noise and the replay sampling (generators
        of their own: nothing is drawn from torch's global generator).
    """

    def __init__(self, task: TaskView, params: TorchRLSACParams, context: bool, seed: int) -> None:
        torch.set_num_threads(1)  # the seeds are the parallelism; also keeps the numbers
        self.n, self.params, self.sees_lit = task.n, params, context
        self.obs_size = (6 if context else 5) * self.n
        self.generator = _seeded(seed, 0)
        self.networks = SACNetworks(self.obs_size, params.net_arch, self.generator)
        self.policy = NumpyPolicy(self.networks.actor, self.networks.actor_layout)
        self.buffer = self._new_buffer(_seeded(seed, 1))
        self.rewarded = np.zeros(self.n, dtype=bool)  # goals with a reward in the buffer
        self.steps = 0
        self.losses = (math.nan, math.nan)
        self._trial: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self._key = _step_key(params, self.obs_size)

    def _new_buffer(self, generator: torch.Generator) -> ReplayBuffer:
        return ReplayBuffer(
            storage=LazyTensorStorage(self.params.buffer_size),
            batch_size=self.params.batch_size,
            generator=generator,
        )

    # -- observations (hgrail_sac's: agents/base.py) ----------------------------------------
    def base_observation(self, perception: Perception) -> np.ndarray:
        return vector_observation(perception, self.params.length_scale, self.sees_lit)

    def _with_goals(self, base: np.ndarray, goals: np.ndarray) -> np.ndarray:
        return with_goal_onehot(base, goals, self.n)

    # -- the protocol's calls --------------------------------------------------------------
    def act(
        self, goals: np.ndarray, perception: Perception, explore: bool, rng: np.random.Generator
    ) -> np.ndarray:
        obs = self._with_goals(self.base_observation(perception), goals)
        if not explore:
            return self.policy(obs, True, rng)
        p = self.params
        waiting = p.wait_for_reward and not self.rewarded[goals].all()
        if self.steps < p.learning_starts or waiting:
            return rng.uniform(-1.0, 1.0, size=(len(goals), 3))
        return self.policy(obs, False, rng)

    def observe(
        self,
        goal: int,
        perception: Perception,
        action: np.ndarray,
        next_perception: Perception,
        activated: np.ndarray,
    ) -> None:
        base = self.base_observation(perception)[0]
        next_base = self.base_observation(next_perception)[0]
        self._trial.append((base, next_base, np.array(action), np.array(activated)))
        self.steps += 1
        if self._update_due():
            self._update()

    def _update_due(self) -> bool:
        p = self.params
        if self.steps <= p.learning_starts or self.steps % p.train_freq:
            return False
        return len(self.buffer) > 0 and not (p.wait_for_reward and not self.rewarded.any())

    def _update(self) -> None:
        sample = self.buffer.sample()
        batch = {
            k: sample[k] for k in ("observation", "action", "reward", "next_observation", "done")
        }
        noise = torch.randn((2, self.params.batch_size, 3), generator=self.generator)
        request = UpdateRequest(self.networks, batch, noise, self.params)
        self.losses = BATCHER.run(self._key, sac_step, request)
        self.policy.sync(self.networks.actor)

    def end_trial(self, goal: int, success: bool, lit_before: np.ndarray, lit: np.ndarray) -> None:
        """Store the trial (and, with HER, its relabellings): done only on an achievement."""
        if not self._trial:
            return
        base = np.array([t[0] for t in self._trial])
        next_base = np.array([t[1] for t in self._trial])
        actions = np.array([t[2] for t in self._trial], dtype=np.float32)
        activated = np.array([t[3] for t in self._trial], dtype=bool)
        self._trial = []
        lit_in_trial = np.flatnonzero(activated.any(axis=0))
        others = [int(g) for g in lit_in_trial if g != goal] if self.params.her else []
        rows: list[tuple[np.ndarray, ...]] = []
        for g in [goal, *others]:
            hits = activated[:, g]
            upto = len(hits) if g == goal else int(np.argmax(hits)) + 1
            relabelled = np.full(upto, g)
            rows.append(
                (
                    self._with_goals(base[:upto], relabelled),
                    actions[:upto],
                    hits[:upto].astype(np.float32),
                    self._with_goals(next_base[:upto], relabelled),
                    hits[:upto].astype(np.float32),
                )
            )
            self.rewarded[g] |= bool(hits[:upto].any())
        obs, act, reward, next_obs, done = (
            np.concatenate(parts) for parts in zip(*rows, strict=True)
        )
        self.buffer.extend(
            TensorDict(
                {
                    "observation": torch.from_numpy(obs),
                    "action": torch.from_numpy(act),
                    "reward": torch.from_numpy(reward),
                    "next_observation": torch.from_numpy(next_obs),
                    "done": torch.from_numpy(done),
                },
                batch_size=[len(obs)],
            )
        )

    def scalars(self) -> dict[str, float]:
        critic, actor = self.losses
        out = {
            "torchrl/timesteps": float(self.steps),
            "torchrl/updates": float(self.networks.updates),
        }
        if np.isfinite(critic):
            out |= {"torchrl/critic_loss": critic, "torchrl/actor_loss": actor}
        return out

    # -- state -------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        buffer = self.buffer
        size = len(buffer)
        rows = {k: v[:size].clone() for k, v in buffer.storage._storage.items()} if size else {}
        writer = buffer.writer
        return {
            "networks": self.networks.state(),
            "generator": self.generator.get_state(),
            "sampler": buffer.storage._rng.get_state(),
            "rows": rows,
            "cursor": int(writer._cursor),
            "write_count": int(writer._write_count),
            "rewarded": self.rewarded.copy(),
            "steps": self.steps,
            "losses": list(self.losses),
            "trial": [list(t) for t in self._trial],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.networks.load(state["networks"])
        self.policy.sync(self.networks.actor)
        self.generator.set_state(state["generator"])
        sampler = torch.Generator()
        sampler.set_state(state["sampler"])
        self.buffer = self._new_buffer(sampler)
        if state["rows"]:
            self.buffer.extend(
                TensorDict(
                    dict(state["rows"]), batch_size=[len(next(iter(state["rows"].values())))]
                )
            )
        self.buffer.writer._cursor = state["cursor"]
        self.buffer.writer._write_count = state["write_count"]
        self.rewarded = np.array(state["rewarded"], dtype=bool)
        self.steps = int(state["steps"])
        self.losses = (float(state["losses"][0]), float(state["losses"][1]))
        self._trial = [tuple(np.array(x) for x in t) for t in state["trial"]]  # type: ignore[misc]
