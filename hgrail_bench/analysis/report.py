"""Reading a run directory back: tables on the console and PNG learning curves.

``report`` shows one run (``summary.json`` for the numbers, ``raw/`` for the curves);
``compare`` puts several runs of the same protocol in one table.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from ..envs.task import Schedule
from ..errors import UserError
from ..harness.config import RunConfig, first_difference
from ..harness.metrics import CURVES as CURVE_NAMES
from ..harness.metrics import (
    DROP_WINDOW,
    METRIC,
    METRICS,
    UNDEFINED,
    Metric,
    curve_metrics,
    eval_curve,
    seed_metrics,
    summarize,
    train_success_curve,
)
from ..harness.run_dir import RunDir
from ..harness.storage import atomic_write_bytes, load_json, safe_filename

#: each curve's table title (:data:`~hgrail_bench.harness.metrics.CURVES`)
CURVES = {key: name.capitalize() for key, name in CURVE_NAMES.items()}
PLOT_BOOTSTRAP = 2000  # resamples per point for the plotted bands (the tables use the config's)


# -- reading a run directory ------------------------------------------------------------------


def load_run_config(run_dir: Path) -> RunConfig:
    """The resolved config of a run directory (``config.yaml``), read without importing the
    systems it names: reporting on results runs no code of theirs."""
    return RunDir(run_dir).load_config(resolve_systems=False)


def load_summary(run_dir: Path) -> dict[str, Any]:
    """``summary.json`` of a run directory, checked to hold a ``systems`` mapping."""
    path = run_dir / "summary.json"
    try:
        summary = load_json(path)
    except UserError as error:  # truncated: every number in it comes from raw/
        raise UserError(
            f"{error}: rerun the run's command with --out {run_dir} to rewrite it from the raw "
            "records (finished seeds are kept)"
        ) from None
    if not isinstance(summary, dict) or not isinstance(summary.get("systems"), dict):
        raise UserError(f"{path} is corrupt: no 'systems' mapping")
    return summary


def current_summary(
    run_dir: Path, config: RunConfig, allow_unfinished: bool = False
) -> dict[str, Any]:
    """``summary.json``, recomputed from the raw records first when it predates competence by
    depth (every metric is a function of the raw records, so nothing else changes).

    :param allow_unfinished: a run still going (or stopped) has no ``summary.json`` yet: then
        summarise the seeds finished so far, in memory (nothing is written), and say how many
        under ``unfinished`` (system -> ``[finished, total]``).
    """
    if allow_unfinished and not (run_dir / "summary.json").exists():
        records = load_records(run_dir, config)
        if not any(records.values()):
            raise UserError(f"{run_dir} has no finished seed yet: nothing to report")
        return {
            "systems": summarize(config, records),
            "unfinished": {name: [len(r), config.seeds] for name, r in records.items()},
        }
    summary = load_summary(run_dir)
    if all("by_depth" in s for s in summary["systems"].values()):
        return summary
    from ..harness.summary import write_summary

    return write_summary(RunDir(run_dir), config)


def load_records(run_dir: Path, config: RunConfig) -> dict[str, list[dict[str, Any]]]:
    """Every finished seed's raw records, by system."""
    return RunDir(run_dir).load_records(config)


def _readable_records(run_dir: Path, config: RunConfig) -> dict[str, list[dict[str, Any]]]:
    """:func:`load_records`, an unreadable raw file a one-line error that says how to redo it."""
    try:
        return load_records(run_dir, config)
    except UserError as error:
        raise UserError(
            f"{error}: a damaged raw record; rerun the run's command with --out {run_dir} to "
            "recompute that seed (finished seeds are kept)"
        ) from None


def _missing_records(
    run_dir: Path, systems: Mapping[str, Any], records: Mapping[str, Sequence[Any]]
) -> list[str]:
    """What a finished run's ``summary.json`` counts that its ``raw/`` no longer holds."""
    warnings = []
    for name, summary in systems.items():
        held, counted = len(records.get(name, ())), summary.get("seeds")
        folder = run_dir / "raw" / name
        if not held:
            warnings.append(f"{folder} holds no records: {name} is left out of the tables")
        elif counted is not None and held != counted:
            warnings.append(
                f"{folder} holds {held} seeds' records, summary.json counts {counted}: the "
                f"tables show summary.json's, the plots the {held} seeds"
            )
    return warnings


