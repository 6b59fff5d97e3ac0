"""Reading a suite directory back: the per-task table, the aggregates across tasks and seeds
(:mod:`hgrail_bench.analysis.aggregate`, rliable), by depth, and rliable-style plots.

A suite directory holds ``suite.json`` and ``tasks/<task>/``, each a normal run directory
(``hgrail_bench.harness.suites``). ``report`` of a suite directory prints the tables, writes
``aggregate.json`` and the plots under ``DIR/plots/``; ``compare`` of suite directories puts
their systems side by side across the same tasks.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from ..envs.graphs import graph_depth
from ..errors import UserError
from ..harness.config import RunConfig, first_difference, protocol_part
from ..harness.metrics import CURVES, eval_curve
from ..harness.metrics import METRICS as METRIC_TABLE
from ..harness.run_records import current_summary, load_records, load_run_config
from ..harness.storage import atomic_write_json, load_json
from ..harness.suites import Suite
from . import aggregate
from .figures import save_figure
from .formatting import (
    change_columns,
    depth_header,
    depth_keys,
    describe_changes,
    format_agg,
    format_depths,
)
from .styles import LEGEND_FONT_SIZE, legend_height, line_styles

#: the curves a suite scores (:data:`~hgrail_bench.harness.metrics.CURVES`)
METRICS = {key: CURVES[key] for key in ("task_competence", "skill_competence")}


def suite_table(suite: Suite, summaries: Mapping[str, Mapping[str, Any]]) -> Table:
    """One row per task and system: the headline (task competence) numbers, with the final
    competence by depth of the goals in the graph in force."""
    every = [s for summary in summaries.values() for s in summary["systems"].values()]
    depths = depth_keys(every, "task_competence")
    # every change's drop and recovery (drop @c, ...) where a task changes more than once
    change_cols = change_columns(s.get("task_competence", {}) for s in every) or [
        (m.label, m.key, m.digits) for m in METRIC_TABLE if m.change
    ]
    # the metric table's columns that a suite shows (final first, then its depths)
    (first, *rest) = [(m.short, m.key, m.digits) for m in METRIC_TABLE if m.short and not m.change]
    table = Table(
        title=f"Suite {suite.name}: {suite.purpose}",
        title_justify="left",
        caption="task competence, mean [95% CI] over seeds; (n%): seeds that reached / recovered"
        + ("; by depth: mean final over the goals of each depth" if depths else ""),
        caption_justify="left",
    )
    for column in ("task", "depth", "changes", "system", "seeds"):
        table.add_column(column, style="bold" if column == "task" else None, no_wrap=True)
    columns = [first[0], *([depth_header(depths)] if depths else [])]
    headers = (header for header, _, _ in (*rest, *change_cols))
    for column in (*columns, *headers):
        table.add_column(column, justify="right", no_wrap=column in columns)
    for name, config in suite.tasks.items():
        schedule = config.task().schedule
        depth = "/".join(str(graph_depth(graph)) for _, graph in schedule.entries)
        changes = describe_changes(schedule) or "-"
        for system, summary in summaries[name]["systems"].items():
            m = summary.get("task_competence", {})
            by_depth = summary.get("by_depth", {}).get("task_competence")
            table.add_row(
                name,
                depth,
                changes,
                system,
                str(summary.get("seeds", "?")),
                format_agg(m.get(first[1]), first[2]),
                *([format_depths(by_depth, depths)] if depths else []),
                *(format_agg(m.get(metric), digits) for _, metric, digits in (*rest, *change_cols)),
            )
    return table


def is_suite_dir(path: Path) -> bool:
    return (path / "suite.json").is_file()


@dataclass(frozen=True)
class SuiteRun:
    """A suite directory read back.

    :param root: the directory.
    :param suite: the suite (name, purpose, each task's resolved config).
    :param summaries: task -> its ``summary.json``.
    """

    root: Path
    suite: Suite
    summaries: dict[str, dict[str, Any]]

    @property
    def tasks(self) -> list[str]:
        return list(self.suite.tasks)

    def task_dir(self, task: str) -> Path:
        return self.root / "tasks" / task

    @property
    def systems(self) -> list[str]:
        """Every system of the suite's tasks, in the first task's order."""
        names: list[str] = []
        for config in self.suite.tasks.values():
            names += [s for s in config.systems if s not in names]
        return names

    @property
    def bootstrap(self) -> int:
        return min(config.metrics.bootstrap for config in self.suite.tasks.values())


def load_suite_run(root: Path) -> SuiteRun:
    """A suite directory: ``suite.json`` and every task's config and summary (each checked to
    be the task that ``suite.json`` names)."""
    manifest = load_json(root / "suite.json")
    if not isinstance(manifest, dict) or not isinstance(manifest.get("tasks"), dict):
        raise UserError(f"{root / 'suite.json'} is corrupt: no 'tasks' mapping")
    configs: dict[str, RunConfig] = {}
    summaries: dict[str, dict[str, Any]] = {}
    for task, config_hash in manifest["tasks"].items():
        task_dir = root / "tasks" / task
        config = load_run_config(task_dir)
        if config.config_hash() != config_hash:
            raise UserError(f"{task_dir} does not hold the task suite.json names (config hash)")
        if not (task_dir / "summary.json").is_file():
            raise UserError(f"{task_dir} has no summary.json: finish the suite's run first")
        configs[task], summaries[task] = config, current_summary(task_dir, config)
    suite = Suite(str(manifest.get("suite", root.name)), str(manifest.get("purpose", "")), configs)
    return SuiteRun(root, suite, summaries)


# -- scores -----------------------------------------------------------------------------------


def final_scores(
    runs: Mapping[str, SuiteRun], metric: str
) -> dict[str, dict[str, list[float | None]]]:
    """Row label -> task -> per-seed final ``metric``; a row is a system (one suite) or
    ``dir/system`` (several)."""
    out: dict[str, dict[str, list[float | None]]] = {}
    for label, system, run in _rows(runs):
        out[label] = {
            task: summary["systems"][system][metric]["final"]["per_seed"]
            for task, summary in run.summaries.items()
            if system in summary["systems"]
        }
    return out


def depth_final_scores(
    runs: Mapping[str, SuiteRun], metric: str
) -> dict[str, dict[str, dict[str, list[float]]]]:
    """Row label -> task -> depth -> per-seed final ``metric`` of the goals of that depth."""
    out: dict[str, dict[str, dict[str, list[float]]]] = {}
    for label, system, run in _rows(runs):
        out[label] = {
            task: {
                depth: entry["final"]["per_seed"]
                for depth, entry in summary["systems"][system].get("by_depth", {})[metric].items()
            }
            for task, summary in run.summaries.items()
            if system in summary["systems"] and "by_depth" in summary["systems"][system]
        }
    return out


def task_sizes(runs: Mapping[str, SuiteRun]) -> dict[str, str]:
    """Task -> its world's number of buttons (``"8"``), of the first suite of ``runs``."""
    run = next(iter(runs.values()))
    return {task: str(config.task().n) for task, config in run.suite.tasks.items()}


