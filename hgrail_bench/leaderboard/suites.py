"""Suite submissions: one system's raw records on every task of an official suite, checked task
by task as a protocol submission is (:mod:`hgrail_bench.leaderboard.submissions`) and scored across
the tasks with rliable, as ``hgrail-bench report`` scores a suite directory.

A suite submission is one JSON file::

    {"format": 2, "name": "...", "system": "...", "suite": "random-test",
     "tasks": {task: {"config": {resolved config}, "config_hash": "...",
                      "versions": {package: version}, "git_commit": "..." | null,
                      "runs": [per-seed raw records, ...], "code": {...}}, ...}}

Each task holds what a protocol submission holds, taken from ``tasks/<task>/`` of the suite
directory (its ``config.yaml``, ``manifest.json`` and ``raw/<system>/``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..analysis import aggregate
from ..analysis.suite_report import (
    METRICS,
    SuiteRun,
    depth_final_scores,
    final_scores,
    format_interval,
)
from ..envs.graphs import graph_depth
from ..errors import UserError
from ..harness.config import RunConfig
from ..harness.machine import cpu_identity
from ..harness.metrics import summarize
from ..harness.run_records import load_records, load_run_config
from ..harness.storage import load_json, safe_filename
from ..harness.suites import Suite
from ..records import SuiteSubmission
from ..records.submission import name_problem
from .schema import (
    FORMAT,
    PREVIOUS_FORMATS,
    SubmissionError,
    check_records,
    checked_config,
    code_label,
    is_privileged,
    mismatch,
    official_suites,
    run_code,
    system_source,
    write_submission,
)
from .tables import (
    Column,
    TrackRanking,
    markdown_tables,
    verification_cell,
)
from .tracks import (
    GIVEN,
    LEARNT,
    PRIVILEGED,
    TRACK_COLUMNS,
    Track,
    entry_fields,
    refuse_identical_seeds,
)

#: how a suite's entries are ranked, stated on the Markdown table and the HTML page
SUITE_RANKING_RULE = (
    "One table per track (learnt skills, given skills, privileged; docs/metrics.md, Tracks), "
    "each with its ranking rule. Privileged systems (told the dependency graph, such as the "
    "oracle) are bounds, not ranked."
)
#: what the numbers of a suite's table are, under its ranking rule
SUITE_METHOD = (
    "rliable, as `hgrail-bench report` of a suite directory computes them: the IQM and the "
    "mean over every (seed, task) final score with 95% stratified-bootstrap intervals (seeds "
    "resampled within each task); seeds: per task, the fewest any task has (rliable needs a "
    "full seeds x tasks matrix); by goal depth: the mean over the (seed, task) scores of the "
    "goals of that depth, over the tasks whose graph has it."
)


def _official_suite(where: Path, name: Any, official_dir: Path | None) -> Suite:
    official = official_suites(official_dir)
    if not isinstance(name, str) or name not in official:
        known = ", ".join(official) or "none found"
        raise SubmissionError(where, f"suite {name!r} is not an official suite (official: {known})")
    return official[name]


def _same_tasks(where: Path, held: Sequence[str], suite: Suite) -> None:
    """Refuse anything but exactly the suite's tasks, naming the first missing or extra."""
    missing = [task for task in suite.tasks if task not in held]
    if missing:
        raise SubmissionError(
            where,
            f"task {missing[0]} of {suite.name} is missing "
            f"({len(suite.tasks) - len(missing)} of its {len(suite.tasks)} tasks are there)",
        )
    extra = [task for task in held if task not in suite.tasks]
    if extra:
        raise SubmissionError(where, f"task {extra[0]} is not a task of the official {suite.name}")


