"""Times to an event over every seed, a seed that never arrived counted as censored.

"Epochs to 90%" and "recovery epochs" are times until something happens (the curve reaches
the level, or gets back to it), and some seeds never see it happen before the run (or the
stretch) ends. Counting such a seed as the run's length makes a mean look faster than it is,
and a bootstrap interval of that mean cannot tell "arrived at 500" from "never arrived".
:func:`time_to_event` keeps them apart: the Kaplan-Meier estimate of the share still waiting
(``scipy.stats.ecdf`` on ``scipy.stats.CensoredData``), its median with the interval of
Brookmeyer and Crowley (from the log-log Greenwood band of the survival function), the share
that never arrived, and the restricted mean, the area under the survival curve up to the
horizon.

Paper: Kaplan and Meier, "Nonparametric estimation from incomplete observations", JASA 1958;
Brookmeyer and Crowley, "A confidence interval for the median survival time", Biometrics 1982;
Royston and Parmar, "Restricted mean survival time", BMC Med. Res. Methodol. 2013.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import stats

# Survival probabilities such as 0.5 from 10 of 20 seeds are not exact in binary.
_TOL = 1e-9


def _first_at_or_below(times: np.ndarray, survival: np.ndarray, level: float) -> float | None:
    """The first time at which ``survival`` is at or below ``level`` (``None``: never)."""
    hits = np.flatnonzero(survival <= level + _TOL)
    return float(times[hits[0]]) if hits.size else None


def time_to_event(
    times: Sequence[float], arrived: Sequence[bool], horizon: float | None = None
) -> dict[str, Any]:
    """Kaplan-Meier figures of one metric's per-seed times.

    :param times: one time per seed: when it arrived, or when it was last seen without
        arriving (the end of the run or of the stretch, where it is censored).
    :param arrived: per seed, whether the event happened at its time.
    :param horizon: the restricted mean's upper limit (default: the largest time, which is the
        run's length whenever a seed is censored, censoring only happening at the end).
    :return: ``{"median", "ci95": [lo, hi], "never", "restricted_mean", "horizon", "seeds"}``:
        the KM median (``None`` when more than half never arrived) and its 95% interval
        (``None`` for a bound the data cannot place), the share of seeds that never arrived,
        the area under the KM survival curve from 0 to ``horizon``, and the number of seeds.
    """
    t = np.asarray(times, dtype=np.float64)
    event = np.asarray(arrived, dtype=bool)
    if t.ndim != 1 or t.shape != event.shape or t.size == 0:
        raise ValueError("times and arrived must be non-empty 1-D sequences of one length")
    tau = float(t.max() if horizon is None else horizon)
    out: dict[str, Any] = {
        "median": None,
        "ci95": [None, None],
        "never": float(1.0 - event.mean()),
        "restricted_mean": tau,
        "horizon": tau,
        "seeds": int(t.size),
    }
    if not event.any():
        return out  # nobody arrived: the curve stays at 1, the mean is the horizon
    fitted = stats.ecdf(stats.CensoredData(uncensored=t[event], right=t[~event])).sf
    at, survival = fitted.quantiles, fitted.probabilities
    with warnings.catch_warnings():
        # The log-log band is undefined where the curve is 1 or 0: the curve itself there.
        warnings.simplefilter("ignore", RuntimeWarning)
        band = fitted.confidence_interval(0.95, method="log-log")
    low = np.where(np.isnan(band.low.probabilities), survival, band.low.probabilities)
    high = np.where(np.isnan(band.high.probabilities), survival, band.high.probabilities)
    # The area under the step curve: 1 until the first time, then each step to the next.
    edges = np.clip(np.concatenate([[0.0], at, [tau]]), 0.0, tau)
    heights = np.concatenate([[1.0], survival])
    out["median"] = _first_at_or_below(at, survival, 0.5)
    out["ci95"] = [_first_at_or_below(at, low, 0.5), _first_at_or_below(at, high, 0.5)]
    out["restricted_mean"] = float(np.sum(heights * np.diff(edges)))
    return out
