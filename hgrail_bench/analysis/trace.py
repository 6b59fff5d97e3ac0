"""The goal-selection trace: which goal a system practises when, and which target it pursues.

Read from the raw records alone (``raw/<system>/seed_<kkk>.json``: ``train.goal`` and
``train.target``, one list of K trial values per epoch), so any finished run can be traced
after the fact. The metric is the *share of training trials* whose executed goal (or, in a
second panel, whose target) is each button, over consecutive windows of epochs; with several
seeds, the mean of the seeds' shares (every seed has the same K trials per epoch, so this is
also the pooled share).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..envs.world import BUTTON_RGB
from ..errors import UserError
from ..harness.run_dir import RunDir
from ..harness.storage import safe_filename
from .figures import save_figure
from .formatting import change_noun

#: the two panels: what the protocol recorded per trial, and what it is called on the plot
KEYS = {"goal": "executed goal", "target": "target"}


@dataclass(frozen=True)
class SelectionTrace:
    """Selection shares per window of epochs, for one system.

    :param system: the system's name in the run.
    :param buttons: button names, in observation order (the columns of the shares).
    :param seeds: the seed indices averaged over.
    :param window: epochs per window (the last window may be shorter).
    :param starts: ``(W,)`` first epoch of each window (0-based, as in the records).
    :param ends: ``(W,)`` one past the last epoch of each window.
    :param shares: ``{"goal": (W, n), "target": (W, n)}``, the mean share of trials; the
        ``target`` entry only where some trial's target differs from its executed goal.
    :param changes: epochs at which the world changes (graph, moves of buttons), within the
        run.
    :param change_noun: what changes, for the legend: ``graph`` or ``world``.
    """

    system: str
    buttons: tuple[str, ...]
    seeds: tuple[int, ...]
    window: int
    starts: np.ndarray
    ends: np.ndarray
    shares: dict[str, np.ndarray]
    changes: tuple[int, ...]
    change_noun: str = "graph"


def window_shares(trials: Sequence[Sequence[int]], n: int, window: int) -> np.ndarray:
    """One seed's shares: ``(W, n)``, row w the fraction of the trials of epochs
    ``[w * window, (w + 1) * window)`` whose value (goal or target index) is each button."""
    epochs = len(trials)
    rows = []
    for start in range(0, epochs, window):
        values = np.concatenate([np.asarray(t, dtype=int) for t in trials[start : start + window]])
        rows.append(np.bincount(values, minlength=n)[:n] / max(len(values), 1))
    return np.array(rows, dtype=float).reshape(-1, n)


def selection_trace(
    records: Sequence[Mapping[str, Any]],
    system: str,
    window: int,
    changes: Sequence[int] = (),
    change_noun: str = "graph",
) -> SelectionTrace:
    """The trace of ``system`` from its seeds' raw records (see :class:`SelectionTrace`)."""
    if not records:
        raise UserError(f"no raw records of {system!r} to trace")
    buttons = tuple(records[0]["buttons"])
    # Seeds of one run have the same epochs; a shorter one (never stored by the runner)
    # would otherwise misalign the windows.
    epochs = min(len(r["train"]["goal"]) for r in records)
    if epochs == 0:
        raise UserError(f"the records of {system!r} hold no training epochs")
    shares: dict[str, np.ndarray] = {}
    for key in KEYS:
        per_seed = [window_shares(r["train"][key][:epochs], len(buttons), window) for r in records]
        shares[key] = np.mean(per_seed, axis=0)
    # A system that pursues no target of its own records its executed goal as the target.
    if all(r["train"]["target"][:epochs] == r["train"]["goal"][:epochs] for r in records):
        del shares["target"]
    starts = np.arange(0, epochs, window)
    return SelectionTrace(
        system=system,
        buttons=buttons,
        seeds=tuple(int(r.get("seed_index", i)) for i, r in enumerate(records)),
        window=window,
        starts=starts,
        ends=np.minimum(starts + window, epochs),
        shares=shares,
        changes=tuple(c for c in changes if 0 < c < epochs),
        change_noun=change_noun,
    )


def button_colour(name: str, index: int) -> tuple[float, ...] | str:
    """The button's own colour (``envs/world.py``), or a colour cycle's for other names."""
    if name in BUTTON_RGB:
        return tuple(channel / 255 for channel in BUTTON_RGB[name])
    return f"C{index % 10}"


def plot_trace(trace: SelectionTrace, path: Path) -> None:
    """Draw ``trace``: one panel per key, one line per button at each window's midpoint."""
    # matplotlib is slow to import: only where a figure is drawn
    from matplotlib.figure import Figure

    panels = list(trace.shares)
    figure = Figure(figsize=(8, 3.2 * len(panels)), layout="constrained")
    axes_list = figure.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
    x = (trace.starts + trace.ends) / 2
    who = f"seed {trace.seeds[0]}" if len(trace.seeds) == 1 else f"mean over n={len(trace.seeds)}"
    figure.suptitle(f"{trace.system}: goal selection, per window of {trace.window} epochs ({who})")
    for axes, key in zip(axes_list, panels, strict=True):
        for b, name in enumerate(trace.buttons):
            axes.plot(x, trace.shares[key][:, b], color=button_colour(name, b), label=name)
        for i, change in enumerate(trace.changes):
            label = f"{trace.change_noun} change" if i == 0 else None
            axes.axvline(change, color="grey", linestyle="--", linewidth=1, label=label)
        axes.set_ylabel(f"share of trials\nby {KEYS[key]}")
        axes.set_ylim(-0.02, 1.02)
        axes.grid(alpha=0.3)
        axes.legend(loc="upper right", fontsize="small", ncols=2)
    axes_list[-1].set_xlabel("epoch")
    save_figure(figure, path)


def trace_run(
    run_dir: Path,
    system: str,
    seed: int | None = None,
    window: int | None = None,
    out: Path | None = None,
) -> tuple[SelectionTrace, Path]:
    """Compute and draw the trace of ``system`` in ``run_dir``; return it and the PNG's path.

    :param seed: one seed index, or ``None`` for the mean over every stored seed.
    :param window: epochs per window; by default the run's ``eval_every``, so the trace lines
        up with the learning curves' points.
    :param out: the PNG (default ``plots/trace_<system>[_seed_<k>].png`` in the run).
    """
    if out is not None and out.suffix.lower() != ".png":
        raise UserError(f"--out: {out} must end in .png")
    if window is not None and window <= 0:
        raise UserError(f"--window: expected a positive number of epochs, got {window}")
    directory = RunDir(run_dir)
    config = directory.load_config(resolve_systems=False)
    if system not in config.systems:
        raise UserError(f"--system: {system!r} not in the run ({', '.join(config.systems)})")
    paths = sorted((run_dir / "raw" / system).glob("seed_*.json"))
    records = directory.load_records(config)[system]
    if seed is not None:
        chosen = [r for r, p in zip(records, paths, strict=True) if p.stem == f"seed_{seed:03d}"]
        if not chosen:
            stored = ", ".join(p.stem.removeprefix("seed_").lstrip("0") or "0" for p in paths)
            raise UserError(
                f"--seed: no stored seed {seed} of {system!r} (stored: {stored or '-'})"
            )
        records = chosen
    schedule = config.task().schedule
    window = window or config.protocol.eval_every
    trace = selection_trace(records, system, window, schedule.change_epochs, change_noun(schedule))
    if out is None:
        suffix = f"_seed_{seed}" if seed is not None else ""
        out = run_dir / "plots" / f"trace_{safe_filename(system)}{suffix}.png"
    plot_trace(trace, out)
    return trace, out