def submit_suite(
    suite_dir: Path, system: str, out: Path | None, name: str, official_dir: Path | None = None
) -> Path:
    """Write the submission of one system of a finished suite directory (``suite.json`` and
    ``tasks/<task>/``) of an official suite; every task of the suite, each finished.

    :param out: the file, or a folder to write ``<name>_<suite>_<system>.json.gz`` in;
        ``None`` for the repository's ``leaderboard/submissions/``.
    :param official_dir: where ``suites/<suite>.yaml`` is (default: the repo's configs/).
    :return: the path written.
    :raises SubmissionError: naming the suite directory, the task and what is wrong.
    """
    if (why := name_problem(name.strip())) is not None:  # the model's rule, before reading
        raise UserError(f"the submission name {why} (one line of printable text)")
    manifest = load_json(suite_dir / "suite.json")
    if not isinstance(manifest, dict) or not isinstance(manifest.get("tasks"), dict):
        raise SubmissionError(suite_dir, "suite.json is corrupt: no 'tasks' mapping")
    suite = _official_suite(suite_dir, manifest.get("suite"), official_dir)
    _same_tasks(suite_dir, list(manifest["tasks"]), suite)
    tasks = {
        task: _task_results(suite_dir, task, system, reference, suite.name)
        for task, reference in suite.tasks.items()
    }
    submission = {
        "format": FORMAT,
        "name": name.strip(),
        "system": system,
        "suite": suite.name,
        "tasks": tasks,
        "cpu": cpu_identity(),
    }
    stem = "_".join(safe_filename(part) for part in (name, suite.name, system))
    return write_submission(submission, out, stem)


def _task_results(
    suite_dir: Path, task: str, system: str, reference: RunConfig, suite: str
) -> dict[str, Any]:
    """One task's part of a suite submission, from ``tasks/<task>/``."""
    task_dir = suite_dir / "tasks" / task
    if not (task_dir / "config.yaml").is_file():
        raise SubmissionError(suite_dir, f"task {task} has not run ({task_dir} has no config)")
    config = load_run_config(task_dir)
    if system not in config.systems:
        known = ", ".join(config.systems)
        raise SubmissionError(suite_dir, f"task {task} has no system {system!r} (it has: {known})")
    why = mismatch(config, reference, f"the official {suite} task")
    if why is None and config.seed != reference.seed:
        why = f"runs base seed {config.seed}, the official {suite} task {reference.seed}"
    if why is not None:
        raise SubmissionError(suite_dir, f"task {task} {why}")
    finished = [
        r
        for r in load_records(task_dir, config)[system]
        if r.get("epochs_done") == config.protocol.epochs
    ]
    if len(finished) < config.seeds:
        raise SubmissionError(
            suite_dir,
            f"task {task} is unfinished: {len(finished)} of {config.seeds} seeds of {system}; "
            "finish the suite's run first",
        )
    refuse_identical_seeds(system, finished, f"task {task}: ")  # tracks: deterministic agents
    manifest = load_json(task_dir / "manifest.json")
    if not isinstance(manifest, dict) or not isinstance(manifest.get("versions"), dict):
        raise SubmissionError(suite_dir, f"task {task}: manifest.json has no package versions")
    return {
        "config": config.resolved(),
        "config_hash": config.config_hash(),
        "versions": manifest["versions"],
        "git_commit": manifest.get("git_commit"),
        "runs": finished,
        "code": run_code(task_dir, config, system),
    }


# -- verification -----------------------------------------------------------------------------


