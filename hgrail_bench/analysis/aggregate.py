"""Statistics across the tasks and seeds of a suite, computed with rliable.

rliable (Agarwal et al., "Deep Reinforcement Learning at the Edge of the Statistical Precipice",
NeurIPS 2021) gives the interquartile mean and the mean over every (seed, task) score with
stratified bootstrap confidence intervals (seeds resampled within each task), performance
profiles (the fraction of runs scoring above each threshold), the probability that one
system's run beats another's on a task, and aggregate curves. Here the scores are competences
in [0, 1], so no normalisation is needed; per-experiment numbers rliable has no equivalent for
(drop, recovery, curriculum readouts) stay in ``metrics.py``.

Deterministic: rliable 1.2.0 draws its bootstrap indices from NumPy's *global* generator
(``np.random.choice`` in ``StratifiedBootstrap.update_indices``), whatever ``random_state``
it is given, so every call here runs under :func:`seeded_global_rng`, which seeds the global
generator and restores its state afterwards.
"""

from __future__ import annotations

import contextlib
import itertools
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..harness.metrics import iqm

#: bootstrap resamples of the aggregate curves and performance profiles (rliable's default
#: for profiles) and of the probability of improvement (a Mann-Whitney U per task per
#: resample); the interval estimates use the config's ``metrics.bootstrap``
CURVE_REPS = 2000
IMPROVEMENT_REPS = 1000
#: thresholds of the performance profiles: competence from 0 to 1
PROFILE_TAUS = np.linspace(0.0, 1.0, 41)
STATISTICS = ("IQM", "mean")


@contextlib.contextmanager
def seeded_global_rng(seed: int) -> Iterator[None]:
    """Seed NumPy's global generator (which rliable's bootstrap draws from) for the block,
    then put its state back. (rliable's ``random_state`` goes to arch, which does not draw the
    indices and warns that the argument is deprecated, so it is not passed.)"""
    saved = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(saved)


@dataclass(frozen=True)
class Interval:
    """A point estimate with its 95% stratified-bootstrap interval."""

    point: float
    lo: float
    hi: float

    def as_dict(self) -> dict[str, Any]:
        return {"value": self.point, "ci95": [self.lo, self.hi]}


@dataclass(frozen=True)
class Scores:
    """Per-seed scores of several systems on the same tasks.

    :param matrices: system -> ``(seeds, tasks)`` array (rliable's layout).
    :param tasks: the tasks, in the columns' order.
    :param seeds: seeds per task (the fewest any task has: rliable needs a full matrix).
    """

    matrices: dict[str, np.ndarray]
    tasks: list[str]
    seeds: int


def score_matrices(
    per_seed: Mapping[str, Mapping[str, Sequence[float | None]]], tasks: Sequence[str]
) -> Scores:
    """Stack per-seed scores into rliable's ``(seeds, tasks)`` matrices.

    :param per_seed: system -> task -> one score per seed (seed order); a system missing a
        task is left out (it cannot be compared across the suite), and ``None`` scores are
        not allowed.
    :param tasks: the tasks to use, in order.
    """
    systems = [s for s, by_task in per_seed.items() if all(t in by_task for t in tasks)]
    if not systems or not tasks:
        return Scores({}, list(tasks), 0)
    seeds = min(len(per_seed[s][t]) for s in systems for t in tasks)
    matrices = {
        # float(None) raises: None scores are not allowed (see per_seed above).
        s: np.array([[float(v) for v in per_seed[s][t][:seeds]] for t in tasks]).T  # type: ignore[arg-type]
        for s in systems
    }
    return Scores(matrices, list(tasks), seeds)


def _iqm_and_mean(scores: np.ndarray) -> np.ndarray:
    """rliable's ``aggregate_iqm`` and ``aggregate_mean`` (the mean over tasks of the per-task
    means), computed as they are, to the bit."""
    return np.array([iqm(scores), np.mean(np.mean(scores, axis=0))])