def protocol_part(config: RunConfig, with_metrics: bool = True) -> dict[str, Any]:
    """What must be equal for two runs' numbers to be comparable: the backend, the world (graphs
    and schedule included), the protocol and, for stored summaries, the metric settings."""
    resolved = config.resolved()
    keys = ["backend", "world", "protocol"] + (["metrics"] if with_metrics else [])
    return {key: resolved[key] for key in keys}


#: how every table shows an "epochs to 90%" that no seed (or no mean curve) reached
NEVER = "never"


def format_survival(survival: Mapping[str, Any], digits: int = 0) -> str:
    """A time to an event over every seed (:func:`~hgrail_bench.harness.survival.
    time_to_event`): ``median [lo, hi]; never 25%; mean to 500: 180``, the Kaplan-Meier median
    and its 95% interval, the share of seeds that never arrived, and the restricted mean up to
    the horizon (``median [lo, hi]; mean 180`` when every seed arrived: the plain mean). A median
    that more than half the seeds never reached reads ``not by 500``; a bound the data cannot
    place reads ``-``."""

    def number(value: float | None) -> str:
        return "-" if value is None else f"{value:.{digits}f}"

    horizon = f"{survival['horizon']:.0f}"
    median = survival["median"]
    lo, hi = survival["ci95"]
    head = f"not by {horizon}" if median is None else number(median)
    if survival["never"] >= 1.0:
        return f"{NEVER} (every seed)"
    text = f"{head} [{number(lo)}, {number(hi)}]; "
    if survival["never"] == 0.0:  # nothing censored: the restricted mean is the plain mean
        return text + f"mean {survival['restricted_mean']:.{digits}f}"
    never = f"never {survival['never']:.0%}"
    return text + f"{never}; mean to {horizon}: {survival['restricted_mean']:.{digits}f}"


def format_agg(agg: Mapping[str, Any] | None, digits: int = 2) -> str:
    """``mean [lo, hi]`` (or a mean-curve crossing's ``value [lo, hi]``), with the fraction of
    seeds that reached, sustained, fell and recovered where the entry has one; ``never (0%)``
    when no seed reached (sustained) the level, ``never`` when the mean curve did not. A time to
    an event with its Kaplan-Meier figures reads as :func:`format_survival` (``never (every
    seed)`` when no seed arrived), a recovery's with the share of seeds that fell and got back. A
    recovery entry that no seed was at the level for reads "not at level before"."""
    if not agg:
        return "-"
    if agg.get(UNDEFINED):  # e.g. executed precision where nothing was executed
        return f"n/a ({agg[UNDEFINED]})"
    if "mean" not in agg and "value" not in agg:
        return "did not drop" if agg.get("level_before", 1.0) else "not at level before"
    lo, hi = agg["ci95"]
    if "value" in agg:  # a mean-curve crossing: one crossing, so no fraction of seeds
        return (
            NEVER
            if not agg.get("reached", 1.0)
            else f"{agg['value']:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"
        )
    if "survival" in agg:  # a time to an event: every seed counted, the late ones censored
        text = format_survival(agg["survival"], digits)
        if "fell" not in agg:
            return text
        if not agg["fell"]:
            return text + " (none fell)"
        return text + f" (fell {agg['fell']:.0%}, back {agg.get('recovered', 0.0):.0%})"
    text = f"{agg['mean']:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"
    if "fell" in agg:
        return text + f" (fell {agg['fell']:.0%}, back {agg.get('recovered', 0.0):.0%})"
    for flag in ("reached", "sustained"):
        if flag in agg:
            # no seed got there: the mean would be the run's length, which reads as a result
            text = f"{NEVER} (0%)" if not agg[flag] else text + f" ({agg[flag]:.0%})"
    return text


def depth_keys(summaries: Iterable[Mapping[str, Any]], key: str) -> list[str]:
    """The depths (``"0"``, ``"1"``, ...) that any of the systems' ``by_depth`` has for
    ``key`` (``task_competence`` or ``skill_competence``), in order."""
    found = {d for s in summaries for d in s.get("by_depth", {}).get(key, {})}
    return sorted(found, key=int)