def verify_suite(
    path: Path, data: Mapping[str, Any], parsed: SuiteSubmission, official_dir: Path | None = None
) -> dict[str, Any]:
    """Check a suite submission (read by :func:`hgrail_bench.leaderboard.submissions.verify`:
    ``data`` as JSON, ``parsed`` validated by its model) and score it.

    Checks: format 2; the suite is official; the submission holds exactly its tasks; every
    task passes the checks of a protocol submission against the official task's config
    (:func:`~hgrail_bench.leaderboard.schema.check_records`: hash, backend, world, protocol,
    base seed, at least its seeds, every seed's records); the system runs with the same type and
    parameters in every task. Each task is summarised under the official metric settings
    from its raw records alone, and the tasks are aggregated by :func:`suite_aggregates`.
    Re-runs are :func:`hgrail_bench.leaderboard.submissions.verify`'s (seeds of every task: a task's
    runs copied into another do not re-run there).

    :return: ``{"file", "name", "system", "type", "privileged", "legacy", "git_commit",
        "commits", "protocol": None, "suite", "code", "code_label", "tasks", "seeds",
        "rerun", "task_summaries", "scores", "final", "by_depth"}``: ``commits`` are the
        tasks' distinct commits, ``rerun`` maps a task to the seeds re-run (none here),
        ``seeds`` is the fewest any task has, the rest as :func:`suite_aggregates` returns them.
    :raises SubmissionError: naming the file, the task and the reason.
    """
    if parsed.format not in (FORMAT, *PREVIOUS_FORMATS):
        raise SubmissionError(path, f"a suite submission is format {FORMAT}, not {parsed.format}")
    suite = _official_suite(path, parsed.suite, official_dir)
    tasks = data["tasks"]
    _same_tasks(path, list(parsed.tasks), suite)
    system = parsed.system
    configs: dict[str, RunConfig] = {}
    summaries: dict[str, dict[str, Any]] = {}
    for task, reference in suite.tasks.items():
        where, results = f"task {task}: ", parsed.tasks[task]
        config = checked_config(path, results, where)
        runs = tasks[task]["runs"]
        label = f"{suite.name} task"
        check_records(path, config, reference, label, system, results, runs, where)
        _check_same_system(path, system, task, config, configs)
        configs[task] = config
        # Score under the official metric settings, seeds in their order (as a run stores them).
        scoring = config.model_copy(update={"metrics": reference.metrics})
        ordered = sorted(runs, key=lambda run: run["seed_index"])
        summaries[task] = summarize(scoring, {system: ordered})[system]
    bootstrap = min(reference.metrics.bootstrap for reference in suite.tasks.values())
    found = suite_aggregates(suite, configs, system, summaries, bootstrap)
    kind = next(iter(configs.values())).system_type(system)
    commits = [parsed.tasks[t].git_commit for t in suite.tasks]
    known = sorted({c for c in commits if c})
    source = system_source(kind)
    return {
        "file": str(path),
        "name": data["name"],
        "system": system,
        "type": kind,
        "privileged": is_privileged(kind),
        "legacy": False,
        "git_commit": known[0] if len(known) == 1 and all(commits) else None,
        "commits": known,
        "protocol": None,
        "suite": suite.name,
        "source": source,
        "code_label": code_label(source),
        "tasks": list(suite.tasks),
        "seeds": found["scores"]["task_competence"].seeds,
        "rerun": {},
        "task_summaries": summaries,
        **entry_fields(kind, [r for t in suite.tasks for r in tasks[t]["runs"]]),  # tracks
        **found,
    }


def _check_same_system(
    path: Path, system: str, task: str, config: RunConfig, before: Mapping[str, RunConfig]
) -> None:
    """One system, one setting across the suite: refuse parameters tuned per task."""
    if not before:
        return
    first, reference = next(iter(before.items()))
    # type and parameters, not the code identity (a resumed suite may span commits)
    setting = (config.system_type(system), config.system_params(system))
    if setting != (reference.system_type(system), reference.system_params(system)):
        raise SubmissionError(
            path,
            f"task {task}: system {system!r} runs with other settings than in task {first} "
            "(a suite entry runs one setting on every task)",
        )


def suite_aggregates(
    suite: Suite,
    configs: Mapping[str, RunConfig],
    system: str,
    summaries: Mapping[str, Mapping[str, Any]],
    bootstrap: int,
) -> dict[str, Any]:
    """The suite report's aggregates of one system (:mod:`hgrail_bench.analysis.suite_report`): the
    same score matrices and rliable estimates, from the tasks' summaries.

    :param configs: task -> the submitted config.
    :param summaries: task -> the system's entry of :func:`~hgrail_bench.harness.metrics.summarize`.
    :param bootstrap: resamples of the interval estimates (the suite's ``metrics.bootstrap``).
    :return: ``{"scores": metric -> aggregate.Scores, "final": metric -> {"IQM", "mean"}
        intervals, "by_depth": depth -> {"tasks": [...], "IQM", "mean"}}`` (task competence by
        goal depth, over the tasks whose graph has that depth).
    """
    only = {
        task: c.model_copy(update={"systems": {system: c.systems[system]}})
        for task, c in configs.items()
    }
    run = SuiteRun(
        Path(suite.name),
        Suite(suite.name, suite.purpose, only),
        {task: {"systems": {system: dict(summary)}} for task, summary in summaries.items()},
    )
    runs = {suite.name: run}
    scores = {m: aggregate.score_matrices(final_scores(runs, m), run.tasks) for m in METRICS}
    final = {
        m: aggregate.interval_estimates(s.matrices, bootstrap)[system] for m, s in scores.items()
    }
    depths = aggregate.depth_scores(depth_final_scores(runs, "task_competence"), run.tasks)
    by_depth = {
        depth: {"tasks": s.tasks, **aggregate.interval_estimates(s.matrices, bootstrap)[system]}
        for depth, s in depths.items()
        if s.matrices
    }
    out = {"scores": scores, "final": final, "by_depth": by_depth}
    sizes = {task: str(c.task().n) for task, c in configs.items()}
    if len(set(sizes.values())) > 1:  # a suite of worlds of several sizes (scale, hard-*)
        finals = final_scores(runs, "task_competence")
        per_size = {
            row: {
                task: {sizes[task]: [float(v or 0.0) for v in seeds]}
                for task, seeds in by_task.items()
            }
            for row, by_task in finals.items()
        }
        out["by_size"] = {
            size: {"tasks": s.tasks, **aggregate.interval_estimates(s.matrices, bootstrap)[system]}
            for size, s in aggregate.depth_scores(per_size, run.tasks).items()
            if s.matrices
        }
    return out


