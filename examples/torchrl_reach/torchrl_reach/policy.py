"""The policy network, and the system that runs it under the protocol.

The actor reads the native env's ``observation`` (``obs_mode="vector"``: distances, lit
states and 3-D offsets to the buttons) and ``goal`` (one-hot), and writes a ``TanhNormal``
``action`` in ``[-1, 1]^3``; :class:`ReachPolicy` wraps it as a suite system.
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from tensordict.nn.distributions import NormalParamExtractor
from torch import nn
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator

from hgrail_bench.agents.torchrl_policy import TorchRLPolicy
from hgrail_bench.envs.world import observation_size

#: observations are metres and 0/1 states: scaled so that one action step (5 cm) is 0.5
INPUT_SCALE = 10.0


class GoalConditioned(nn.Module):
    """An MLP over the scaled observation and the goal's one-hot, concatenated.

    :param n: buttons.
    :param out_features: outputs.
    :param head: applied to the outputs (e.g. ``NormalParamExtractor``), if given.
    """

    def __init__(self, n: int, out_features: int, head: nn.Module | None = None) -> None:
        super().__init__()
        self.head = head if head is not None else nn.Identity()
        in_features = observation_size(n, "vector") + n
        self.net = MLP(
            in_features=in_features,
            out_features=out_features,
            num_cells=[64, 64],
            activation_class=nn.Tanh,
        )

    def forward(self, observation: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return self.head(self.net(torch.cat([observation * INPUT_SCALE, goal], dim=-1)))


def make_actor(n: int, return_log_prob: bool = True) -> ProbabilisticActor:
    """The stochastic policy: ``(observation, goal) -> action`` (TanhNormal in [-1, 1]);
    ``return_log_prob``: also ``action_log_prob``, which PPO needs and acting does not."""
    body = GoalConditioned(n, 2 * 3, NormalParamExtractor())
    module = TensorDictModule(body, in_keys=["observation", "goal"], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": -1.0, "high": 1.0},
        return_log_prob=return_log_prob,
    )


def make_critic(n: int) -> ValueOperator:
    """The state value ``(observation, goal) -> state_value`` that PPO's advantage needs."""
    return ValueOperator(GoalConditioned(n, 1), in_keys=["observation", "goal"])


class ReachPolicy(TorchRLPolicy):
    """The trained actor as a system: ``weights`` names the state_dict ``train.py`` saved."""

    perception = "vector"

    def build_policy(self) -> ProbabilisticActor:
        return make_actor(self.n, return_log_prob=False)  # the same parameters, less work