def depth_header(depths: Sequence[str]) -> str:
    return f"final by depth {'/'.join(depths)}"


def format_depths(by_depth: Mapping[str, Any] | None, depths: Sequence[str]) -> str:
    """The final competence of each depth, means only (``1.00 / 0.95 / 0.40``; ``-`` for a
    depth the system's graphs do not have); the intervals are in ``summary.json``."""
    by_depth = by_depth or {}
    cells = [
        f"{by_depth[d]['final']['mean']:.2f}" if by_depth.get(d, {}).get("final") else "-"
        for d in depths
    ]
    return " / ".join(cells)


def _caption(change: bool) -> str:
    text = (
        "mean [95% CI] over seeds; IQM of final; epochs to 90%: first hit, sustained (held "
        "from then on): Kaplan-Meier median [95% CI], share never there, restricted mean; "
        "across-seed mean curve"
    )
    if change:
        text += (
            f"; drop: within {DROP_WINDOW} epochs of the change; recovery: seeds at the level "
            "before it, 0 for one that did not fall"
        )
    return text


#: what the curve tables show after final and its IQM, in order: (column, metric key, digits),
#: from the metric table (:data:`~hgrail_bench.harness.metrics.METRICS`)
_CURVE_COLUMNS = tuple((m.label, m.key, m.digits) for m in METRICS if m.report and not m.change)
_CHANGE_COLUMNS = tuple((m.label, m.key, m.digits) for m in METRICS if m.change)

#: what each curriculum readout measures (agents/curriculum.py)
CURRICULUM_KINDS = {
    "curriculum_precision": "hypothetical path",
    "curriculum_recall": "hypothetical path",
    "curriculum_executed_precision": "executed chains",
    "curriculum_executed_recall": "executed chains",
}


def _ordered(systems: Mapping[str, Any], order: Sequence[str]) -> dict[str, Any]:
    """``systems`` in the config's order (summary.json is written with sorted keys)."""
    first = [name for name in order if name in systems]
    return {name: systems[name] for name in first + sorted(set(systems) - set(first))}


def _has_change(systems: Mapping[str, Any]) -> bool:
    return any("drop" in s.get("task_competence", {}) for s in systems.values())


def change_columns(summaries: Iterable[Mapping[str, Any]]) -> list[tuple[str, str, int]]:
    """The drop and recovery columns, ``(header, metric key, digits)``: one pair per change of
    the schedule (``drop @600``, ``recovery epochs @600``, ...) for summaries with more than one
    change (``drop@600``...), the plain pair (``drop``) for those with one (a suite's tasks may
    mix both); none without a change."""
    at: set[int] = set()
    plain = False
    for summary in summaries:
        found = {int(key.partition("@")[2]) for key in summary if key.startswith("drop@")}
        at |= found
        plain = plain or ("drop" in summary and not found)
    return list(_CHANGE_COLUMNS if plain else ()) + [
        (f"{header} @{change}", f"{metric}@{change}", digits)
        for change in sorted(at)
        for header, metric, digits in _CHANGE_COLUMNS
    ]


def _curve_table(title: str, key: str, systems: Mapping[str, Any]) -> Table:
    change = _has_change(systems)
    columns = (*_CURVE_COLUMNS, *change_columns(s.get(key, {}) for s in systems.values()))
    depths = depth_keys(systems.values(), key)
    caption = _caption(change)
    if depths:
        caption += "; by depth: mean final over the goals of each depth in the graph in force"
    table = Table(title=title, title_justify="left", caption=caption, caption_justify="left")
    table.add_column("system", style="bold")
    for column in ("seeds", "final", "IQM"):
        table.add_column(column, justify="right")
    if depths:
        table.add_column(depth_header(depths), justify="right", no_wrap=True)
    for column, _, _ in columns:
        table.add_column(column, justify="right")
    for name, summary in systems.items():
        m = summary.get(key, {})
        final = m.get("final")
        row = [name, str(summary.get("seeds", "?")), format_agg(final)]
        row += [f"{final['iqm']:.2f}" if final else "-"]
        if depths:
            row += [format_depths(summary.get("by_depth", {}).get(key), depths)]
        row += [format_agg(m.get(metric), digits) for _, metric, digits in columns]
        table.add_row(*row)
    return table


