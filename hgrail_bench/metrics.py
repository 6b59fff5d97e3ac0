"""From raw per-seed records to the benchmark's numbers (NumPy only, pure functions).

One seed's curve (competence at each evaluation epoch) becomes a handful of numbers by
:func:`curve_metrics`; the per-seed numbers of a system become a mean, a 95% bootstrap
confidence interval and an interquartile mean by :func:`aggregate`; :func:`summarize` does both
for every curve of every system of a run (the ``systems`` part of ``summary.json``).

Every metric is recomputed from the 0/1 per-goal outcomes in the records, never from the
means stored beside them, so that a leaderboard submission cannot state its own numbers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .config import RunConfig

# Means of 0/1 outcomes such as 0.9 are not exact in binary; compare with a small tolerance
# so that 9 successes out of 10 count as reaching a 0.9 threshold.
_TOL = 1e-9

# 0/1 per-seed flags that aggregate to a fraction inside the entry of the metric they qualify.
_FLAGS = {"reached": "epochs_to_90", "recovered": "recovery_epochs"}


def _first_at_or_above(values: np.ndarray, threshold: float) -> int | None:
    hits = np.flatnonzero(values >= threshold - _TOL)
    return int(hits[0]) if hits.size else None


def curve_metrics(
    epochs: Sequence[int],
    values: Sequence[float],
    total_epochs: int,
    change_epochs: Sequence[int] = (),
    threshold: float = 0.9,
    final_fraction: float = 0.1,
    *,
    measured_epochs: Sequence[int] | None = None,
) -> dict[str, float]:
    """The summary numbers of one seed's learning curve.

    The curve is ``values[i]`` measured at evaluation epoch ``epochs[i]`` (increasing; epoch e
    means after e training epochs).

    - ``final``: mean of the last ``final_fraction`` of the evaluations, rounded to the
      nearest count and at least one (51 evaluations, 0.1 -> the last 5). It is always the end
      of the whole run, whatever the schedule.
    - ``auc``: mean of the curve over its evaluations (equally spaced in the protocol, so this
      is the normalised area under the curve).
    - ``epochs_to_90``: the first evaluation epoch with value ≥ ``threshold``; a curve that
      never gets there counts as ``total_epochs``, and ``reached`` is 1 or 0 accordingly.

    For each schedule change ``c`` (changes at or after ``total_epochs`` are ignored), the
    curve after ``c`` is the points measured at epoch ≥ c and before the next change (or the
    end). A point's "measured" epoch is the epoch whose graph it measured: an evaluation at
    epoch c already runs on the new graph (the protocol evaluates on the graph in force at c),
    so by default it is the point's own epoch; a training-success block ending at e measured
    epoch e - 1 (pass ``measured_epochs``).

    - ``drop``: the value of the last point before the change minus the minimum of the curve
      after it. Positive when the change hurt; it can be negative if the new graph is easier.
    - ``recovery_epochs``: e - c, where e is the epoch of the first point after the change, at
      or after the first post-change minimum, whose value is ≥ ``threshold`` (the evaluation at
      c itself counts: a system unhurt by the change recovers in 0). A curve that never
      recovers before the next change (or the end) counts as that remaining span, with
      ``recovered`` 0.

    The first change gives ``drop``, ``recovery_epochs`` and ``recovered``; with several
    changes each change c also gives ``drop@c``, ``recovery_epochs@c`` and ``recovered@c``.

    :param epochs: evaluation epochs, increasing.
    :param values: the curve at those epochs (competence or success fraction in [0, 1]).
    :param total_epochs: the run's length in epochs.
    :param change_epochs: epochs at which the dependency graph changes.
    :param threshold: the level for ``epochs_to_90`` and recovery.
    :param final_fraction: the last fraction of evaluations that ``final`` averages.
    :param measured_epochs: the epoch whose graph each point measured (default ``epochs``).
    :return: a flat ``{name: number}`` dict.
    """
    x = np.asarray(epochs, dtype=np.int64)
    y = np.asarray(values, dtype=np.float64)
    if x.ndim != 1 or x.shape != y.shape or x.size == 0:
        raise ValueError("epochs and values must be non-empty 1-D sequences of one length")
    measured = x if measured_epochs is None else np.asarray(measured_epochs, dtype=np.int64)

    count = max(1, math.floor(final_fraction * y.size + 0.5 + _TOL))
    first = _first_at_or_above(y, threshold)
    out: dict[str, float] = {
        "final": float(y[-count:].mean()),
        "auc": float(y.mean()),
        "epochs_to_90": float(total_epochs if first is None else x[first]),
        "reached": float(first is not None),
    }

    changes = sorted(c for c in change_epochs if 0 < c < total_epochs)
    for i, c in enumerate(changes):
        end = changes[i + 1] if i + 1 < len(changes) else total_epochs
        before = np.flatnonzero(measured < c)
        # The last segment runs to the end, final evaluation (at epoch total_epochs) included.
        inside = measured < end if end < total_epochs else np.ones(measured.size, dtype=bool)
        after = np.flatnonzero((measured >= c) & inside)
        if before.size == 0 or after.size == 0:
            continue  # nothing measured on one side of this change: no drop to speak of
        segment = y[after]
        low = int(np.argmin(segment))  # first minimum
        drop = float(y[before[-1]] - segment[low])
        back = _first_at_or_above(segment[low:], threshold)
        recovered = back is not None
        recovery = float(x[after[low + back]] - c) if back is not None else float(end - c)
        suffixes = [""] if len(changes) == 1 else [f"@{c}"] + ([""] if i == 0 else [])
        for suffix in suffixes:
            out[f"drop{suffix}"] = drop
            out[f"recovery_epochs{suffix}"] = recovery
            out[f"recovered{suffix}"] = float(recovered)
    return out


def iqm(values: Sequence[float]) -> float:
    """Interquartile mean: the mean of the middle 50% after sorting, cutting
    ``floor(0.25 n)`` values from each end. This is ``scipy.stats.trim_mean(x, 0.25)``, which
    is what rliable reports as IQM (whole values trimmed, no fractional weights)."""
    x = np.sort(np.asarray(values, dtype=np.float64))
    cut = int(0.25 * x.size)
    return float(x[cut : x.size - cut].mean())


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
    rng = np.random.default_rng(seed)
    # Resample in chunks: 10000 x 20 seeds is small, but a large n_boot x seeds need not be.
    means = np.empty(n_boot)
    chunk = max(1, 2_000_000 // x.size)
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
    per_seed: Sequence[Mapping[str, float]], n_boot: int = 10000, seed: int = 0
) -> dict[str, dict[str, Any]]:
    """Aggregate a list of :func:`curve_metrics` dicts (one per seed) metric by metric.

    The 0/1 flags join the entry of the metric they qualify as a fraction of seeds:
    ``reached`` in ``epochs_to_90``, ``recovered`` in ``recovery_epochs`` (and ``recovered@c``
    in ``recovery_epochs@c``).
    """
    keys = [key for key in per_seed[0] if key.split("@")[0] not in _FLAGS]
    out = {key: aggregate([m[key] for m in per_seed], n_boot, seed) for key in keys}
    for key in per_seed[0]:
        flag, at, change = key.partition("@")
        if flag in _FLAGS:
            target = _FLAGS[flag] + at + change
            out[target][flag] = float(np.mean([m[key] for m in per_seed]))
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


def scalar_curve_names(records: Sequence[Mapping[str, Any]]) -> list[str]:
    """Scalar names starting with ``curriculum_`` present at every evaluation of every seed."""
    common: set[str] | None = None
    for seed_records in records:
        for evaluation in seed_records["evals"]:
            names = {k for k in evaluation.get("scalars", {}) if k.startswith("curriculum_")}
            common = names if common is None else common & names
    return sorted(common or ())


def _system_summary(config: RunConfig, records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    metrics = config.metrics
    total = config.protocol.epochs
    changes = config.task().schedule.change_epochs

    def summarize_curves(curves: Sequence[tuple[Sequence[int], Sequence[float], Any]]) -> Any:
        per_seed = [
            curve_metrics(
                x, y, total, changes, metrics.threshold, metrics.final_fraction, measured_epochs=m
            )
            for x, y, m in curves
        ]
        return aggregate_metrics(per_seed, metrics.bootstrap)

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
                [(x, eval_curve(r, key, g), None) for x, r in zip(epochs, records, strict=True)]
            )
            per_goal[button] = {k: full[k] for k in ("epochs_to_90", "final")}
        out["per_goal"][name] = per_goal
    for scalar in scalar_curve_names(records):
        curves = [
            (x, [e["scalars"][scalar] for e in r["evals"]], None)
            for x, r in zip(epochs, records, strict=True)
        ]
        out[scalar] = {
            k: v
            for k, v in summarize_curves(curves).items()
            if k in ("final", "auc", "epochs_to_90")
        }
    out["seeds"] = len(records)
    return out


def summarize(
    config: RunConfig, records_by_system: Mapping[str, Sequence[Mapping[str, Any]]]
) -> dict[str, Any]:
    """The ``systems`` part of ``summary.json``: every metric of every system, from raw records.

    For each system: ``task_competence``, ``skill_competence`` and ``train_success`` map
    ``final``, ``auc``, ``epochs_to_90`` (and ``drop``, ``recovery_epochs`` when the schedule
    changes) to :func:`aggregate` dicts. Training success is the per-epoch fraction of trials
    that succeeded, averaged over the blocks of epochs between evaluations so that it sits at
    the evaluation epochs (see :func:`train_success_curve`). ``per_goal`` gives, for skill and
    task competence, each goal's ``epochs_to_90`` and ``final`` (which goal is slowest); each
    ``curriculum_*`` scalar of the evaluations is summarised like a curve (``final``, ``auc``,
    ``epochs_to_90``); ``seeds`` is the number of seeds.

    :param config: the run's config (protocol, schedule and metric settings).
    :param records_by_system: system name -> its seeds' raw records.
    """
    return {
        system: _system_summary(config, records)
        for system, records in records_by_system.items()
        if records
    }
