"""Competence per goal and competence-improvement intrinsic motivation, by hand."""

import numpy as np
import pytest

from hgrail_bench.agents.competence import Competence
from hgrail_bench.agents.motivation import improvement, motivation


def test_competence_update_is_exponential_average() -> None:
    c = Competence(2, beta=0.5, window=2)
    assert c.update(0, True) == pytest.approx(0.5)
    assert c.update(0, True) == pytest.approx(0.75)
    assert c.update(0, False) == pytest.approx(0.375)
    assert c.value[1] == 0.0
    assert c.attempts.tolist() == [3, 0]


def test_past_reads_the_value_window_attempts_ago() -> None:
    c = Competence(1, beta=0.5, window=2)
    c.update(0, True)  # 0.5
    assert c.past(0) == 0.0  # fewer than `window` attempts: the initial value
    c.update(0, True)  # 0.75
    assert c.past(0) == pytest.approx(0.0)  # the value 2 attempts ago: before any
    c.update(0, True)  # 0.875
    assert c.past(0) == pytest.approx(0.5)
    c.update(0, False)  # 0.4375
    assert c.past(0) == pytest.approx(0.75)
    assert motivation(c, 0, "absolute") == pytest.approx(0.3125)
    assert motivation(c, 0, "positive") == 0.0


def test_improvement_kinds() -> None:
    assert improvement(0.2, 0.5, "absolute") == pytest.approx(0.3)
    assert improvement(0.2, 0.5, "positive") == 0.0
    assert improvement(0.7, 0.5, "positive") == pytest.approx(0.2)
    with pytest.raises(ValueError):
        improvement(0.0, 0.0, "relative")


def test_history_ring_matches_direct_recomputation() -> None:
    rng = np.random.default_rng(0)
    c = Competence(1, beta=0.1, window=5)
    values = [0.0]
    for _ in range(30):
        c.update(0, bool(rng.random() < 0.6))
        values.append(float(c.value[0]))
        assert c.past(0) == pytest.approx(values[-6] if len(values) > 5 else 0.0)
