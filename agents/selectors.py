"""Goal and sub-goal selectors: selection rules, a bandit over goals, tabular Q-learning."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field


class RuleParams(BaseModel):
    """How a selector turns its values into a choice while learning."""

    model_config = ConfigDict(extra="forbid")

    rule: Literal["softmax", "epsilon_greedy"] = Field(
        default="softmax", description="softmax over values / temperature, or epsilon-greedy"
    )
    temperature: float = Field(default=0.05, gt=0, description="softmax temperature")
    epsilon: float = Field(
        default=0.1, ge=0, le=1, description="epsilon-greedy: probability of a uniform choice"
    )


class BanditParams(RuleParams):
    """A bandit over goals whose values track each goal's intrinsic motivation."""

    lr: float = Field(default=0.1, gt=0, le=1, description="value step: v_g <- v_g + lr (IM - v_g)")


class QParams(RuleParams):
    """Tabular Q-learning."""

    alpha: float = Field(default=0.1, gt=0, le=1, description="Q-learning step size")
    gamma: float = Field(default=0.9, ge=0, le=1, description="discount per decision")
    initial: float = Field(
        default=0.0, description="initial Q-value of every pair (optimism drives exploration)"
    )


def softmax_probabilities(values: np.ndarray, temperature: float) -> np.ndarray:
    """``exp(v / tau) / sum exp(v / tau)``, computed stably.

    :param values: ``(A,)`` values.
    :param temperature: ``tau > 0``.
    """
    z = (values - values.max()) / temperature
    p = np.exp(z)
    return p / p.sum()


def greedy(values: np.ndarray, rng: np.random.Generator | None = None) -> int:
    """The best action; ties broken uniformly by ``rng``, or by lowest index without one.

    :param values: ``(A,)`` values.
    :param rng: draws the tie break.
    """
    best = np.flatnonzero(values >= values.max() - 1e-12)
    return int(best[0] if rng is None or len(best) == 1 else rng.choice(best))


def sample_index(p: np.ndarray, rng: np.random.Generator) -> int:
    """An index drawn with probabilities ``p``: ``rng.choice(len(p), p=p)``'s algorithm and
    its one draw (the normalised cumulative sum searched for a uniform), without its
    argument checks, which cost twice the draw.

    :param p: ``(A,)`` probabilities, finite and summing to one.
    :param rng: the generator.
    """
    cdf = np.cumsum(p)
    if not np.isfinite(cdf[-1]):
        raise ValueError("probabilities contain NaN or infinity")
    cdf /= cdf[-1]
    return int(np.searchsorted(cdf, rng.random(), side="right"))


def choose(values: np.ndarray, rule: RuleParams, rng: np.random.Generator) -> int:
    """An exploratory choice by ``rule`` (softmax or epsilon-greedy).

    :param values: ``(A,)`` values.
    :param rule: the selection rule and its parameters.
    :param rng: the generator.
    """
    if rule.rule == "softmax":
        return sample_index(softmax_probabilities(values, rule.temperature), rng)
    if rng.random() < rule.epsilon:
        return int(rng.integers(len(values)))
    return greedy(values, rng)


class Bandit:
    """An n-armed bandit: ``v_g <- v_g + lr (reward - v_g)``; choices by the rule.

    Paper: the GRAIL-lineage goal selector, a bandit maximising competence improvement
    (Santucci et al. 2016); the high level of H-GRAIL and of Bandit-MDB.

    :param n: number of arms (goals).
    :param params: step size and selection rule.
    """

    def __init__(self, n: int, params: BanditParams) -> None:
        self.params = params
        self.values = np.zeros(n)

    def select(self, rng: np.random.Generator) -> int:
        """An arm by the exploratory rule.

        :param rng: the generator.
        """
        return choose(self.values, self.params, rng)

    def update(self, arm: int, reward: float) -> None:
        """Track the reward of ``arm``.

        :param arm: the arm pulled.
        :param reward: its reward (the intrinsic motivation of the goal).
        """
        self.values[arm] += self.params.lr * (reward - self.values[arm])


class QLearning:
    """Tabular Q-learning over integer states:
    ``Q(s,a) <- Q(s,a) + alpha (r + gamma max_a' Q(s',a') [not terminal] - Q(s,a))``.

    Paper: Watkins and Dayan 1992, as M-GRAIL's goal selector and H-GRAIL's sub-goal selector.

    :param n_states: number of states.
    :param n_actions: number of actions.
    :param params: step size, discount and selection rule.
    """

    def __init__(self, n_states: int, n_actions: int, params: QParams) -> None:
        self.params = params
        self.q = np.full((n_states, n_actions), params.initial)

    def select(self, state: int, rng: np.random.Generator) -> int:
        """An action in ``state`` by the exploratory rule.

        :param state: the state index.
        :param rng: the generator.
        """
        return choose(self.q[state], self.params, rng)

    def best(self, state: int) -> int:
        """The greedy action in ``state`` (lowest index among ties).

        :param state: the state index.
        """
        return greedy(self.q[state])

    def update(
        self, state: int, action: int, reward: float, next_state: int, terminal: bool
    ) -> float:
        """One Q-learning backup; returns the TD error.

        :param state: ``s``.
        :param action: ``a``.
        :param reward: ``r``.
        :param next_state: ``s'``.
        :param terminal: no bootstrap from ``s'``.
        """
        target = reward if terminal else reward + self.params.gamma * self.q[next_state].max()
        error = target - self.q[state, action]
        self.q[state, action] += self.params.alpha * error
        return float(error)


def lit_index(lit: np.ndarray) -> int:
    """The integer ``sum_i lit_i 2^i`` of a lit vector (a state of the tabular selectors).

    :param lit: ``(n,)`` bool.
    """
    bits = np.asarray(lit, dtype=bool).tolist()  # Python's ints: a dot product costs 8x
    return sum(1 << i for i, on in enumerate(bits) if on)