def size_final_scores(
    runs: Mapping[str, SuiteRun], metric: str
) -> dict[str, dict[str, dict[str, list[float]]]]:
    """Row label -> task -> its world's size -> per-seed final ``metric`` (every goal; a final
    competence is always a number)."""
    sizes = task_sizes(runs)
    return {
        row: {
            task: {sizes[task]: [float(v or 0.0) for v in seeds]} for task, seeds in by_task.items()
        }
        for row, by_task in final_scores(runs, metric).items()
    }


def _rows(runs: Mapping[str, SuiteRun]) -> list[tuple[str, str, SuiteRun]]:
    """(row label, system, suite run): the systems of one suite, or ``dir/system`` of several."""
    single = len(runs) == 1
    return [
        (system if single else f"{name}/{system}", system, run)
        for name, run in runs.items()
        for system in run.systems
    ]


def _curves(runs: Mapping[str, SuiteRun], seeds: int) -> tuple[list[int], dict[str, np.ndarray]]:
    """Every row's task-competence curves as ``(seeds, tasks, points)``, over the evaluation
    epochs that every task has (a suite mixing 500- and 2000-epoch tasks: the first 500)."""
    per_row: dict[str, list[list[tuple[list[int], list[float]]]]] = {}
    for label, system, run in _rows(runs):
        by_task = []
        for task in run.tasks:
            records = load_records(run.task_dir(task), run.suite.tasks[task]).get(system, [])
            by_task.append(
                [([int(e["epoch"]) for e in r["evals"]], eval_curve(r, "task")) for r in records]
            )
        if all(len(seeds_) >= seeds for seeds_ in by_task):
            per_row[label] = by_task
    if not per_row or seeds == 0:
        return [], {}
    common = set.intersection(*(set(x) for rows in per_row.values() for t in rows for x, _ in t))
    epochs = sorted(common)
    curves = {}
    for label, by_task in per_row.items():
        stacked = [
            [[dict(zip(x, y, strict=True))[e] for e in epochs] for x, y in t[:seeds]]
            for t in by_task
        ]
        curves[label] = np.transpose(np.array(stacked, dtype=float), (1, 0, 2))
    return epochs, curves