def _per_goal_table(systems: Mapping[str, Any], buttons: Sequence[str]) -> Table | None:
    goals: list[str] = list(buttons)  # observation order, then any other name found
    for summary in systems.values():
        for goal in summary.get("per_goal", {}).get("skill_competence", {}):
            if goal not in goals:
                goals.append(goal)
    if not any(summary.get("per_goal") for summary in systems.values()):
        return None
    table = Table(
        title="Skill competence, epochs to 90% per goal: mean (reached); slowest in bold",
        title_justify="left",
    )
    table.add_column("system", style="bold")
    for goal in goals:
        table.add_column(goal, justify="right")
    for name, summary in systems.items():
        per_goal = summary.get("per_goal", {}).get("skill_competence", {})
        means = {g: per_goal[g]["epochs_to_90"]["mean"] for g in goals if g in per_goal}
        slowest = max(means.values()) if means else None
        cells = []
        for goal in goals:
            if goal not in means:
                cells.append("-")
                continue
            agg = per_goal[goal]["epochs_to_90"]
            cell = f"{agg['mean']:.0f} ({agg.get('reached', 1.0):.0%})"
            cells.append(f"[bold]{cell}[/bold]" if means[goal] == slowest else cell)
        table.add_row(name, *cells)
    return table


def _scalar_table(systems: Mapping[str, Any]) -> Table | None:
    names = sorted({k for s in systems.values() for k in s if k.startswith("curriculum_")})
    if not names:
        return None
    table = Table(title="Curriculum readouts, final", title_justify="left")
    table.add_column("system", style="bold")
    for scalar in names:
        kind = CURRICULUM_KINDS.get(scalar)
        table.add_column(f"{scalar} ({kind})" if kind else scalar, justify="right")
    for name, summary in systems.items():
        table.add_row(name, *[format_agg(summary.get(s, {}).get("final")) for s in names])
    return table


def _per_seed_table(
    name: str, config: RunConfig, records: Sequence[Mapping[str, Any]], changes: Sequence[int]
) -> Table:
    """One row per seed of a system: each curve's per-seed metrics (the metric table's, less
    the across-seed ones), the training trials whose goal lit, and, with a schedule change,
    the task competence just before it (the last ``final_fraction`` of the evaluations before
    the first change)."""
    shown = {
        curve: [m for m in METRICS if not m.across_seeds and (m.change <= bool(changes))]
        for curve in ("task_competence", "skill_competence")
    }
    shown["train_success"] = [METRIC["final"]]
    table = Table(title=f"{name}: per seed", title_justify="left")
    table.add_column("seed", justify="right")
    for curve, metrics in shown.items():
        for metric in metrics:
            table.add_column(f"{CURVE_NAMES[curve]}, {metric.label}", justify="right")
    table.add_column("training trials that lit their goal", justify="right")
    if changes:
        table.add_column(f"task competence, final before {changes[0]}", justify="right")
    for record in records:
        found = seed_metrics(config, record)
        row = [str(record.get("seed_index", "?"))]
        for curve, metrics in shown.items():
            row += [seed_cell(found[curve], metric) for metric in metrics]
        success = record["train"]["success"]
        row.append(f"{sum(map(sum, success))} / {sum(map(len, success))}")
        if changes:
            x = [int(e["epoch"]) for e in record["evals"]]
            y = eval_curve(record, "task")
            before = [(e, v) for e, v in zip(x, y, strict=True) if e < changes[0]]
            level = curve_metrics(
                [e for e, _ in before],
                [v for _, v in before],
                changes[0],
                final_fraction=config.metrics.final_fraction,
            )
            row.append(f"{level['final']:.2f}")
        table.add_row(*row)
    return table


def seed_cell(found: Mapping[str, float | None], metric: Metric) -> str:
    """One seed's value of ``metric``: ``never`` where it did not reach (hold) the level,
    ``-`` where it did not fall (a recovery), ``never back`` where it fell and did not
    recover."""
    value = found.get(metric.key)
    if value is None:
        return "-"
    if any(found.get(flag) == 0.0 for flag in metric.flags if flag in ("reached", "sustained")):
        return NEVER
    text = f"{value:.{metric.digits}f}"
    return text + " (never back)" if found.get("recovered") == 0.0 and metric.change else text


