"""SB3's SAC actor evaluated in NumPy, for acting one world step at a time.

Inside the protocol the policy acts on one observation per step, where SB3's ``predict``
spends most of its time in torch's per-call overhead (switching modules to evaluation mode,
tensor conversion, building a distribution): about 0.3-0.9 ms a step on the 2-core machine,
against microseconds for the same small MLP in NumPy. The weights are copied from the torch
actor after each update, so this is the same function; the Gaussian noise comes from the
caller's NumPy generator instead of torch's.
"""

from __future__ import annotations

from typing import cast

import numpy as np
from stable_baselines3.sac.policies import LOG_STD_MAX, LOG_STD_MIN, Actor
from torch import nn


class NumpySACActor:
    """The squashed-Gaussian policy of an SB3 SAC ``Actor``: ``tanh(mean + std * noise)``.

    Paper: Haarnoja et al., "Soft Actor-Critic Algorithms and Applications", 2018 (the
    squashed Gaussian policy).

    :param actor: the SB3 actor whose weights are copied (``sync`` copies them again).
    """

    def __init__(self, actor: Actor) -> None:
        self.sync(actor)

    def sync(self, actor: Actor) -> None:
        """Copy the actor's current weights (after every update and every load).

        :param actor: the SB3 actor (ReLU MLP, then the ``mu`` and ``log_std`` heads).
        """
        layers = [m for m in actor.latent_pi if isinstance(m, nn.Linear)]
        if any(not isinstance(m, (nn.Linear, nn.ReLU)) for m in actor.latent_pi):
            raise ValueError("the NumPy actor supports ReLU MLPs only")

        def weights(layer: nn.Module) -> tuple[np.ndarray, np.ndarray]:
            assert isinstance(layer, nn.Linear)
            w = layer.weight.detach().cpu().numpy().astype(np.float64).T
            return w, layer.bias.detach().cpu().numpy().astype(np.float64)

        self.hidden = [weights(layer) for layer in layers]
        self.mu = weights(actor.mu)
        # without gSDE SB3's log_std is an nn.Linear (SB3 annotates it a Parameter).
        self.log_std = weights(cast(nn.Module, actor.log_std))

    def __call__(
        self, obs: np.ndarray, deterministic: bool, rng: np.random.Generator
    ) -> np.ndarray:
        """Actions ``(B, 3)`` in ``[-1, 1]`` for observations ``(B, d)``.

        :param obs: the observations.
        :param deterministic: the mean action ``tanh(mean)``, drawing nothing.
        :param rng: draws the Gaussian noise when not ``deterministic``.
        """
        x = np.asarray(obs, dtype=np.float64)
        for w, b in self.hidden:
            x = np.maximum(x @ w + b, 0.0)
        mean = x @ self.mu[0] + self.mu[1]
        if deterministic:
            return np.tanh(mean)
        log_std = np.clip(x @ self.log_std[0] + self.log_std[1], LOG_STD_MIN, LOG_STD_MAX)
        return np.tanh(mean + np.exp(log_std) * rng.standard_normal(mean.shape))