# -- tables -----------------------------------------------------------------------------------


def format_interval(value: aggregate.Interval | None, digits: int = 2) -> str:
    """``point [lo, hi]``, or ``-`` for none."""
    if value is None:
        return "-"
    return f"{value.point:.{digits}f} [{value.lo:.{digits}f}, {value.hi:.{digits}f}]"


def aggregate_table(
    estimates: Mapping[str, Mapping[str, dict[str, aggregate.Interval]]],
    scores: Mapping[str, aggregate.Scores],
    title: str,
) -> Table:
    caption = (
        "rliable: IQM and mean over every (seed, task) final score, 95% stratified bootstrap "
        "CI (seeds resampled within tasks); "
        + "; ".join(
            f"{METRICS[m]}: {len(s.tasks)} tasks x {s.seeds} seeds" for m, s in scores.items()
        )
    )
    table = Table(title=title, title_justify="left", caption=caption, caption_justify="left")
    table.add_column("system", style="bold", no_wrap=True)
    for metric in estimates:
        for statistic in aggregate.STATISTICS:
            table.add_column(f"{METRICS[metric]}: {statistic}", justify="right")
    rows = list(next(iter(estimates.values()), {}))
    for row in rows:
        cells = [
            format_interval(estimates[m].get(row, {}).get(statistic))
            for m in estimates
            for statistic in aggregate.STATISTICS
        ]
        table.add_row(row, *cells)
    return table


def _breakdown_table(
    estimates: Mapping[str, Mapping[str, dict[str, aggregate.Interval]]],
    scores: Mapping[str, aggregate.Scores],
    title: str,
    caption: str,
    column: Callable[[str], str],
) -> Table:
    """The mean final of each row per part (a goal depth, a world size), a column a part
    headed ``column(part)`` with its number of tasks."""
    table = Table(title=title, title_justify="left", caption=caption, caption_justify="left")
    table.add_column("system", style="bold", no_wrap=True)
    for part, s in scores.items():
        table.add_column(f"{column(part)} ({len(s.tasks)} tasks)", justify="right")
    rows: list[str] = []
    for by_row in estimates.values():
        rows += [r for r in by_row if r not in rows]
    for row in rows:
        table.add_row(
            row, *[format_interval(estimates[p].get(row, {}).get("mean")) for p in scores]
        )
    return table


def depth_table(
    estimates: Mapping[str, Mapping[str, dict[str, aggregate.Interval]]],
    scores: Mapping[str, aggregate.Scores],
) -> Table:
    return _breakdown_table(
        estimates,
        scores,
        "Final task competence by depth of the goal, across tasks",
        "mean over every (seed, task) of the goals of that depth in the graph in force, "
        "95% stratified bootstrap CI (rliable); a depth counts the tasks whose graph has it",
        lambda depth: f"depth {depth}",
    )