def per_seed(run_dir: Path, console: Console, markdown: bool = False) -> None:
    """Print each system's per-seed numbers (:func:`_per_seed_table`), recomputed from the raw
    records; nothing is written."""
    config = load_run_config(run_dir)
    records = _readable_records(run_dir, config)
    if not any(records.values()):
        raise UserError(f"{run_dir} has no finished seed yet: nothing to report")
    ordered = _ordered(records, list(config.systems))
    finished = {name: seeds for name, seeds in ordered.items() if seeds}
    print_per_seed(config, finished, console, markdown)


def print_per_seed(
    config: RunConfig,
    records_by_system: Mapping[str, Sequence[Mapping[str, Any]]],
    console: Console,
    markdown: bool = False,
) -> None:
    """One :func:`_per_seed_table` per system (a run's, or a submission's seeds)."""
    changes = [c for c in config.task().schedule.change_epochs if c < config.protocol.epochs]
    for name, records in records_by_system.items():
        _emit(console, _per_seed_table(name, config, records, changes), markdown)


def table_markdown(table: Table) -> str:
    """A table as Markdown: its title in bold, the header and rows (``|`` escaped, rich's bold
    markup as ``**``), its caption in italics below."""

    def cell(text: Any) -> str:
        text = str(text).replace("[bold]", "**").replace("[/bold]", "**")
        return text.replace("|", "\\|")

    lines = [f"**{table.title}**", ""] if table.title else []
    lines.append("| " + " | ".join(cell(c.header) for c in table.columns) + " |")
    lines.append("|" + "---|" * len(table.columns))
    rows = zip(*(list(c.cells) for c in table.columns), strict=True)
    lines += ["| " + " | ".join(cell(c) for c in row) + " |" for row in rows]
    if table.caption:
        lines += ["", f"*{table.caption}*"]
    return "\n".join(lines) + "\n"


def _emit(console: Console, table: Table, markdown: bool) -> None:
    """Print ``table`` on the console, or as Markdown (unwrapped, no markup read)."""
    if markdown:
        console.print(table_markdown(table), markup=False, highlight=False, soft_wrap=True)
    else:
        console.print(table)


# -- plots ------------------------------------------------------------------------------------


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


def _save(figure: Any, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(figure)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=100)
    atomic_write_bytes(path, buffer.getvalue())


def change_noun(schedule: Schedule) -> str:
    """What a schedule's changes are called: ``graph``, or ``world`` where buttons move."""
    return "world" if schedule.moves else "graph"


def describe_changes(schedule: Schedule) -> str:
    """The schedule's changes as text: ``1000`` where the graph changes, ``1000 (buttons
    move)`` where buttons move, ``1000 (graph, buttons move)`` where both; ``""`` if none."""
    graphs = {start for start, _ in schedule.entries[1:]}
    parts = []
    for change in schedule.change_epochs:
        if change not in schedule.move_epochs:
            parts.append(str(change))
        else:
            parts.append(f"{change} ({'graph, ' if change in graphs else ''}buttons move)")
    return ", ".join(parts)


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
    from ..envs.world import BUTTON_RGB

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
        _save(figure, written[-1])
    for name, records in systems.items():
        written.append(plots / f"skill_per_goal_{safe_filename(name)}.png")
        _save(per_goal_figure(name, records, changes, noun), written[-1])
    return written


# -- commands ---------------------------------------------------------------------------------


