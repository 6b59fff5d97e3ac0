"""Selection rules, the competence-improvement bandit and tabular Q-learning, by hand."""

import numpy as np
import pytest

from hgrail_bench.agents.selectors import (
    Bandit,
    BanditParams,
    QLearning,
    QParams,
    choose,
    greedy,
    lit_index,
    sample_index,
    softmax_probabilities,
)


def test_softmax_probabilities() -> None:
    p = softmax_probabilities(np.array([0.0, np.log(3.0)]), temperature=1.0)
    assert p == pytest.approx([0.25, 0.75])
    cold = softmax_probabilities(np.array([0.0, 0.1]), temperature=0.01)
    assert cold[1] > 0.9999


def test_softmax_choice_frequencies() -> None:
    rng = np.random.default_rng(0)
    rule = BanditParams(rule="softmax", temperature=1.0)
    picks = [choose(np.array([0.0, np.log(3.0)]), rule, rng) for _ in range(4000)]
    assert np.mean(picks) == pytest.approx(0.75, abs=0.03)


def test_sample_index_is_rng_choice_draw_for_draw() -> None:
    shapes = np.random.default_rng(2)
    ours, numpys = np.random.default_rng(3), np.random.default_rng(3)
    for i in range(3000):
        p = shapes.random(int(shapes.integers(2, 40))) ** 3
        if i % 3 == 0:
            p[shapes.integers(len(p))] = 0.0  # an impossible arm
        if i % 7 == 0:
            p = softmax_probabilities(p, temperature=0.01)  # nearly one-hot
        p /= p.sum()
        assert sample_index(p, ours) == int(numpys.choice(len(p), p=p))
    assert ours.random() == numpys.random()  # the streams continue alike
    with pytest.raises(ValueError, match="NaN"):
        sample_index(np.array([0.5, np.nan]), ours)


def test_epsilon_greedy_frequencies() -> None:
    rng = np.random.default_rng(1)
    rule = QParams(rule="epsilon_greedy", epsilon=0.2)
    picks = np.array([choose(np.array([0.0, 1.0, 0.0, 0.0]), rule, rng) for _ in range(4000)])
    assert np.mean(picks == 1) == pytest.approx(0.8 + 0.2 / 4, abs=0.03)


def test_greedy_ties() -> None:
    assert greedy(np.array([1.0, 3.0, 3.0])) == 1
    rng = np.random.default_rng(0)
    assert {greedy(np.array([3.0, 3.0, 0.0]), rng) for _ in range(50)} == {0, 1}


def test_bandit_tracks_motivation() -> None:
    bandit = Bandit(3, BanditParams(lr=0.5))
    bandit.update(1, 0.4)
    bandit.update(1, 0.0)
    assert bandit.values.tolist() == pytest.approx([0.0, 0.1, 0.0])


def test_q_learning_backup() -> None:
    q = QLearning(3, 2, QParams(alpha=0.5, gamma=0.9))
    q.q[2] = [0.2, 1.0]
    assert q.update(0, 1, 0.5, 2, terminal=False) == pytest.approx(0.5 + 0.9)
    assert q.q[0, 1] == pytest.approx(0.5 * 1.4)
    q.update(1, 0, 1.0, 2, terminal=True)
    assert q.q[1, 0] == pytest.approx(0.5)
    assert q.best(2) == 1


def test_lit_index() -> None:
    assert lit_index(np.array([False, False, False])) == 0
    assert lit_index(np.array([True, False, True])) == 5