def size_table(
    estimates: Mapping[str, Mapping[str, dict[str, aggregate.Interval]]],
    scores: Mapping[str, aggregate.Scores],
) -> Table:
    return _breakdown_table(
        estimates,
        scores,
        "Final task competence by the world's number of buttons, across tasks",
        "mean over every (seed, task) of the worlds of that size, 95% stratified bootstrap CI "
        "(rliable)",
        lambda size: f"{size} buttons",
    )


def improvement_table(
    improvement: Mapping[tuple[str, str], aggregate.Interval], scores: aggregate.Scores
) -> Table:
    table = Table(
        title="Probability of improvement, final task competence",
        title_justify="left",
        caption=f"P(X > Y): a run of X beats a run of Y on a task (ties count half), averaged "
        f"over {len(scores.tasks)} tasks; 95% stratified independent bootstrap CI (rliable)",
        caption_justify="left",
    )
    for column in ("X", "Y"):
        table.add_column(column, style="bold", no_wrap=True)
    table.add_column("P(X > Y)", justify="right")
    for (x, y), value in improvement.items():
        table.add_row(x, y, format_interval(value))
    return table


# -- plots ------------------------------------------------------------------------------------


def _figure(size: tuple[float, float] = (10, 4)) -> tuple[Any, Any]:
    """A figure with room right of the axes for the legend (:func:`_legend`)."""
    # matplotlib is slow to import: only where a figure is drawn
    from matplotlib.figure import Figure

    figure = Figure(figsize=size, layout="constrained")
    return figure, figure.add_subplot()


def _legend(figure: Any) -> None:
    # beside the curves, not on them
    figure.legend(loc="outside right upper", fontsize=LEGEND_FONT_SIZE)


def profile_figure(
    profiles: Mapping[str, np.ndarray], bands: Mapping[str, np.ndarray], title: str, xlabel: str
) -> Any:
    """rliable's performance profile plot on an Agg figure, each line styled by
    :func:`~hgrail_bench.analysis.styles.line_styles` (rliable's palette repeats after 10)."""
    # rliable (scipy, arch) is slow to import: only where intervals are computed
    from rliable import plot_utils

    figure, axes = _figure((10, legend_height(len(profiles), 4)))
    styles = line_styles(profiles)
    plot_utils.plot_performance_profiles(
        dict(profiles),
        aggregate.PROFILE_TAUS,
        performance_profile_cis=dict(bands),
        ax=axes,
        colors={name: style.color for name, style in styles.items()},
        linestyles={name: style.linestyle for name, style in styles.items()},
        xlabel=xlabel,
        ylabel="fraction of (seed, task) runs above",
        labelsize="medium",
        ticklabelsize="medium",
    )
    axes.set_title(title)
    _legend(figure)
    return figure


def curve_figure(
    epochs: Sequence[int],
    iqm: Mapping[str, np.ndarray],
    bands: Mapping[str, np.ndarray],
    title: str,
) -> Any:
    """rliable's sample-efficiency curve plot on an Agg figure."""
    # rliable (scipy, arch) is slow to import: only where intervals are computed
    from rliable import plot_utils

    figure, axes = _figure()
    plot_utils.plot_sample_efficiency_curve(
        np.asarray(epochs),
        dict(iqm),
        dict(bands),
        algorithms=list(iqm),
        ax=axes,
        xlabel="epoch",
        ylabel="IQM task competence",
        labelsize="medium",
        ticklabelsize="medium",
    )
    axes.set_ylim(-0.02, 1.02)
    axes.set_title(title)
    _legend(figure)
    return figure


def size_figure(
    by_size: Mapping[str, Mapping[str, dict[str, aggregate.Interval]]], title: str
) -> Any:
    """The mean final task competence against the world's number of buttons, one line per
    row with its 95% CI as error bars."""
    figure, axes = _figure((8, 4))
    sizes = list(by_size)
    rows: list[str] = []
    for by_row in by_size.values():
        rows += [r for r in by_row if r not in rows]
    styles = line_styles(rows)
    for row in rows:
        shown = [n for n in sizes if row in by_size[n]]
        means = [by_size[n][row]["mean"] for n in shown]
        points = np.array([m.point for m in means])
        errors = np.array([[m.point - m.lo for m in means], [m.hi - m.point for m in means]])
        axes.errorbar(
            [int(n) for n in shown],
            points,
            yerr=errors,
            label=row,
            capsize=3,
            marker="o",
            **styles[row].as_kwargs(),
        )
    axes.set_xticks([int(n) for n in sizes])
    axes.set_xlabel("buttons in the world")
    axes.set_ylabel("final task competence (mean)")
    axes.set_ylim(-0.02, 1.02)
    axes.set_title(title)
    _legend(figure)
    return figure


