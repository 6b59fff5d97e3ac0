"""A trained TorchRL policy as a system: the skills of every goal are one goal-conditioned
``TensorDictModule`` over the keys of the native TorchRL env
(:class:`~hgrail_bench.envs.torchrl_env.ButtonWorldEnv`: ``observation``, ``lit``, ``goal``),
frozen under the protocol.

A user subclasses :class:`TorchRLPolicy` in their own module and says how the module is
built (:meth:`TorchRLPolicy.build_policy`); a config names the subclass by import path or
entry point, as any system (``docs/byo_agent.md``; walk-through: ``docs/torchrl.md``).
Goals are practised uniformly at random (the policy has no goal selection of its own), and
asked for a target on demand the system runs that target's skill (no stored curriculum).
Since its motion was learnt before the protocol's first evaluation, the leaderboard will
usually put it in the *given skills* track (``check-agent`` says which).
"""

from __future__ import annotations

import copy
from abc import abstractmethod
from typing import Any

import numpy as np
import torch
from pydantic import Field
from tensordict import TensorDict
from tensordict.nn import InteractionType, TensorDictModuleBase, set_interaction_type

from ..envs.torchrl_env import perception_tensordict
from ..envs.world import Perception
from . import base
from .base import Agent, TaskView


class TorchRLPolicyParams(base.Params):
    weights: str | None = Field(
        default=None,
        description="a file of the policy's state_dict (torch.save) loaded into the module "
        "that build_policy makes; None: the module as built",
    )


class TorchRLPolicy(Agent):
    """A frozen TorchRL policy under the protocol.

    ``act`` turns the protocol's perceptions into the native env's tensordict
    (:func:`~hgrail_bench.envs.torchrl_env.perception_tensordict`, with ``goal`` the one-hot
    of the goals) and reads ``action`` from the policy's output, clipped to ``[-1, 1]``. In
    evaluation (``explore=False``) the policy runs in TorchRL's deterministic interaction
    mode (a distribution's mode or mean), so that it draws no random number; in training,
    in its random mode, from torch's generator, which the protocol seeds.

    Subclasses set :attr:`perception` to what the policy was trained on (the env's
    ``obs_mode``: ``vector`` by default, ``paper`` for the paper's ``(d, s)``) and implement
    :meth:`build_policy`.

    :param task: what the agent is told of the task.
    :param params: :class:`TorchRLPolicyParams` (``weights``: the trained state_dict).
    :param seed: seeds the goal choices.
    """

    Params = TorchRLPolicyParams
    params: TorchRLPolicyParams

    def __init__(self, task: TaskView, params: base.Params, seed: int) -> None:
        super().__init__(task, params, seed)
        self.policy = self.build_policy()
        if self.params.weights is not None:
            state = torch.load(self.params.weights, map_location="cpu", weights_only=True)
            self.policy.load_state_dict(state)
        self.policy.eval()

    @abstractmethod
    def build_policy(self) -> TensorDictModuleBase:
        """The policy module, reading the native env's keys and writing ``action``
        (``self.task`` says the buttons; ``self.params`` the parameters)."""

    def select_goal(self, lit: np.ndarray) -> int:
        return int(self.rng.integers(self.n))

    def act(
        self,
        goals: np.ndarray,
        perception: Perception,
        explore: bool,
        rng: np.random.Generator,
    ) -> np.ndarray:
        entries = perception_tensordict(perception, np.asarray(goals), self.perception)
        inputs = TensorDict(entries, batch_size=[len(goals)])
        mode = InteractionType.RANDOM if explore else InteractionType.DETERMINISTIC
        with torch.no_grad(), set_interaction_type(mode):
            action = self.policy(inputs).get("action")
        return np.clip(action.numpy().astype(np.float64), -1.0, 1.0)

    def state_dict(self) -> dict[str, Any]:
        # The module's tensors, not the module: a state file holds data, not torch classes.
        return {"rng": copy.deepcopy(self.rng), "policy": copy.deepcopy(self.policy.state_dict())}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.rng = copy.deepcopy(state["rng"])
        self.policy.load_state_dict(state["policy"])
