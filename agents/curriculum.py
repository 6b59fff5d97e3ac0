"""Reading the curriculum a system stores or follows, and scoring it against the true graph.

Two readouts: :func:`implied_ancestors` follows the greedy sub-goal policy *assuming* every
sub-goal lights (what the policy would do: hypothetical); :func:`executed_ancestors` reads
what lit, in which order, in the evaluation's own task-competence trials (what happened).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np


def implied_ancestors(next_subgoal: Callable[[int, np.ndarray], int], n: int) -> np.ndarray:
    """The dependency graph a sub-goal policy implies: ``(n, n)`` bool, ``[g, s]`` when the
    policy, asked for ``g`` from a reset world, executes ``s`` before ``g`` (each sub-goal
    assumed to light when executed).

    :param next_subgoal: the greedy policy ``(target, lit) -> goal to execute``.
    :param n: number of goals.
    """
    implied = np.zeros((n, n), dtype=bool)
    for g in range(n):
        lit = np.zeros(n, dtype=bool)
        for _ in range(n):
            s = next_subgoal(g, lit.copy())
            if s == g or lit[s]:
                break  # reached the target, or looping on a lit button
            implied[g, s] = True
            lit[s] = True
    return implied


def edge_scores(implied: np.ndarray, ancestors: np.ndarray) -> tuple[float, float]:
    """Edge precision and recall of ``implied`` against the true ``ancestors`` (the graph's
    transitive closure: everything that must be lit before g). Precision is 1 when nothing
    is implied, recall 1 when the graph has no edges.

    :param implied: ``(n, n)`` bool implied edges.
    :param ancestors: ``(n, n)`` bool true edges.
    """
    hits = float((implied & ancestors).sum())
    precision = hits / implied.sum() if implied.any() else 1.0
    recall = hits / ancestors.sum() if ancestors.any() else 1.0
    return float(precision), float(recall)


def executed_ancestors(lit_orders: Sequence[Sequence[int]], n: int) -> np.ndarray:
    """The dependency graph the evaluation's own chains showed: ``(n, n)`` bool, ``[g, s]``
    when, asked for ``g`` from a reset world, ``s`` lit before ``g`` lit. A press that lit
    nothing, one that came after ``g`` lit, or one made for a ``g`` that never lit implies
    nothing: only what happened before the target lit is a precondition of it.

    :param lit_orders: per target ``g``, the buttons in the order they first lit in the
        task-competence trials for ``g`` (the ``task_lit_order`` of an evaluation record).
    :param n: number of goals.
    """
    implied = np.zeros((n, n), dtype=bool)
    for g, order in enumerate(lit_orders):
        order = list(order)
        if g in order:
            implied[g, order[: order.index(g)]] = True
    return implied