def improvement_figure(improvement: Mapping[tuple[str, str], aggregate.Interval]) -> Any:
    """rliable's probability-of-improvement plot on an Agg figure."""
    # rliable (scipy, arch) is slow to import: only where intervals are computed
    from rliable import plot_utils

    figure, axes = _figure((6, 0.6 + 0.45 * len(improvement)))
    points = {f"{x},{y}": v.point for (x, y), v in improvement.items()}
    bands = {f"{x},{y}": np.array([[v.lo], [v.hi]]) for (x, y), v in improvement.items()}
    # rliable writes "Algorithm X / Y" above the axes, where a title would go: the metric is
    # named on the x axis instead
    plot_utils.plot_probability_of_improvement(
        points,
        bands,
        ax=axes,
        xlabel="P(X > Y), final task competence",
        labelsize="medium",
        ticklabelsize="medium",
    )
    return figure


# -- the commands -----------------------------------------------------------------------------


def _aggregates(runs: Mapping[str, SuiteRun], bootstrap: int) -> dict[str, Any]:
    """Every aggregate of the rows of ``runs``: scores, estimates, by depth, improvement."""
    tasks = next(iter(runs.values())).tasks
    scores = {m: aggregate.score_matrices(final_scores(runs, m), tasks) for m in METRICS}
    estimates = {m: aggregate.interval_estimates(s.matrices, bootstrap) for m, s in scores.items()}
    depths = aggregate.depth_scores(depth_final_scores(runs, "task_competence"), tasks)
    by_depth = {d: aggregate.interval_estimates(s.matrices, bootstrap) for d, s in depths.items()}
    task = estimates["task_competence"]
    order = sorted(task, key=lambda row: (-task[row]["IQM"].point, row))
    improvement_reps = min(bootstrap, aggregate.IMPROVEMENT_REPS)
    improvement = aggregate.probability_of_improvement(
        scores["task_competence"].matrices, order, improvement_reps
    )
    found: dict[str, Any] = {
        "scores": scores,
        "estimates": estimates,
        "depth_scores": depths,
        "by_depth": by_depth,
        "improvement": improvement,
    }
    if len(set(task_sizes(runs).values())) > 1:  # worlds of several sizes (scale, hard-*)
        sizes = aggregate.depth_scores(size_final_scores(runs, "task_competence"), tasks)
        found["size_scores"] = dict(sorted(sizes.items(), key=lambda item: int(item[0])))
        found["by_size"] = {
            n: aggregate.interval_estimates(s.matrices, bootstrap)
            for n, s in found["size_scores"].items()
        }
    return found


def _print(found: Mapping[str, Any], title: str, console: Console) -> None:
    console.print(aggregate_table(found["estimates"], found["scores"], title))
    if found["depth_scores"]:
        console.print(depth_table(found["by_depth"], found["depth_scores"]))
    if found.get("size_scores"):
        console.print(size_table(found["by_size"], found["size_scores"]))
    if found["improvement"]:
        console.print(improvement_table(found["improvement"], found["scores"]["task_competence"]))


def _as_json(found: Mapping[str, Any]) -> dict[str, Any]:
    def estimates(by_row: Mapping[str, Mapping[str, aggregate.Interval]]) -> dict[str, Any]:
        return {row: {k: v.as_dict() for k, v in stats.items()} for row, stats in by_row.items()}

    out = {
        "method": "rliable stratified bootstrap, 95% percentile intervals, global seed 0",
        "tasks": {m: s.tasks for m, s in found["scores"].items()},
        "seeds": {m: s.seeds for m, s in found["scores"].items()},
        "final": {m: estimates(e) for m, e in found["estimates"].items()},
        "final_task_competence_by_depth": {
            d: {"tasks": found["depth_scores"][d].tasks, "systems": estimates(e)}
            for d, e in found["by_depth"].items()
        },
        "probability_of_improvement": [
            {"x": x, "y": y, **v.as_dict()} for (x, y), v in found["improvement"].items()
        ],
    }
    if "by_size" in found:
        out["final_task_competence_by_size"] = {
            n: {"tasks": found["size_scores"][n].tasks, "systems": estimates(e)}
            for n, e in found["by_size"].items()
        }
    return out