# -- the table --------------------------------------------------------------------------------


def describe_suite(suite: Suite) -> str:
    """One line: the suite's purpose, its tasks and their protocol."""
    configs = list(suite.tasks.values())

    def joined(values: Sequence[Any]) -> str:
        return "/".join(str(v) for v in dict.fromkeys(values))

    depths = sorted({graph_depth(g) for c in configs for _, g in c.task().schedule.entries})
    sizes = sorted({c.task().n for c in configs})
    worlds = f", worlds of {joined(sizes)} buttons" if len(sizes) > 1 else ""
    return (
        f"{suite.purpose}: {len(configs)} tasks (graphs of depth {joined(depths)}{worlds}), "
        f"{joined([c.protocol.epochs for c in configs])} epochs, at least "
        f"{joined([c.seeds for c in configs])} seeds per task, "
        f"{joined([c.backend for c in configs])} backend"
    )


def suite_depths(entries: Sequence[Mapping[str, Any]]) -> dict[str, int]:
    """Every goal depth of the entries' aggregates, with how many tasks have it."""
    found = {d: len(v["tasks"]) for e in entries for d, v in e["by_depth"].items()}
    return {d: found[d] for d in sorted(found, key=int)}


def suite_sizes(entries: Sequence[Mapping[str, Any]]) -> dict[str, int]:
    """Every world size (buttons) of the entries' aggregates, with how many tasks have it
    (none for a suite of one size)."""
    found = {n: len(v["tasks"]) for e in entries for n, v in e.get("by_size", {}).items()}
    return {n: found[n] for n in sorted(found, key=int)}


def _estimate_header(metric: str, statistic: str) -> str:
    return f"{METRICS[metric]}: {statistic} of final [95% CI]"


SUITE_AUC_HEADER = "task competence: AUC, mean over tasks"


def suite_columns(
    depths: Mapping[str, int], sizes: Mapping[str, int] | None = None
) -> list[Column]:
    """The suite table's columns, each header naming its metric and statistic; the Markdown
    table and the HTML page show the same."""

    def estimate(metric: str, statistic: str) -> Column:
        return (
            _estimate_header(metric, statistic),
            lambda e: format_interval(e["final"][metric][statistic]),
        )

    def at_depth(depth: str, tasks: int) -> Column:
        return (
            f"task competence: final at goal depth {depth} ({tasks} tasks), mean [95% CI]",
            lambda e: format_interval(e["by_depth"].get(depth, {}).get("mean")),
        )

    def at_size(size: str, tasks: int) -> Column:
        return (
            f"task competence: final in worlds of {size} buttons ({tasks} tasks), mean [95% CI]",
            lambda e: format_interval(e.get("by_size", {}).get(size, {}).get("mean")),
        )

    return [
        ("name", lambda e: e["name"]),
        ("system", lambda e: e["system"]),
        ("code", lambda e: e["code_label"]),
        ("tasks", lambda e: str(len(e["tasks"]))),
        ("seeds per task", lambda e: str(e["seeds"])),
        *TRACK_COLUMNS,
        estimate("task_competence", "IQM"),
        estimate("task_competence", "mean"),
        *[at_depth(depth, tasks) for depth, tasks in depths.items()],
        *[at_size(size, tasks) for size, tasks in (sizes or {}).items()],
        (SUITE_AUC_HEADER, lambda e: f"{mean_over_tasks(e, 'auc'):.2f}"),
        estimate("skill_competence", "IQM"),
        estimate("skill_competence", "mean"),
        ("verified (seeds re-run per task, when, CPU)", verification_cell),
    ]