def report(run_dir: Path, console: Console, markdown: bool = False) -> None:
    """Print a run's tables (from ``summary.json``) and write its PNG learning curves (from the
    raw records) under ``run_dir/plots/``.

    :param run_dir: a run directory with ``config.yaml`` and ``summary.json``.
    :param console: where the tables go.
    :param markdown: print the tables as Markdown (:func:`table_markdown`) and write no plots.
    """
    config = load_run_config(run_dir)
    records = _readable_records(run_dir, config)  # before any table: a damaged file stops here
    summary = current_summary(run_dir, config, allow_unfinished=True)
    systems = _ordered(summary["systems"], list(config.systems))
    if "unfinished" not in summary:
        for warning in _missing_records(run_dir, systems, records):
            console.print(f"[bold]warning[/bold]: {warning}", highlight=False)
        systems = {name: s for name, s in systems.items() if records.get(name)}
        if not_run := [name for name in config.systems if name not in summary["systems"]]:
            seeds = ", ".join(f"{n} {len(records.get(n, ()))}/{config.seeds}" for n in not_run)
            console.print(
                f"not in the tables: {seeds} seeds finished (a run of some of the config's "
                "systems; the same run command without --systems finishes them)",
                highlight=False,
            )
    schedule = config.task().schedule
    changes = describe_changes(schedule)
    if "unfinished" in summary:
        done = ", ".join(f"{name} {k}/{n}" for name, (k, n) in summary["unfinished"].items())
        console.print(
            f"[bold]unfinished run[/bold] (no summary.json yet): the tables and plots hold the "
            f"seeds finished so far ({done} seeds)"
        )
    heading = (
        f"{config.protocol.epochs} epochs, evaluation every {config.protocol.eval_every}"
        + (f", {change_noun(schedule)} changes at {changes}" if changes else "")
        + f"; mean [95% bootstrap CI] over seeds, threshold {config.metrics.threshold:g}"
    )
    if markdown:
        console.print(f"**{run_dir}**: {heading}\n", markup=False, highlight=False, soft_wrap=True)
    else:
        console.print(f"[bold]{run_dir}[/bold]: {heading}")
    for key, title in CURVES.items():
        _emit(console, _curve_table(title, key, systems), markdown)
    for table in (_per_goal_table(systems, list(config.world.buttons)), _scalar_table(systems)):
        if table is not None:
            _emit(console, table, markdown)
    if markdown:
        return
    if not any(records.values()):
        console.print(f"no raw records under {run_dir / 'raw'}: no plots")
        return
    written = _plotted(run_dir / "plots", lambda: plot_curves(run_dir, config, records))
    console.print(f"plots: {len(written)} PNG files in {run_dir / 'plots'}")


def _plotted(folder: Path, plot: Callable[[], list[Path]]) -> list[Path]:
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


@dataclass(frozen=True)
class Submitted:
    """One system's seeds from elsewhere than a run directory (a leaderboard submission).

    :param source: the file, for messages.
    :param label: the row's name (``reference-exp1/hgrail``).
    :param config: the config the seeds were run under (resolved).
    :param system: the system's name in it.
    :param records: its seeds' raw records, in seed order.
    """

    source: Path
    label: str
    config: RunConfig
    system: str
    records: Sequence[Mapping[str, Any]]


def _submitted_rows(
    submitted: Sequence[Submitted], run_dir: Path, config: RunConfig, seeds: Collection[int]
) -> list[tuple[str, Mapping[str, Any], Sequence[Mapping[str, Any]]]]:
    """Rows of submitted seeds beside ``run_dir`` (of ``config``): refused in one line unless
    of its protocol (backend, world, protocol: :func:`protocol_part`, the leaderboard's test);
    summarised under ``config``'s metric settings, so that every row is computed alike.

    :param seeds: the seed indices the runs hold. Under the same base seed a submission's seed
        of an index is the same seed as the run's (``protocol.unit_seeds``), so a submission
        holding more is cut to those, its row labelled partial (``3 of 20``).
    """
    wanted = protocol_part(config, False)
    rows = []
    for entry in submitted:
        where = first_difference(wanted, protocol_part(entry.config, False))
        if where == "protocol.epochs":
            _refuse_other_epochs(entry, run_dir, config)
        if where is not None:
            raise UserError(
                f"{entry.source}: its protocol differs from {run_dir}'s at {where}; only runs "
                "of one protocol compare"
            )
        alike = entry.config.model_copy(update={"metrics": config.metrics}, deep=True)
        records = entry.records
        if entry.config.seed == config.seed:
            records = [r for r in entry.records if r["seed_index"] in seeds] or entry.records
        summary = summarize(alike, {entry.system: records})[entry.system]
        if len(records) < len(entry.records):
            summary = {**summary, "seeds": f"{len(records)} of {len(entry.records)}"}
        rows.append((entry.label, summary, records))
    return rows


