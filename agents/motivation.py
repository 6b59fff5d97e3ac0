"""Intrinsic motivation: competence improvement over a window of attempts."""

from __future__ import annotations

from .competence import Competence


def improvement(now: float, past: float, kind: str) -> float:
    """The intrinsic motivation of a competence change from ``past`` to ``now``.

    Paper: "the intrinsic motivation signal determined by the competence improvement
    Delta C^g = C^g(t+t') - C^g(t)" (Romero et al., section 2).

    :param now: competence now.
    :param past: competence a window ago.
    :param kind: ``absolute`` (|Delta C|: a drop after a graph change also motivates) or
        ``positive`` (max(0, Delta C)).
    """
    delta = now - past
    if kind == "absolute":
        return abs(delta)
    if kind == "positive":
        return max(0.0, delta)
    raise ValueError(f"unknown motivation {kind!r} (known: absolute, positive)")


def motivation(competence: Competence, goal: int, kind: str) -> float:
    """The intrinsic motivation of ``goal`` now: its competence change over the window.

    :param competence: the tracked competences.
    :param goal: the goal.
    :param kind: ``absolute`` or ``positive``.
    """
    return improvement(float(competence.value[goal]), competence.past(goal), kind)