def ranked_suite(entries: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """Entries by the IQM over every (seed, task) run of the final task competence (ties: its
    mean, then the name)."""

    def key(entry: Mapping[str, Any]) -> tuple:
        task = entry["final"]["task_competence"]
        return (-task["IQM"].point, -task["mean"].point, entry["name"])

    return sorted(entries, key=key)


def mean_over_tasks(entry: Mapping[str, Any], metric: str) -> float:
    """The mean over the suite's tasks of a task-competence metric's mean over seeds
    (``auc``, ``epochs_to_90``)."""
    summaries = entry["task_summaries"].values()
    return float(np.mean([s["task_competence"][metric]["mean"] for s in summaries]))


def ranked_suite_by_auc(entries: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """Entries by the mean over tasks of the task-competence AUC (ties: fewer epochs to 90%,
    first hit, mean over tasks; then the name): sample efficiency."""

    def key(entry: Mapping[str, Any]) -> tuple:
        return (
            -mean_over_tasks(entry, "auc"),
            mean_over_tasks(entry, "epochs_to_90"),
            entry["name"],
        )

    return sorted(entries, key=key)


#: each track's order and rule on a suite's tables
SUITE_RANKINGS: dict[Track, TrackRanking] = {
    LEARNT: TrackRanking(
        "Ranked by the IQM over every (seed, task) run of the final task competence (ties: "
        "its mean, then the name); both perceptions are ranked together (the perception "
        "column).",
        ranked_suite,
        _estimate_header("task_competence", "IQM"),
    ),
    GIVEN: TrackRanking(
        "Ranked by the mean over tasks of the task-competence AUC (mean over seeds), that is "
        "sample efficiency, since the final level saturates (ties: fewer epochs to 90%, first "
        "hit, mean over tasks; then the name).",
        ranked_suite_by_auc,
        SUITE_AUC_HEADER,
    ),
    PRIVILEGED: TrackRanking(
        "Bounds, not ranked (listed by the IQM of the final).",
        ranked_suite,
        _estimate_header("task_competence", "IQM"),
    ),
}


def suite_best_by_depth(entries: Sequence[Mapping[str, Any]]) -> dict[str, tuple[float, str]]:
    """For each goal depth (and world size, keyed ``"N buttons"``), the best mean final task
    competence of ``entries`` over the tasks that have it, and the entry that has it
    (``name / system``)."""
    best: dict[str, tuple[float, str]] = {}
    for entry in entries:
        found_at = {
            **entry["by_depth"],
            **{f"{n} buttons": v for n, v in entry.get("by_size", {}).items()},
        }
        for key, found in found_at.items():
            value = float(found["mean"].point)
            if key not in best or value > best[key][0]:
                best[key] = (value, f"{entry['name']} / {entry['system']}")
    return best


def suite_level(suite: Suite) -> float:
    """What counts as solving a goal in the suite: its tasks' threshold (the lowest)."""
    return min(c.metrics.threshold for c in suite.tasks.values())


def suite_section(suite: Suite, entries: Sequence[Mapping[str, Any]]) -> list[str]:
    """The Markdown section of one official suite with entries: one table per track."""
    lines = [f"## Suite {suite.name}", "", describe_suite(suite) + ".", ""]
    lines += [f"{SUITE_RANKING_RULE} Numbers: {SUITE_METHOD}", ""]
    columns = suite_columns(suite_depths(entries), suite_sizes(entries))
    return lines + markdown_tables(
        entries,
        columns,
        f"suite {suite.name}",
        SUITE_RANKINGS,
        suite_best_by_depth,
        suite_level(suite),
    )