def _refuse_other_epochs(entry: Submitted, run_dir: Path, config: RunConfig) -> None:
    """One line for a run of another epoch count than a submission's (all else equal): its
    final numbers are of another budget, so no seed of it compares."""
    ran, submitted = config.protocol.epochs, entry.config.protocol.epochs
    fewer = "fewer" if ran < submitted else "more"
    raise UserError(
        f"{run_dir} ran {ran} epochs, {entry.source} {submitted}: a run of {fewer} epochs "
        f"cannot be compared (its final numbers are of another budget); rerun it with "
        f"--epochs {submitted}"
    )


def _partial_note(
    rows: Sequence[tuple[str, Mapping[str, Any], Sequence[Mapping[str, Any]]]],
    seeds: Collection[int],
) -> str:
    """The line under a table whose submitted rows were cut to the runs' seeds."""
    if not any(isinstance(summary.get("seeds"), str) for _, summary, _ in rows):
        return ""
    indices = sorted(seeds)
    span = (
        f"seed indices 0-{indices[-1]}"
        if indices == list(range(len(indices)))
        else "seed indices " + ", ".join(map(str, indices))
    )
    return (
        f"partial: a submitted row of 'k of n' seeds holds only the runs' {len(indices)} seeds "
        f"({span}), the same seeds as theirs; its CIs are over those seeds"
    )


@dataclass(frozen=True)
class _Row:
    """One row of compare: a system's seeds in a run directory or a submission."""

    label: str
    summary: Mapping[str, Any]
    seeds: Sequence[Mapping[str, Any]]
    config: RunConfig
    system: str


def _run_rows(run_dirs: Sequence[Path], console: Console, first: RunConfig) -> list[_Row]:
    """The rows of the run directories, each refused unless of ``first``'s protocol."""
    reference = protocol_part(first)
    rows = []
    for run_dir in run_dirs:
        config = load_run_config(run_dir)
        where = first_difference(reference, protocol_part(config))
        if where is not None:
            raise UserError(
                f"{run_dir}: its protocol differs from {run_dirs[0]}'s at {where}; "
                "only runs of one protocol compare"
            )
        summary_of_run = current_summary(run_dir, config, allow_unfinished=True)
        if "unfinished" in summary_of_run:
            console.print(f"{run_dir}: unfinished run, the seeds finished so far")
        systems = _ordered(summary_of_run["systems"], list(config.systems))
        records = load_records(run_dir, config)
        rows += [
            _Row(f"{run_label(run_dir)}/{name}", summary, records.get(name, []), config, name)
            for name, summary in systems.items()
        ]
    return rows


#: what decides a compare row's track: the row's config, system and seeds' records; the
#: leaderboard's rule, passed in from the command line (tracks live a floor above analysis)
TrackOf = Callable[[RunConfig, str, Sequence[Mapping[str, Any]]], str]


