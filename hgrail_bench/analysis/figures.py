"""The learning curves as PNG figures: each curve's mean over seeds with its 95% bootstrap band,
one line per system (or compare row), each system's skill competence per goal, and the
schedule's changes as dashed lines.

Matplotlib's object API on the Agg canvas (no pyplot state, no display), imported only when a
figure is drawn.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..envs.world import BUTTON_RGB
from ..errors import UserError
from ..harness.config import RunConfig
from ..harness.metrics import eval_curve, train_success_curve
from ..harness.storage import atomic_write_bytes, safe_filename
from .formatting import CURVES, change_noun

PLOT_BOOTSTRAP = 2000  # resamples per point for the plotted bands (the tables use the config's)


def bootstrap_band(
    curves: np.ndarray, n_boot: int = PLOT_BOOTSTRAP, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over seeds and a 95% percentile-bootstrap band, point by point.

    The seeds (rows of ``curves``, shape ``(seeds, points)``) are resampled together, so every
    point of one resample uses the same seeds. A bootstrap band stays within the values' range
    (competences in [0, 1]), which a t-based band on few 0/1-valued seeds would not.
    """
    rng = np.random.default_rng(seed)
    resampled = curves[rng.integers(0, len(curves), (n_boot, len(curves)))].mean(axis=1)
    lo, hi = np.percentile(resampled, [2.5, 97.5], axis=0)
    mean = curves.mean(axis=0)
    return mean, np.minimum(lo, mean), np.maximum(hi, mean)


def _stack(curves: Sequence[tuple[Sequence[int], Sequence[float]]]) -> tuple[np.ndarray, ...]:
    # Seeds of one protocol share the evaluation epochs; truncate defensively to the shortest.
    size = min(len(x) for x, _ in curves)
    return np.asarray(curves[0][0][:size]), np.array([y[:size] for _, y in curves], dtype=float)


def _seed_curves(records: Sequence[Mapping[str, Any]], key: str) -> list[tuple[list, list]]:
    if key == "train_success":
        out = []
        for r in records:
            x, y, _ = train_success_curve(r, [int(e["epoch"]) for e in r["evals"]])
            out.append((x, y))
        return out
    short = key.split("_")[0]  # task_competence -> task
    return [([int(e["epoch"]) for e in r["evals"]], eval_curve(r, short)) for r in records]


def save_figure(figure: Any, path: Path) -> None:
    # matplotlib is slow to import: only where a figure is drawn
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(figure)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=100)
    atomic_write_bytes(path, buffer.getvalue())


def _new_axes(
    title: str, ylabel: str, changes: Sequence[int], noun: str = "graph"
) -> tuple[Any, Any]:
    # The object API with the Agg canvas: no pyplot global state, no display needed.
    from matplotlib.figure import Figure

    figure = Figure(figsize=(7 + LEGEND_WIDTH, 4))
    # Fixed margins rather than a layout engine, which draws every figure twice (about a
    # third of a report's plotting time); room for the title, the labels and four-digit ticks,
    # and right of the plot area for the legend.
    right = (7 * 0.98) / (7 + LEGEND_WIDTH)
    figure.subplots_adjust(left=0.09 * 7 / (7 + LEGEND_WIDTH), right=right, bottom=0.12, top=0.92)
    axes = figure.add_subplot()
    axes.set_title(title, loc="left")  # long titles run on over the legend's margin
    axes.set_xlabel("epoch")
    axes.set_ylabel(ylabel)
    axes.set_ylim(-0.02, 1.02)
    for i, change in enumerate(changes):
        label = f"{noun} change" if i == 0 else None
        axes.axvline(change, color="grey", linestyle="--", linewidth=1, label=label)
    axes.grid(alpha=0.3)
    return figure, axes


#: inches right of the plot area for the legend, which there covers no curve
LEGEND_WIDTH = 3.5


def _legend_outside(axes: Any) -> None:
    axes.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", borderaxespad=0)


# Every goal's line also has its own marker and dash: some button colours are hard to tell
# apart (green and cyan, for colour-blind readers), and yellow is faint on white.
GOAL_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
GOAL_DASHES = ("-", "--", "-.", ":")