def interval_estimates(
    scores: Mapping[str, np.ndarray], reps: int, seed: int = 0
) -> dict[str, dict[str, Interval]]:
    """IQM and mean over every (seed, task) score, with stratified-bootstrap 95% intervals.

    Each system's resamples are drawn under its own seeded generator, so its interval does not
    depend on which other systems are estimated with it (a suite report and a leaderboard
    entry of the same records agree).

    :return: system -> ``{"IQM": Interval, "mean": Interval}``.
    """
    # rliable (scipy, arch) is slow to import: only where intervals are computed
    from rliable import library

    out = {}
    for system, matrix in scores.items():
        with seeded_global_rng(seed):
            points, cis = library.get_interval_estimates({system: matrix}, _iqm_and_mean, reps=reps)
        out[system] = {
            name: Interval(
                float(points[system][i]), float(cis[system][0, i]), float(cis[system][1, i])
            )
            for i, name in enumerate(STATISTICS)
        }
    return out


def probability_of_improvement(
    scores: Mapping[str, np.ndarray], order: Sequence[str], reps: int, seed: int = 0
) -> dict[tuple[str, str], Interval]:
    """P(X > Y): the probability that a run of X scores above a run of Y on a task (ties count
    half), averaged over tasks, with a stratified independent-bootstrap interval; for every
    pair X before Y in ``order``.

    :return: (X, Y) -> Interval.
    """
    # rliable (scipy, arch) is slow to import: only where intervals are computed
    from rliable import library, metrics

    pairs = [(x, y) for x, y in itertools.combinations(order, 2) if x in scores and y in scores]
    if not pairs:
        return {}
    data = {f"{x},{y}": (scores[x], scores[y]) for x, y in pairs}
    with seeded_global_rng(seed):
        points, cis = library.get_interval_estimates(
            data, metrics.probability_of_improvement, reps=reps
        )
    out = {}
    for x, y in pairs:
        lo, hi = np.asarray(cis[f"{x},{y}"], dtype=float).ravel()
        out[(x, y)] = Interval(float(points[f"{x},{y}"]), float(lo), float(hi))
    return out


def performance_profiles(
    scores: Mapping[str, np.ndarray], reps: int, seed: int = 0
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Score distributions: the fraction of (seed, task) runs with a score above each of
    :data:`PROFILE_TAUS`, with stratified-bootstrap 95% bands.

    :return: ``(profiles, bands)``: system -> array over the thresholds, and system ->
        ``(2, thresholds)`` lower and upper bounds.
    """
    # rliable (scipy, arch) is slow to import: only where intervals are computed
    from rliable import library

    if not scores:
        return {}, {}
    with seeded_global_rng(seed):
        return library.create_performance_profile(dict(scores), PROFILE_TAUS, reps=reps)


def _iqm_per_point(curves: np.ndarray) -> np.ndarray:
    """IQM over (seed, task) at each point of ``(seeds, tasks, points)`` curves (what
    ``rliable.metrics.aggregate_iqm`` computes, for all points in one call)."""
    # scipy is slow to import: only here
    from scipy.stats import trim_mean

    return trim_mean(curves.reshape(-1, curves.shape[-1]), 0.25, axis=0)


def aggregate_curves(
    curves: Mapping[str, np.ndarray], reps: int, seed: int = 0
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The IQM over (seed, task) at each evaluation, with stratified-bootstrap 95% bands
    (rliable's sample-efficiency curves).

    :param curves: system -> ``(seeds, tasks, points)`` array.
    :return: ``(iqm, bands)``: system -> array over the points, and ``(2, points)`` bounds.
    """
    # rliable (scipy, arch) is slow to import: only where intervals are computed
    from rliable import library

    if not curves:
        return {}, {}
    with seeded_global_rng(seed):
        return library.get_interval_estimates(dict(curves), _iqm_per_point, reps=reps)


def depth_scores(
    per_seed_by_depth: Mapping[str, Mapping[str, Mapping[str, Sequence[float]]]],
    tasks: Sequence[str],
) -> dict[str, Scores]:
    """Per depth, the scores of the tasks whose graphs have goals of that depth (for every
    system).

    :param per_seed_by_depth: system -> task -> depth (``"0"``, ...) -> per-seed scores.
    :return: depth -> :class:`Scores` over the tasks that have it.
    """
    depths = sorted(
        {d for by_task in per_seed_by_depth.values() for v in by_task.values() for d in v},
        key=int,
    )
    out: dict[str, Scores] = {}
    for depth in depths:
        having = [
            t
            for t in tasks
            if all(depth in by_task.get(t, {}) for by_task in per_seed_by_depth.values())
        ]
        per_seed = {
            s: {t: by_task[t][depth] for t in having} for s, by_task in per_seed_by_depth.items()
        }
        out[depth] = score_matrices(per_seed, having)
    return out