def write_plots(runs: Mapping[str, SuiteRun], found: Mapping[str, Any], out: Path) -> list[Path]:
    """The rliable-style plots of the aggregates under ``out``: performance profiles of the
    final task and skill competence, the IQM task-competence curve, the probability of
    improvement."""
    written = []
    for metric, label in METRICS.items():
        s = found["scores"][metric]
        if not s.matrices:
            continue
        reps = min(aggregate.CURVE_REPS, runs_bootstrap(runs))
        profiles, bands = aggregate.performance_profiles(s.matrices, reps)
        title = f"Performance profile, final {label} ({len(s.tasks)} tasks x {s.seeds} seeds)"
        written.append(out / f"performance_profile_{metric}.png")
        save_figure(profile_figure(profiles, bands, title, f"final {label} (tau)"), written[-1])
    seeds = found["scores"]["task_competence"].seeds
    epochs, curves = _curves(runs, seeds)
    if curves and epochs:
        reps = min(aggregate.CURVE_REPS, runs_bootstrap(runs))
        iqm, bands = aggregate.aggregate_curves(curves, reps)
        tasks = len(found["scores"]["task_competence"].tasks)
        title = f"IQM task competence across {tasks} tasks x {seeds} seeds (95% stratified CI)"
        written.append(out / "aggregate_curve_task_competence.png")
        save_figure(curve_figure(epochs, iqm, bands, title), written[-1])
    if found.get("by_size"):
        tasks = len(found["scores"]["task_competence"].tasks)
        title = f"Final task competence against the world's size ({tasks} tasks x {seeds} seeds)"
        written.append(out / "final_task_competence_by_size.png")
        save_figure(size_figure(found["by_size"], title), written[-1])
    if found["improvement"]:
        written.append(out / "probability_of_improvement.png")
        save_figure(improvement_figure(found["improvement"]), written[-1])
    return written


def runs_bootstrap(runs: Mapping[str, SuiteRun]) -> int:
    return min(run.bootstrap for run in runs.values())


def report_suite(root: Path, console: Console) -> None:
    """Print a suite's per-task table and its aggregates; write ``aggregate.json`` and the
    plots under ``root/plots/``."""
    run = load_suite_run(root)
    console.print(suite_table(run.suite, run.summaries))
    runs = {str(root): run}
    found = _aggregates(runs, run.bootstrap)
    _print(found, f"Suite {run.suite.name}, across tasks and seeds", console)
    atomic_write_json(root / "aggregate.json", _as_json(found))
    written = write_plots(runs, found, root / "plots")
    plots = root / "plots"
    console.print(
        f"aggregates: {root / 'aggregate.json'}; plots: {len(written)} PNG files in {plots}"
    )


def compare_suites(roots: Sequence[Path], console: Console) -> None:
    """The aggregates of several suite directories side by side (rows ``dir/system``); they
    must hold the same tasks, each of one protocol."""
    runs = {str(root): load_suite_run(root) for root in roots}
    first = runs[str(roots[0])]
    for name, run in runs.items():
        if run.tasks != first.tasks:
            raise UserError(
                f"{name}: its tasks differ from {roots[0]}'s; only suites of the same tasks compare"
            )
        for task in run.tasks:
            where = first_difference(
                protocol_part(first.suite.tasks[task]), protocol_part(run.suite.tasks[task])
            )
            if where is not None:
                raise UserError(
                    f"{name}: task {task}'s protocol differs from {roots[0]}'s at {where}"
                )
    found = _aggregates(runs, runs_bootstrap(runs))
    _print(found, f"Comparison across {len(first.tasks)} tasks", console)
