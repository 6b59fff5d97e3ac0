"""Paired comparisons of two systems on the seeds they share, Holm-corrected over a family.

Every system of a protocol runs the same seeds (``protocol.unit_seeds``: one
``SeedSequence`` per seed index, the same random numbers for every system), so two systems'
seed k saw the same graph draws and the same evaluation noise. Comparing them seed by seed
removes that shared noise: :func:`compare` takes the per-seed differences of a score (the
final task competence) on the shared seed indices, their mean with a paired percentile
bootstrap interval (the seeds resampled together, :func:`~hgrail_bench.harness.metrics.
aggregate`), and the two-sided Wilcoxon signed-rank test of those differences
(``scipy.stats.wilcoxon``; seeds with a zero difference dropped, as Wilcoxon does). A family
of comparisons (the pairs of one protocol's table, or the neighbours down a ranking) has its
p-values adjusted by Holm's step-down method (:func:`holm`), which keeps the chance of any
false "ahead" in the family at 5%.

Paper: Wilcoxon, "Individual comparisons by ranking methods", Biometrics Bulletin 1945;
Holm, "A simple sequentially rejective multiple test procedure", Scand. J. Stat. 1979.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy import stats

from ..harness.metrics import aggregate

#: the family-wise error rate of a family of comparisons
ALPHA = 0.05
#: what a comparison says of the first system against the second
AHEAD, BEHIND, TIED = "ahead", "behind", "tied"


@dataclass(frozen=True)
class Comparison:
    """The first system minus the second on their shared seeds.

    :param seeds: the shared seed indices compared.
    :param difference: the mean over those seeds of first minus second.
    :param ci95: the paired bootstrap 95% interval of that mean.
    :param p_value: the two-sided Wilcoxon signed-rank p-value (1 when every difference is 0).
    :param adjusted: the p-value after Holm's correction over its family (``p_value`` alone).
    """

    seeds: int
    difference: float
    ci95: tuple[float, float]
    p_value: float
    adjusted: float

    @property
    def verdict(self) -> str:
        """``ahead`` or ``behind`` where the Holm-adjusted p-value is below :data:`ALPHA`,
        else ``tied``."""
        if self.adjusted >= ALPHA or self.difference == 0.0:
            return TIED
        return AHEAD if self.difference > 0 else BEHIND


def compare(
    first: Mapping[int, float], second: Mapping[int, float], n_boot: int = 10000, seed: int = 0
) -> Comparison:
    """Compare two systems' per-seed scores (seed index -> score) on the seeds both have.

    :raises ValueError: when they share no seed.
    """
    shared = sorted(set(first) & set(second))
    if not shared:
        raise ValueError("the two systems share no seed")
    differences = np.array([first[k] - second[k] for k in shared], dtype=np.float64)
    found = aggregate(differences.tolist(), n_boot, seed)
    if np.count_nonzero(differences) == 0:
        p_value = 1.0
    else:
        p_value = float(stats.wilcoxon(differences).pvalue)
    lo, hi = found["ci95"]
    return Comparison(len(shared), found["mean"], (lo, hi), p_value, p_value)


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values, in the order given: the i-th smallest of m
    p-values times (m - i + 1), made non-decreasing along that order and capped at 1."""
    order = np.argsort(p_values, kind="stable")
    m = len(p_values)
    adjusted = np.empty(m)
    running = 0.0
    for rank, index in enumerate(order):
        running = max(running, min(1.0, (m - rank) * float(p_values[index])))
        adjusted[index] = running
    return [float(p) for p in adjusted]


def compare_family(
    pairs: Sequence[tuple[Mapping[int, float], Mapping[int, float]]],
    n_boot: int = 10000,
    seed: int = 0,
) -> list[Comparison]:
    """:func:`compare` for every pair, the p-values Holm-corrected over the pairs together."""
    found = [compare(first, second, n_boot, seed) for first, second in pairs]
    adjusted = holm([c.p_value for c in found])
    return [replace(c, adjusted=a) for c, a in zip(found, adjusted, strict=True)]


def down_the_ranking(
    ranked: Sequence[Mapping[int, float]], n_boot: int = 10000, seed: int = 0
) -> list[Comparison | None]:
    """Each entry of a ranked table against the one above it, ``compare(above, this)``
    (``ahead``: the entry above is ahead of this one on shared seeds), the neighbours'
    comparisons one Holm family; ``None`` for the first entry and for one that shares no seed
    with the entry above."""
    neighbours = [i for i in range(1, len(ranked)) if set(ranked[i - 1]) & set(ranked[i])]
    found = compare_family([(ranked[i - 1], ranked[i]) for i in neighbours], n_boot, seed)
    out: list[Comparison | None] = [None] * len(ranked)
    for i, comparison in zip(neighbours, found, strict=True):
        out[i] = comparison
    return out


