"""Reading the curriculum a sub-goal policy stores, and scoring it against the true graph."""

from __future__ import annotations

from collections.abc import Callable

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
