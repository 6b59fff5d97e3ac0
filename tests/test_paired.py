"""Paired comparisons on shared seeds: paired bootstrap, Wilcoxon signed-rank, Holm."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from hgrail_bench.analysis.paired import (
    AHEAD,
    BEHIND,
    TIED,
    compare,
    compare_family,
    down_the_ranking,
    holm,
    probability_of_improvement,
)
from hgrail_bench.leaderboard.tables import rank_cells


def test_holm_multiplies_by_rank_and_stays_ordered() -> None:
    # sorted: 0.01 * 3, 0.02 * 2 (0.04), 0.04 * 1 (0.04): in the order given
    assert holm([0.04, 0.01, 0.02]) == pytest.approx([0.04, 0.03, 0.04])
    assert holm([0.5, 0.9]) == [1.0, 1.0]


def test_a_shared_seed_offset_is_ahead_even_when_seeds_vary_widely() -> None:
    base = {k: 0.1 * k for k in range(10)}  # seeds differ a lot, the offset is constant
    better = {k: v + 0.05 for k, v in base.items()}
    found = compare(better, base, n_boot=500)
    assert found.seeds == 10 and found.difference == pytest.approx(0.05)
    assert found.verdict == AHEAD
    assert compare(base, better, n_boot=500).verdict == BEHIND


def test_only_shared_seeds_are_compared_and_equal_scores_tie() -> None:
    first = {0: 1.0, 1: 1.0, 2: 0.5}
    second = {1: 1.0, 2: 0.5, 3: 0.0}
    found = compare(first, second, n_boot=100)
    assert found.seeds == 2 and found.p_value == 1.0 and found.verdict == TIED


def test_the_family_correction_can_turn_ahead_into_tied() -> None:
    base = {k: 0.0 for k in range(6)}
    clear = {k: 1.0 for k in range(6)}  # exact Wilcoxon p: 2 / 64 = 0.03125
    alone = compare(clear, base, n_boot=100)
    assert alone.verdict == AHEAD
    family = compare_family([(clear, base), (clear, base)], n_boot=100)
    assert [c.adjusted for c in family] == pytest.approx([0.0625, 0.0625])
    assert {c.verdict for c in family} == {TIED}


def test_down_the_ranking_compares_each_entry_with_the_one_above() -> None:
    top = {k: 1.0 for k in range(20)}
    low = {k: 0.0 for k in range(20)}
    found = down_the_ranking([top, top, low, {100: 0.0}], n_boot=100)
    assert found[0] is None and found[3] is None  # first; no shared seed
    assert found[1] is not None and found[1].verdict == TIED
    assert found[2] is not None and found[2].verdict == AHEAD


def test_probability_of_improvement_is_rliable_s() -> None:
    from rliable import metrics

    x = [0.1 * k for k in range(10)]
    y = [0.1 * k + 0.25 for k in range(10)]
    point, lo, hi = probability_of_improvement(y, x, reps=500)
    expected = metrics.probability_of_improvement(np.array(y)[:, None], np.array(x)[:, None])
    assert point == pytest.approx(float(expected))
    assert lo <= point <= hi
    assert probability_of_improvement([1.0] * 3, [1.0] * 3, reps=50) == (0.5, 0.5, 0.5)


def _entry(finals: list[float]) -> dict[str, Any]:
    per_seed = {"final": {"per_seed": finals}}
    return {"seed_indices": list(range(len(finals))), "summary": {"task_competence": per_seed}}


def test_the_rank_column_says_whether_the_entry_above_is_ahead() -> None:
    top, same, low = _entry([1.0] * 20), _entry([1.0] * 20), _entry([0.0] * 20)
    assert rank_cells([top, same, low]) == ["1", "2 (tied with 1)", "3 (2 ahead)"]
    assert rank_cells([{"name": "a suite entry"}, {"name": "another"}]) == ["1", "2"]


def test_a_paired_block_compares_every_pair_of_its_systems() -> None:
    from pathlib import Path

    from hgrail_bench.leaderboard.blocks.entries import paired_table
    from hgrail_bench.leaderboard.blocks.parse import Block

    def entry(system: str, finals: list[float]) -> dict[str, Any]:
        by_seed = {str(k): v for k, v in enumerate(finals)}
        return {"protocol": "exp1", "name": "reference-exp1", "system": system,
                "task_final_by_seed": by_seed}  # fmt: skip

    entries = [entry("a", [1.0] * 20), entry("b", [0.5] * 20), entry("c", [0.5] * 20)]
    args = {"protocol": "exp1", "systems": "a,b,c"}
    lines = paired_table(Block(Path("x.md"), 1, "paired", args, "", 0, 0, ""), entries)
    rows = [line.split(" | ") for line in lines[2:]]
    assert [(r[0], r[1]) for r in rows] == [("| a", "b"), ("| a", "c"), ("| b", "c")]
    assert [r[6] for r in rows] == ["a ahead", "a ahead", "tied"]
    assert rows[0][3] == "+0.500 [+0.500, +0.500]" and rows[0][7].startswith("1.00 [1.00, 1.00]")


def test_the_probability_of_improvement_ignores_the_order_of_the_seeds() -> None:
    """The same scores listed in another order (a run's records, figures.json) give the same
    interval, not only the same point."""
    from hgrail_bench.analysis.paired import probability_of_improvement

    first = [0.9, 0.3, 0.7, 1.0, 0.5, 0.8]
    second = [0.2, 0.6, 0.4, 0.9, 0.1, 0.3]
    shuffled = probability_of_improvement(first[::-1], second[2:] + second[:2])
    assert probability_of_improvement(first, second) == shuffled
