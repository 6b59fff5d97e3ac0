"""From raw per-seed records to the benchmark's numbers (NumPy only, pure functions).

One seed's curve (competence at each evaluation epoch) becomes a handful of numbers by
:func:`curve_metrics`; the per-seed numbers of a system become a mean, a 95% bootstrap
confidence interval and an interquartile mean by :func:`aggregate`; :func:`summarize` does both
for every curve of every system of a run (the ``systems`` part of ``summary.json``).

Every metric is recomputed from the 0/1 per-goal outcomes in the records, never from the
means stored beside them, so that a leaderboard submission cannot state its own numbers.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple, cast

import numpy as np

from ..agents.curriculum import edge_scores, executed_ancestors
from ..envs.graphs import depths
from .config import RunConfig
from .survival import time_to_event

# Means of 0/1 outcomes such as 0.9 are not exact in binary; compare with a small tolerance
# so that 9 successes out of 10 count as reaching a 0.9 threshold.
_TOL = 1e-9

# The window after a schedule change in which the drop is measured (epochs): the first five
# evaluations at the protocol's eval_every of 10. A constant, not a config field, so that
# every stored config keeps its hash.
DROP_WINDOW = 50


class Curve(NamedTuple):
    """One seed's learning curve, as a metric's ``compute`` reads it (:func:`curve_metrics`'s
    arguments)."""

    #: the evaluation epochs, increasing (int64)
    epochs: np.ndarray
    #: the curve at those epochs (float64: a competence or a success fraction in [0, 1])
    values: np.ndarray
    #: the run's length in epochs
    total_epochs: int
    #: the level of ``epochs_to_90`` and of recovery
    threshold: float
    #: the last fraction of the evaluations that ``final`` averages
    final_fraction: float


@dataclass(frozen=True)
class Metric:
    """One metric of a curve, as every table shows it: the run report (``report``,
    ``compare``), the suite report, the leaderboard (Markdown and HTML) and the generated
    results docs all read :data:`METRICS`, so that adding a metric is one entry here, its
    computation included (``compute``).

    :param key: its name in :func:`curve_metrics` and in ``summary.json``.
    :param label: the run report's column header (``to 90%: first hit``).
    :param digits: decimals shown.
    :param leaderboard: the leaderboard's column header after the curve's name
        (``task competence`` + this).
    :param short: the suite report's column header, where it shows there (``None``: not shown).
    :param higher_is_better: the direction a ranking by it sorts.
    :param change: measured at a schedule change (a column only where the schedule changes).
    :param flags: the 0/1 per-seed flags that join its entry as fractions of seeds.
    :param report: a column of the run report's curve tables (``final`` has its own, with IQM).
    :param across_seeds: a statistic of the seeds together (the mean curve's crossing), not a
        per-seed number (not in ``report --per-seed``).
    :param arrival: for a time to an event, the per-seed flag that says the seed arrived (0: it
        is censored at its time); its entry then has the Kaplan-Meier ``survival`` figures
        (:func:`~hgrail_bench.harness.survival.time_to_event`) over every seed with a time.
    :param compute: how one seed's value is computed from its :class:`Curve` (a number, or
        ``None`` where it is undefined), for a metric of the whole curve; :func:`curve_metrics`
        adds it under ``key`` after the built-in ones, which it computes together (they
        share their steps) and which have none.
    """

    key: str
    label: str
    digits: int
    leaderboard: str
    short: str | None = None
    higher_is_better: bool = True
    change: bool = False
    flags: tuple[str, ...] = ()
    report: bool = True
    across_seeds: bool = False
    arrival: str | None = None
    compute: Callable[[Curve], float | None] | None = None

    def sort_key(self, value: float) -> float:
        """``value`` as a sort key that puts the better first (ascending)."""
        return -value if self.higher_is_better else value


#: every metric of a curve, in the order the tables show them
METRICS: tuple[Metric, ...] = (
    Metric("final", "final", 2, ": final [95% CI]", short="final", report=False),
    Metric("auc", "AUC", 2, ": AUC", short="AUC"),
    Metric(
        "epochs_to_90",
        "to 90%: first hit",
        0,
        ", epochs to 90%: first hit, KM median [95% CI] (never; mean to run end)",
        short="epochs to 90%",
        higher_is_better=False,
        flags=("reached",),
        arrival="reached",
    ),
    Metric(
        "epochs_to_90_sustained",
        "to 90%: sustained",
        0,
        ", epochs to 90%: sustained, KM median [95% CI] (never; mean to stretch end)",
        higher_is_better=False,
        flags=("sustained",),
        arrival="sustained",
    ),
    Metric(
        "epochs_to_90_mean_curve",
        "to 90%: mean curve",
        0,
        ", epochs to 90%: mean curve",
        higher_is_better=False,
        across_seeds=True,
    ),
    Metric(
        "drop",
        "drop",
        2,
        f": drop (within {DROP_WINDOW} epochs of the change)",
        short="drop",
        higher_is_better=False,
        change=True,
    ),
    Metric(
        "recovery_epochs",
        "recovery epochs",
        0,
        ": recovery epochs, KM median [95% CI] (never; mean to segment end)",
        short="recovery epochs",
        higher_is_better=False,
        change=True,
        flags=("level_before", "fell", "recovered"),
        arrival="recovered",
    ),
)
METRIC = {metric.key: metric for metric in METRICS}

#: the curves every seed is scored on: the summary's key -> what the tables call it
CURVES = {
    "task_competence": "task competence",
    "skill_competence": "skill competence",
    "train_success": "training success",
}

# 0/1 per-seed flags that join the entry of the metric they qualify as a fraction of seeds
# (``recovered`` as a fraction of the seeds that fell).
_FLAGS = {flag: metric.key for metric in METRICS for flag in metric.flags}


def _first_at_or_above(values: np.ndarray, threshold: float) -> int | None:
    hits = np.flatnonzero(values >= threshold - _TOL)
    return int(hits[0]) if hits.size else None


def _first_sustained(values: np.ndarray, threshold: float) -> int | None:
    """The first index from which every value is at or above ``threshold``."""
    below = np.flatnonzero(values < threshold - _TOL)
    start = int(below[-1]) + 1 if below.size else 0
    return start if start < values.size else None


def _change_metrics(
    x: np.ndarray,
    y: np.ndarray,
    measured: np.ndarray,
    change: int,
    end: int,
    last_segment: bool,
    threshold: float,
    drop_window: int,
) -> dict[str, float | None] | None:
    """Drop and recovery at one change (see :func:`curve_metrics`); ``None`` when nothing
    was measured on one side of it."""
    before = np.flatnonzero(measured < change)
    # The last segment runs to the end, final evaluation (at epoch total_epochs) included.
    inside = np.ones(measured.size, dtype=bool) if last_segment else measured < end
    after = np.flatnonzero((measured >= change) & inside)
    window = after[measured[after] < change + drop_window]
    if before.size == 0 or window.size == 0:
        return None
    level = float(y[before[-1]])
    at_level = level >= threshold - _TOL
    below = np.flatnonzero(y[window] < threshold - _TOL)
    fell = at_level and below.size > 0
    out: dict[str, float | None] = {
        "drop": level - float(y[window].min()),
        "level_before": float(at_level),
        "fell": float(fell),
        # at the level and did not fall: back at once; not at the level: nothing to recover
        "recovery_epochs": 0.0 if at_level else None,
        "recovered": None,
    }
    if fell:
        rest = after[after > window[below[0]]]  # after the first evaluation below the level
        back = _first_at_or_above(y[rest], threshold)
        out["recovered"] = float(back is not None)
        out["recovery_epochs"] = float((x[rest[back]] if back is not None else end) - change)
    return out


def final_count(evaluations: int, final_fraction: float) -> int:
    """How many of the last evaluations ``final`` averages (at least one)."""
    return max(1, math.floor(final_fraction * evaluations + 0.5 + _TOL))


def curve_metrics(
    epochs: Sequence[int],
    values: Sequence[float],
    total_epochs: int,
    change_epochs: Sequence[int] = (),
    threshold: float = 0.9,
    final_fraction: float = 0.1,
    *,
    measured_epochs: Sequence[int] | None = None,
    drop_window: int = DROP_WINDOW,
) -> dict[str, float | None]:
    """The summary numbers of one seed's learning curve.

    The curve is ``values[i]`` measured at evaluation epoch ``epochs[i]`` (increasing; epoch e
    means after e training epochs).

    - ``final``: mean of the last ``final_fraction`` of the evaluations, rounded to the
      nearest count and at least one (51 evaluations, 0.1 -> the last 5). It is always the end
      of the whole run, whatever the schedule.
    - ``auc``: mean of the curve over its evaluations (equally spaced in the protocol, so this
      is the normalised area under the curve).
    - ``epochs_to_90`` (*first hit*): the first evaluation epoch with value ≥ ``threshold``; a
      curve that never gets there counts as ``total_epochs`` (censored there), and
      ``reached`` is 1 or 0.
    - ``epochs_to_90_sustained``: the first evaluation epoch from which every evaluation up to
      the end of the first stretch (the first schedule change, or the end of the run) is
      ≥ ``threshold``; a curve whose last evaluation of the stretch is below counts as the
      stretch's end (censored there), and ``sustained`` is 1 or 0. A level first held at the
      stretch's last evaluation counts: the definition cannot see beyond the stretch.

    For each schedule change ``c`` (a new graph or buttons moved; changes at or after
    ``total_epochs`` are ignored), the curve after ``c`` is the points measured at epoch ≥ c
    and before the next change (or the end). A point's "measured" epoch is the epoch whose
    world it measured: an evaluation at epoch c already runs in the new world (the protocol
    evaluates on the graph and button positions in force at c),
    so by default it is the point's own epoch; a training-success block ending at e measured
    epoch e - 1 (pass ``measured_epochs``). The *window* is the points measured in
    ``[c, c + drop_window)``.

    - ``drop``: the value of the last point before the change minus the minimum over the
      window. Positive when the change hurt; negative if the new graph is easier.
    - ``level_before``: 1 if the last point before the change is ≥ ``threshold``.
    - ``fell``: 1 if ``level_before`` and some point of the window is below ``threshold``.
    - ``recovery_epochs``: for a curve that fell, e - c, where e is the epoch of the
      first point after the first one below ``threshold`` in the window whose value is
      ≥ ``threshold``; a curve that never gets back before the next change (or the end)
      counts as that remaining span, with ``recovered`` 0 (censored there). 0 for a curve at
      the level that did not fall (``recovered`` ``None``: it had nothing to get back to);
      ``None`` (with ``recovered``) for a curve that was not at the level to drop from.

    The first change gives ``drop``, ``level_before``, ``fell``, ``recovery_epochs`` and
    ``recovered``; with several changes each change c also gives them suffixed ``@c``.

    Then every metric of :data:`METRICS` with a ``compute``, computed from the curve.

    :param epochs: evaluation epochs, increasing.
    :param values: the curve at those epochs (competence or success fraction in [0, 1]).
    :param total_epochs: the run's length in epochs.
    :param change_epochs: epochs at which the world changes (a new graph, buttons moved).
    :param threshold: the level for ``epochs_to_90`` and recovery.
    :param final_fraction: the last fraction of evaluations that ``final`` averages.
    :param measured_epochs: the epoch whose graph each point measured (default ``epochs``).
    :param drop_window: epochs after a change in which the drop is measured.
    :return: a flat ``{name: number or None}`` dict.
    """
    x = np.asarray(epochs, dtype=np.int64)
    y = np.asarray(values, dtype=np.float64)
    if x.ndim != 1 or x.shape != y.shape or x.size == 0:
        raise ValueError("epochs and values must be non-empty 1-D sequences of one length")
    measured = x if measured_epochs is None else np.asarray(measured_epochs, dtype=np.int64)

    count = final_count(y.size, final_fraction)
    first = _first_at_or_above(y, threshold)
    changes = sorted(c for c in change_epochs if 0 < c < total_epochs)
    stretch_end = changes[0] if changes else total_epochs
    stretch = np.flatnonzero(measured < stretch_end) if changes else np.arange(y.size)
    held = _first_sustained(y[stretch], threshold) if stretch.size else None
    out: dict[str, float | None] = {
        "final": float(y[-count:].mean()),
        "auc": float(y.mean()),
        "epochs_to_90": float(total_epochs if first is None else x[first]),
        "reached": float(first is not None),
        "epochs_to_90_sustained": float(stretch_end if held is None else x[stretch[held]]),
        "sustained": float(held is not None),
    }
    for i, c in enumerate(changes):
        last = i + 1 == len(changes)
        end = total_epochs if last else changes[i + 1]
        found = _change_metrics(x, y, measured, c, end, last, threshold, drop_window)
        if found is None:
            continue  # nothing measured on one side of this change: no drop to speak of
        suffixes = [""] if len(changes) == 1 else [f"@{c}"] + ([""] if i == 0 else [])
        for suffix in suffixes:
            out.update({f"{key}{suffix}": value for key, value in found.items()})
    curve = Curve(x, y, total_epochs, threshold, final_fraction)
    out.update({m.key: m.compute(curve) for m in METRICS if m.compute is not None})
    return out


def mean_curve_crossing(
    epochs: Sequence[int],
    curves: Sequence[Sequence[float]],
    total_epochs: int,
    threshold: float = 0.9,
    n_boot: int = 10000,
    seed: int = 0,
) -> dict[str, Any]:
    """The across-seed statistic the paper reads off its plots: the first evaluation epoch at
    which the *mean curve over seeds* is ≥ ``threshold`` (``total_epochs`` if never, with
    ``reached`` 0), with a 95% percentile-bootstrap interval from resampling the seeds
    (``numpy.random.default_rng(seed)``, ``n_boot`` resamples, every point of a resample
    from the same seeds). It is not the mean of per-seed first hits: a mean curve crosses
    once enough seeds are up, not when the average seed is.

    :param epochs: the evaluation epochs every seed shares.
    :param curves: one curve per seed at those epochs.
    :return: ``{"value", "ci95": [lo, hi], "reached"}``.
    """
    x = np.asarray(epochs, dtype=np.int64)
    y = np.asarray(curves, dtype=np.float64)
    if y.ndim != 2 or y.shape[1] != x.size or y.shape[0] == 0:
        raise ValueError("curves must be one row per seed over the shared epochs")

    def crossing(mean: np.ndarray) -> np.ndarray:
        hit = mean >= threshold - _TOL
        first = np.where(hit.any(axis=-1), x[hit.argmax(axis=-1)], total_epochs)
        return first.astype(np.float64)

    mean = y.mean(axis=0)
    value = float(crossing(mean))
    rng = np.random.default_rng(seed)
    boot = np.empty(n_boot)
    chunk = max(1, 2_000_000 // y.size)
    for start in range(0, n_boot, chunk):
        stop = min(n_boot, start + chunk)
        rows = rng.integers(0, y.shape[0], (stop - start, y.shape[0]))
        boot[start:stop] = crossing(y[rows].mean(axis=1))
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return {
        "value": value,
        "ci95": [min(float(lo), value), max(float(hi), value)],
        "reached": float(bool((mean >= threshold - _TOL).any())),
    }


def iqm(values: Sequence[float] | np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50% after sorting, cutting
    ``floor(0.25 n)`` values from each end. This is ``scipy.stats.trim_mean(x, 0.25)``, which
    is what rliable reports as IQM (whole values trimmed, no fractional weights), by scipy's
    own operations (a partition, then the mean), so the two agree to the bit; without scipy's
    argument handling, which costs several times the arithmetic on one bootstrap resample."""
    x = np.ravel(np.asarray(values, dtype=np.float64))
    cut = int(0.25 * x.size)
    return float(np.mean(np.partition(x, (cut, x.size - cut - 1))[cut : x.size - cut]))