def run_label(run_dir: Path) -> str:
    """A run directory as a row or legend names it: relative to the working directory when
    inside it, else its own name (never an absolute path, which is long and says little)."""
    try:
        return str(run_dir.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return run_dir.name


def compare(
    run_dirs: Sequence[Path],
    console: Console,
    submitted: Sequence[Submitted] = (),
    track_of: TrackOf | None = None,
    track_order: Sequence[str] = (),
) -> None:
    """One table of several runs (rows ``dir/system``, the directory by :func:`run_label`),
    refusing runs of another protocol, and their learning curves in
    ``<first run>/plots/compare/``.

    :param run_dirs: run directories with ``config.yaml`` and ``summary.json``; the first one
        sets the protocol (backend, world, protocol and metric settings) the others must share.
    :param console: where the table goes.
    :param submitted: seeds from submissions (the leaderboard's references), rows after the
        runs' (nothing is re-run: their metrics are recomputed from their records).
    :param track_of: each row's track, shown in a column and in the legends; the rows are
        grouped by track, in ``track_order`` (tracks rank differently, so rows of one track
        read together).
    """
    if not run_dirs:
        raise UserError("compare needs at least one run directory (it sets the protocol)")
    first_config = load_run_config(run_dirs[0])
    found = _run_rows(run_dirs, console, first_config)
    # the seed indices of the runs, to which references are cut
    held_seeds = {int(r["seed_index"]) for row in found for r in row.seeds}
    submitted_rows = _submitted_rows(submitted, run_dirs[0], first_config, held_seeds)
    found += [
        _Row(label, summary, seeds, entry.config, entry.system)
        for entry, (label, summary, seeds) in zip(submitted, submitted_rows, strict=True)
    ]
    tracks: dict[str, str] = {}
    if track_of is not None:
        tracks = {row.label: track_of(row.config, row.system, row.seeds) for row in found}

        def place(row: _Row) -> int:
            track = tracks[row.label]
            return track_order.index(track) if track in track_order else len(track_order)

        found.sort(key=place)  # stable: each track's rows in the order given
    rows = [(row.label, row.summary) for row in found]
    # the legends name the track too: one plot holds them all
    seeds_by_row = {
        f"{row.label} ({tracks[row.label]})" if tracks else row.label: row.seeds for row in found
    }
    change = _has_change(dict(rows))
    table = Table(
        title="Comparison", title_justify="left", caption=_caption(change), caption_justify="left"
    )
    table.add_column("run/system", style="bold", no_wrap=True)
    if tracks:
        table.add_column("track", no_wrap=True)
    table.add_column("seeds", justify="right")
    task_metrics = [summary.get("task_competence", {}) for _, summary in rows]
    curves = (*_CURVE_COLUMNS, *change_columns(task_metrics))
    depths = depth_keys([summary for _, summary in rows], "task_competence")
    table.add_column("task final", justify="right")
    table.add_column("task IQM", justify="right", no_wrap=True)  # the caption promises it
    if depths:
        table.add_column(f"task {depth_header(depths)}", justify="right", no_wrap=True)
    for column, _, _ in curves:
        table.add_column(f"task {column}", justify="right")
    table.add_column("skill final", justify="right")
    for label, summary in rows:
        task = summary.get("task_competence", {})
        final = task.get("final")
        row = [label, *([tracks[label]] if tracks else [])]
        row += [str(summary.get("seeds", "?")), format_agg(final)]
        row += [f"{final['iqm']:.2f}" if final else "-"]
        if depths:
            row += [format_depths(summary.get("by_depth", {}).get("task_competence"), depths)]
        row += [format_agg(task.get(metric), digits) for _, metric, digits in curves]
        row += [format_agg(summary.get("skill_competence", {}).get("final"))]
        table.add_row(*row)
    console.print(table)
    if note := _partial_note(submitted_rows, held_seeds):
        console.print(note, highlight=False, soft_wrap=True)
    plots = run_dirs[0] / "plots" / "compare"
    written = _plotted(plots, lambda: plot_curves(run_dirs[0], first_config, seeds_by_row, plots))
    console.print(f"plots: {len(written)} PNG files in {plots}")


def print_retention(rows: list[dict[str, Any]], console: Any) -> None:
    """The retention table of ``hgrail-bench evaluate``
    (:func:`~hgrail_bench.harness.evaluate.retention_table`'s rows), in the report's style."""
    if not rows:
        return
    trained_on, backend = rows[0]["trained_on"], rows[0]["backend"]
    table = Table(
        title=f"Final agents trained on {trained_on}, evaluated on {backend}",
        caption="mean [95% CI] over seeds; kept = task competence here / there: a ratio of "
        "two evaluations, each a finite sample of trials, so it exceeds 100% where this one "
        "happens to light more goals; near chance (random) it is noise over noise",
    )
    for column in ("system", "seeds", f"task: {backend}", f"task: {trained_on}", "kept"):
        table.add_column(column, justify="left" if column == "system" else "right")
    table.add_column(f"skill: {backend}", justify="right")
    table.add_column(f"skill: {trained_on}", justify="right")
    for row in rows:
        kept = "-" if row["task_kept"] is None else f"{row['task_kept']:.0%}"
        table.add_row(
            row["system"],
            str(row["seeds"]),
            format_agg(row["task"]),
            format_agg(row["task_trained"]),
            kept,
            format_agg(row["skill"]),
            format_agg(row["skill_trained"]),
        )
    console.print(table)