def probability_of_improvement(
    first: Sequence[float], second: Sequence[float], reps: int = 2000, seed: int = 0
) -> tuple[float, float, float]:
    """P(X > Y) of one protocol (one task): the chance that a seed of the first system scores
    above a seed of the second (ties count half), rliable's ``probability_of_improvement``
    (Agarwal et al., NeurIPS 2021), with a 95% percentile interval from resampling each
    system's seeds independently, as rliable does, ``reps`` times from
    ``numpy.random.default_rng(seed)``. The resamples are drawn here in one array rather than
    through rliable's loop (which takes about as long per pair as a docs rebuild can spare);
    rliable computes the point.

    :return: ``(point, lo, hi)``.
    """
    # rliable (scipy, arch) is slow to import: only where intervals are computed
    from rliable import metrics

    # sorted: the interval then depends on the scores, not on the order they were read in
    # (a run's records and figures.json list the seeds differently)
    x = np.sort(np.asarray(first, dtype=np.float64))
    y = np.sort(np.asarray(second, dtype=np.float64))
    point = float(metrics.probability_of_improvement(x[:, None], y[:, None]))
    wins = (x[:, None] > y[None, :]) + 0.5 * (x[:, None] == y[None, :])
    rng = np.random.default_rng(seed)
    rows = rng.integers(0, x.size, (reps, x.size))
    columns = rng.integers(0, y.size, (reps, y.size))
    resampled = wins[rows[:, :, None], columns[:, None, :]].mean(axis=(1, 2))
    lo, hi = np.percentile(resampled, [2.5, 97.5])
    return point, min(float(lo), point), max(float(hi), point)


#: the largest sample whose tied signed-rank test SciPy runs as an exact permutation test
#: (2**13 sign patterns, under its default resample count); above it, the normal approximation
EXACT_TIED_LIMIT = 13


def signed_rank_p(differences: np.ndarray) -> float:
    """The two-sided Wilcoxon signed-rank p-value of paired differences, equal to
    ``scipy.stats.wilcoxon(differences).pvalue`` (``tests/test_power.py`` checks) but fast
    for the tied samples that competences (multiples of 1/6) give: where SciPy runs a
    permutation test over every sign pattern (ties or zeros, at most
    :data:`EXACT_TIED_LIMIT` differences), the same null distribution is counted here by a
    sum over the doubled average ranks; otherwise SciPy is asked. Zeros are dropped
    (Wilcoxon's rule), and every difference 0 gives 1."""
    d = np.asarray(differences, dtype=np.float64)
    nonzero = d[d != 0]
    if nonzero.size == 0:
        return 1.0
    tied = nonzero.size < d.size or np.unique(np.abs(nonzero)).size < nonzero.size
    if not tied or d.size > EXACT_TIED_LIMIT:
        return float(stats.wilcoxon(d).pvalue)
    ranks = np.rint(2 * stats.rankdata(np.abs(nonzero))).astype(np.int64)  # half-integers x2
    counts = np.zeros(int(ranks.sum()) + 1)
    counts[0] = 1.0
    for r in ranks:  # each rank is positive or negative with probability 1/2
        counts[r:] += counts[:-r].copy()
    counts /= counts.sum()
    observed = int(ranks[nonzero > 0].sum())
    below, above = counts[: observed + 1].sum(), counts[observed:].sum()
    return float(min(1.0, 2 * min(below, above)))


def power_by_seeds(
    scores: Mapping[str, Mapping[int, float]],
    pairs: Sequence[tuple[str, str]],
    sizes: Sequence[int],
    draws: int = 1000,
    seed: int = 0,
) -> dict[tuple[str, str], dict[int, float]]:
    """The chance that the family of paired comparisons of ``pairs``, run on ``n`` seeds,
    finds each pair's difference in the direction its every shared seed shows: for each
    ``n`` of ``sizes``, ``draws`` subsets of ``n`` of the shared seeds (without replacement,
    the same seeds for every system, so their correlation is kept), every pair's Wilcoxon
    p-value Holm-corrected over the family as :func:`compare_family` does, counted where the
    adjusted p-value is below :data:`ALPHA` and the subset's mean difference has the sign of
    the full one. A subsampling estimate of power (what a study of ``n`` of these seeds
    would conclude), so ``n`` must not exceed the shared seeds.

    :raises ValueError: when a size exceeds the seeds every system shares.
    """
    shared = sorted(set.intersection(*(set(scores[s]) for pair in pairs for s in pair)))
    if any(n > len(shared) or n < 1 for n in sizes):
        raise ValueError(f"sizes must lie in 1..{len(shared)}, the seeds shared by all")
    table = {s: np.array([scores[s][k] for k in shared]) for pair in pairs for s in pair}
    full = [table[a] - table[b] for a, b in pairs]
    signs = [np.sign(d.mean()) for d in full]
    rng = np.random.default_rng(seed)
    cache: dict[tuple[float, ...], float] = {}

    def p_of(d: np.ndarray) -> float:  # the p-value depends on the multiset alone
        key = tuple(np.sort(np.round(d, 12)))
        if key not in cache:
            cache[key] = signed_rank_p(d)
        return cache[key]

    out: dict[tuple[str, str], dict[int, float]] = {pair: {} for pair in pairs}
    for n in sizes:
        found = np.zeros(len(pairs))
        for _ in range(draws):
            rows = rng.choice(len(shared), size=n, replace=False)
            sub = [d[rows] for d in full]
            adjusted = holm([p_of(d) for d in sub])
            for i, (d, p) in enumerate(zip(sub, adjusted, strict=True)):
                found[i] += p < ALPHA and signs[i] != 0 and np.sign(d.mean()) == signs[i]
        for i, pair in enumerate(pairs):
            out[pair][n] = float(found[i] / draws)
    return out