_RESAMPLE_CHUNK = 2_000_000  # indices drawn at once (16 MB)


@functools.lru_cache(maxsize=16)
def _resample_indices(size: int, n_boot: int, seed: int) -> np.ndarray:
    """The bootstrap's resampled seed indices, the same draw for every metric with as many
    seeds (drawing them was about half of a leaderboard rebuild's bootstrap)."""
    indices = np.random.default_rng(seed).integers(0, size, (n_boot, size))
    indices.flags.writeable = False
    return indices


def aggregate(per_seed: Sequence[float], n_boot: int = 10000, seed: int = 0) -> dict[str, Any]:
    """Mean, 95% percentile-bootstrap confidence interval and IQM across seeds.

    The bootstrap resamples the seeds with replacement ``n_boot`` times from
    ``numpy.random.default_rng(seed)`` (so the interval is reproducible) and takes the 2.5th
    and 97.5th percentiles of the resampled means. With one seed the interval is that value.

    :param per_seed: one number per seed.
    :param n_boot: bootstrap resamples.
    :param seed: the generator's seed.
    :return: ``{"mean", "ci95": [lo, hi], "iqm", "per_seed": [...]}``.
    """
    x = np.asarray(per_seed, dtype=np.float64)
    if x.ndim != 1 or x.size == 0:
        raise ValueError("aggregate needs a non-empty list of per-seed values")
    means = np.empty(n_boot)
    if n_boot * x.size <= _RESAMPLE_CHUNK:
        means[:] = x[_resample_indices(x.size, n_boot, seed)].mean(axis=1)
    else:
        rng = np.random.default_rng(seed)
        # In chunks: 10000 x 20 seeds is small, but a large n_boot x seeds need not be.
        chunk = max(1, _RESAMPLE_CHUNK // x.size)
        for start in range(0, n_boot, chunk):
            stop = min(n_boot, start + chunk)
            means[start:stop] = x[rng.integers(0, x.size, (stop - start, x.size))].mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    mean = float(x.mean())
    # Rounding can put a constant's percentile a hair off the constant itself.
    lo, hi = min(float(lo), mean), max(float(hi), mean)
    return {
        "mean": mean,
        "ci95": [lo, hi],
        "iqm": iqm(x),
        "per_seed": [float(v) for v in x],
    }


def aggregate_metrics(
    per_seed: Sequence[Mapping[str, float | None]], n_boot: int = 10000, seed: int = 0
) -> dict[str, dict[str, Any]]:
    """Aggregate a list of :func:`curve_metrics` dicts (one per seed) metric by metric.

    The 0/1 flags join the entry of the metric they qualify as a fraction of seeds:
    ``reached`` in ``epochs_to_90``, ``sustained`` in ``epochs_to_90_sustained``,
    ``level_before`` and ``fell`` in ``recovery_epochs`` (and ``...@c``). A metric that is
    ``None`` for some seeds (``recovery_epochs`` of seeds not at the level before the change)
    is aggregated over the others, its ``per_seed`` keeping ``None``; ``recovered`` is the
    fraction of the seeds that fell. With no such seed the entry holds only ``per_seed`` and
    the flags.

    A time to an event (a metric with an ``arrival`` flag: the epochs to 90% and the recovery)
    also gets ``survival``, the Kaplan-Meier figures over every seed with a time
    (:func:`~hgrail_bench.harness.survival.time_to_event`), a seed whose flag is 0 censored at
    its time (a recovery's ``recovered`` is ``None`` for a seed that did not fall: it arrived
    at 0). Censoring happens only at the end of the run (or stretch, or segment), so the
    entry's ``mean`` is the restricted mean and its ``ci95`` that mean's bootstrap interval.
    """
    out: dict[str, dict[str, Any]] = {}
    for key in per_seed[0]:
        name, at, change = key.partition("@")
        if name in _FLAGS:
            continue
        values = [m[key] for m in per_seed]
        known = [v for v in values if v is not None]
        out[key] = aggregate(known, n_boot, seed) if known else {}
        out[key]["per_seed"] = values
        metric = METRIC.get(name)
        if known and metric is not None and metric.arrival is not None:
            flag = metric.arrival + at + change
            arrived = [m.get(flag) != 0.0 for m in per_seed if m[key] is not None]
            out[key]["survival"] = time_to_event(known, arrived)
    for key in per_seed[0]:
        flag, at, change = key.partition("@")
        if flag in _FLAGS:
            known = [cast(float, m[key]) for m in per_seed if m[key] is not None]
            if known:
                out[_FLAGS[flag] + at + change][flag] = float(np.mean(known))
    return out


def train_success_curve(
    records: Mapping[str, Any], eval_epochs: Sequence[int]
) -> tuple[list[int], list[float], list[int]]:
    """One seed's training success placed at the evaluation epochs.

    Each epoch's value is the fraction of its K trials whose executed goal lit up; the point
    at evaluation epoch e > 0 is the mean over the epochs since the previous evaluation
    (``[prev, e)``, eval_every epochs in the protocol). There is no point at epoch 0 (no
    training yet).

    :return: ``(epochs, values, measured_epochs)``; a block's measured epoch is its last
        epoch, e - 1, for placing schedule changes.
    """
    per_epoch = np.array([np.mean(trials) for trials in records["train"]["success"]])
    epochs, values, measured = [], [], []
    previous = 0
    for e in eval_epochs:
        if e <= previous or e > per_epoch.size:
            continue
        epochs.append(int(e))
        values.append(float(per_epoch[previous:e].mean()))
        measured.append(int(e) - 1)
        previous = e
    return epochs, values, measured


def eval_curve(records: Mapping[str, Any], key: str, goal: int | None = None) -> list[float]:
    """One seed's evaluation curve, recomputed from the per-goal 0/1 outcomes.

    :param key: ``"task"`` or ``"skill"``.
    :param goal: a goal's index for that goal's curve, or ``None`` for the mean over goals.
    """
    rows = [np.asarray(evaluation[key], dtype=np.float64) for evaluation in records["evals"]]
    return [float(r.mean() if goal is None else r[goal]) for r in rows]


def depth_curves(
    config: RunConfig, records: Mapping[str, Any], key: str
) -> dict[int, tuple[list[int], list[float]]]:
    """One seed's competence by depth: for each depth d, the mean over the goals of depth d in
    the graph in force at each evaluation (``envs.graphs.depths``: the length of a goal's
    longest precondition chain), at the evaluations whose graph has a goal of that depth.

    :param key: ``"task"`` or ``"skill"``.
    :return: depth -> (evaluation epochs, values).
    """
    schedule = config.task().schedule
    curves: dict[int, tuple[list[int], list[float]]] = {}
    for evaluation in records["evals"]:
        epoch = int(evaluation["epoch"])
        outcomes = np.asarray(evaluation[key], dtype=np.float64)
        goal_depths = np.asarray(depths(schedule.graph_at(epoch)))
        for d in np.unique(goal_depths):
            x, y = curves.setdefault(int(d), ([], []))
            x.append(epoch)
            y.append(float(outcomes[goal_depths == d].mean()))
    return dict(sorted(curves.items()))


def scalar_curve_names(records: Sequence[Mapping[str, Any]]) -> list[str]:
    """Scalar names starting with ``curriculum_`` present at every evaluation of every seed."""
    common: set[str] | None = None
    for seed_records in records:
        for evaluation in seed_records["evals"]:
            names = {k for k in evaluation.get("scalars", {}) if k.startswith("curriculum_")}
            common = names if common is None else common & names
    return sorted(common or ())


#: the key of an aggregate whose figure is undefined; its value says why
UNDEFINED = "undefined"


def executed_curriculum_curves(
    config: RunConfig, records: Mapping[str, Any]
) -> dict[str, list[float]] | None:
    """One seed's executed-curriculum precision and recall at each evaluation: the chains of
    its task-competence trials (``task_lit_order``) scored against the transitive closure of
    the graph in force at that evaluation (:func:`~hgrail_bench.agents.curriculum.
    executed_ancestors`, :func:`~hgrail_bench.agents.curriculum.edge_scores`), and ``executed``:
    1 where the chains implied any edge, 0 where nothing was executed (precision is then 1 by
    convention). ``None`` for records made before evaluations kept their chains.
    """
    evals = records["evals"]
    if not evals or any("task_lit_order" not in e for e in evals):
        return None
    schedule = config.task().schedule
    n = len(records["buttons"])
    curves: dict[str, list[float]] = {"precision": [], "recall": [], "executed": []}
    for evaluation in evals:
        implied = executed_ancestors(evaluation["task_lit_order"], n)
        precision, recall = edge_scores(implied, schedule.graph_at(evaluation["epoch"]).ancestors())
        curves["precision"].append(precision)
        curves["recall"].append(recall)
        curves["executed"].append(float(implied.any()))  # 0: precision is 1 by convention
    return curves


def seed_metrics(config: RunConfig, records: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """One seed's :func:`curve_metrics` of each curve (:data:`CURVES`), as
    :func:`summarize` computes them before aggregating over seeds."""
    metrics = config.metrics
    total = config.protocol.epochs
    changes = config.task().schedule.change_epochs
    x = [int(e["epoch"]) for e in records["evals"]]
    curves = {
        "task_competence": (x, eval_curve(records, "task"), None),
        "skill_competence": (x, eval_curve(records, "skill"), None),
        "train_success": train_success_curve(records, x),
    }
    return {
        name: curve_metrics(
            x, y, total, changes, metrics.threshold, metrics.final_fraction, measured_epochs=m
        )
        for name, (x, y, m) in curves.items()
    }


def _mark_undefined_precision(
    out: dict[str, Any], executed: Sequence[Mapping[str, list[float]]], final_fraction: float
) -> None:
    """A system that never sequences executes no chain: its executed precision, 1 by
    convention (nothing implied, nothing wrong), is undefined, not perfect. Marked
    (:data:`UNDEFINED`) where no seed executed anything in the evaluations that ``final``
    averages; the numbers stay as they were."""
    window = [c["executed"][-final_count(len(c["executed"]), final_fraction) :] for c in executed]
    if not any(any(w) for w in window):
        for agg in out["curriculum_executed_precision"].values():
            agg[UNDEFINED] = "nothing executed"


def _system_summary(config: RunConfig, records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    metrics = config.metrics
    total = config.protocol.epochs
    changes = config.task().schedule.change_epochs

    def summarize_curves(
        curves: Sequence[tuple[Sequence[int], Sequence[float], Any]], crossing: bool = True
    ) -> Any:
        per_seed = [
            curve_metrics(
                x, y, total, changes, metrics.threshold, metrics.final_fraction, measured_epochs=m
            )
            for x, y, m in curves
        ]
        out = aggregate_metrics(per_seed, metrics.bootstrap)
        if not crossing:
            return out
        # Seeds of one protocol share their evaluation epochs; cut to the shortest defensively.
        size = min(len(x) for x, _, _ in curves)
        out["epochs_to_90_mean_curve"] = mean_curve_crossing(
            curves[0][0][:size],
            [y[:size] for _, y, _ in curves],
            total,
            metrics.threshold,
            metrics.bootstrap,
        )
        return out

    def scalar_summary(curves: Sequence[tuple[Sequence[int], Sequence[float], Any]]) -> Any:
        full = summarize_curves(curves, crossing=False)
        return {k: v for k, v in full.items() if k in ("final", "auc", "epochs_to_90")}

    epochs = [[int(e["epoch"]) for e in r["evals"]] for r in records]
    out: dict[str, Any] = {}
    for name, key in (("task_competence", "task"), ("skill_competence", "skill")):
        out[name] = summarize_curves(
            [(x, eval_curve(r, key), None) for x, r in zip(epochs, records, strict=True)]
        )
    out["train_success"] = summarize_curves(
        [train_success_curve(r, x) for x, r in zip(epochs, records, strict=True)]
    )
    out["per_goal"] = {}
    for name, key in (("skill_competence", "skill"), ("task_competence", "task")):
        per_goal = {}
        for g, button in enumerate(records[0]["buttons"]):
            full = summarize_curves(
                [(x, eval_curve(r, key, g), None) for x, r in zip(epochs, records, strict=True)],
                crossing=False,
            )
            per_goal[button] = {k: full[k] for k in ("epochs_to_90", "final")}
        out["per_goal"][name] = per_goal
    out["by_depth"] = {}
    for name, key in (("task_competence", "task"), ("skill_competence", "skill")):
        curves = [depth_curves(config, r, key) for r in records]
        by_depth = {}
        for d in sorted({d for c in curves for d in c}):
            by_depth[str(d)] = scalar_summary([(*c[d], None) for c in curves if d in c])
        out["by_depth"][name] = by_depth
    for scalar in scalar_curve_names(records):
        out[scalar] = scalar_summary(
            [
                (x, [e["scalars"][scalar] for e in r["evals"]], None)
                for x, r in zip(epochs, records, strict=True)
            ]
        )
    executed = [executed_curriculum_curves(config, r) for r in records]
    if all(curves is not None for curves in executed):
        for part in ("precision", "recall"):
            out[f"curriculum_executed_{part}"] = scalar_summary(
                [(x, c[part], None) for x, c in zip(epochs, executed, strict=True) if c]
            )
        _mark_undefined_precision(out, [c for c in executed if c], metrics.final_fraction)
    out["seeds"] = len(records)
    return out


def summarize(
    config: RunConfig, records_by_system: Mapping[str, Sequence[Mapping[str, Any]]]
) -> dict[str, Any]:
    """The ``systems`` part of ``summary.json``: every metric of every system, from raw records.

    For each system: ``task_competence``, ``skill_competence`` and ``train_success`` map
    ``final``, ``auc``, ``epochs_to_90`` (first hit), ``epochs_to_90_sustained`` (and
    ``drop``, ``recovery_epochs`` when the schedule changes) to :func:`aggregate` dicts
    (:func:`aggregate_metrics`), and ``epochs_to_90_mean_curve`` to the across-seed
    :func:`mean_curve_crossing`. Training success is the per-epoch fraction of trials
    that succeeded, averaged over the blocks of epochs between evaluations so that it sits at
    the evaluation epochs (see :func:`train_success_curve`). ``per_goal`` gives, for skill and
    task competence, each goal's ``epochs_to_90`` and ``final`` (which goal is slowest);
    ``by_depth`` gives, for skill and task competence, each depth's ``final``, ``auc`` and
    ``epochs_to_90`` (keys ``"0"``, ``"1"``, ...; :func:`depth_curves`, the graph in force at
    each evaluation); each
    ``curriculum_*`` scalar of the evaluations is summarised like a curve (``final``, ``auc``,
    ``epochs_to_90``), and so are ``curriculum_executed_precision`` and ``_recall``
    (:func:`executed_curriculum_curves`) where the records keep their chains; ``seeds`` is
    the number of seeds.

    :param config: the run's config (protocol, schedule and metric settings).
    :param records_by_system: system name -> its seeds' raw records.
    """
    return {
        system: _system_summary(config, records)
        for system, records in records_by_system.items()
        if records
    }