def goal_style(index: int, button: str) -> dict[str, Any]:
    """Matplotlib line style of goal ``index``: the button's own colour (``BUTTON_RGB``; the
    default colour cycle for other names), a marker and a dash pattern."""
    style: dict[str, Any] = {
        "marker": GOAL_MARKERS[index % len(GOAL_MARKERS)],
        "linestyle": GOAL_DASHES[index % len(GOAL_DASHES)],
        "markersize": 4,
    }
    if button in BUTTON_RGB:
        style["color"] = tuple(channel / 255 for channel in BUTTON_RGB[button])
    return style


def per_goal_figure(
    name: str, records: Sequence[Mapping[str, Any]], changes: Sequence[int], noun: str = "graph"
) -> Any:
    """One system's skill competence per goal: each goal's mean over seeds with its 95%
    bootstrap band, in the button's colour; the changes dashed (``noun``: what changes)."""
    title = f"{name}: skill competence per goal (mean, 95% bootstrap CI, n={len(records)} seeds)"
    figure, axes = _new_axes(title, "skill competence of the goal", changes, noun)
    for g, button in enumerate(records[0]["buttons"]):
        curves = [
            ([int(e["epoch"]) for e in r["evals"]], eval_curve(r, "skill", g)) for r in records
        ]
        x, y = _stack(curves)
        mean, lo, hi = bootstrap_band(y)
        (line,) = axes.plot(x, mean, label=button, **goal_style(g, button))
        axes.fill_between(x, lo, hi, color=line.get_color(), alpha=0.12, linewidth=0)
    _legend_outside(axes)
    return figure


def plot_curves(
    run_dir: Path,
    config: RunConfig,
    records_by_system: Mapping[str, Sequence[Mapping[str, Any]]],
    plots: Path | None = None,
) -> list[Path]:
    """Write the learning curves under ``run_dir/plots/`` (or ``plots``) and return their paths.

    ``task_competence.png``, ``skill_competence.png`` and ``train_success.png``: one line per
    system, the mean over seeds with its 95% bootstrap band (:func:`bootstrap_band`), the
    schedule's changes (graphs, moves of buttons) as dashed lines;
    ``skill_per_goal_<system>.png``: each goal's skill competence (:func:`per_goal_figure`).
    Every title names the metric, every legend or title the number of seeds.
    """
    plots = run_dir / "plots" if plots is None else plots
    schedule = config.task().schedule
    changes = [c for c in schedule.change_epochs if c < config.protocol.epochs]
    noun = change_noun(schedule)
    systems = {name: recs for name, recs in records_by_system.items() if recs}
    written: list[Path] = []
    for key, title in CURVES.items():
        ylabel = "fraction of trials succeeded" if key == "train_success" else "mean over goals"
        figure, axes = _new_axes(
            f"{title} (mean, 95% bootstrap CI over seeds)", ylabel, changes, noun
        )
        for name, records in systems.items():
            curves = [c for c in _seed_curves(records, key) if c[0]]
            if not curves:
                continue
            x, y = _stack(curves)
            mean, lo, hi = bootstrap_band(y)
            (line,) = axes.plot(x, mean, label=f"{name} (n={len(y)} seeds)")
            axes.fill_between(x, lo, hi, color=line.get_color(), alpha=0.2, linewidth=0)
        _legend_outside(axes)
        written.append(plots / f"{key}.png")
        save_figure(figure, written[-1])
    for name, records in systems.items():
        written.append(plots / f"skill_per_goal_{safe_filename(name)}.png")
        save_figure(per_goal_figure(name, records, changes, noun), written[-1])
    return written


def plotted(folder: Path, plot: Callable[[], list[Path]]) -> list[Path]:
    """``plot()``'s files; a folder that cannot be written (a read-only run) is one line,
    after the tables, which are already printed."""
    try:
        return plot()
    except OSError as error:
        reason = error.strerror or type(error).__name__
        raise UserError(
            f"plots not written: cannot write in {folder} ({reason}); the tables above are "
            "complete (report a writable copy of the run for its plots)"
        ) from None
