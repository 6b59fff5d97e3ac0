"""The results tables of ``README.md`` and ``docs/``, generated from the leaderboard's
submissions rather than typed.

A results table in a Markdown file is a *block*: a marker naming what it shows, the table,
and a closing marker::

    <!-- results:protocol rows=exp1/hgrail,exp1/mgrail columns=task.final,skill.final -->
    | system | task competence: final [95% CI] | skill competence: final [95% CI] |
    |---|---|---|
    | hgrail | 0.92 [0.88, 0.96] | 0.96 [0.93, 0.98] |
    ...
    <!-- /results -->

``hgrail-bench docs`` re-scores every submission in ``leaderboard/submissions/`` from its raw
records (:func:`~hgrail_bench.leaderboard.submissions.verify`, the leaderboard's own numbers),
writes the figures the tables read to ``docs/results/figures.json`` (each file's SHA-256 beside
them), and rewrites every block; ``--cached`` rewrites the blocks from ``figures.json`` alone, and
``--check`` fails when a submission changed since ``figures.json`` or a committed block differs
from what it regenerates to (``tests/test_results_docs.py`` runs it).

Three kinds of block read the submissions (``key=value`` arguments, lists comma-separated, no
spaces):

- ``results:protocol``: entries of the official protocols (``exp1``, ``exp2``), one row each.
  ``rows=`` lists them as ``NAME/SYSTEM`` (``NAME`` an entry's name, or a protocol for its
  reference entry ``reference-PROTOCOL``), or ``protocols=exp1,exp2`` with ``track=`` (``learnt``,
  ``given``, ``privileged``) takes every entry of those protocols in that track, in the
  leaderboard's order, so that new submissions join the table by themselves. ``columns=``:
  ``[PROTOCOL:]CURVE.METRIC``, with ``CURVE`` one of ``task``, ``skill``, ``train`` or a
  readout of the summary (``curriculum_recall``), and ``METRIC`` a key of the metric table
  (:data:`~hgrail_bench.harness.metrics.METRICS`), ``iqm`` (of final), ``depth`` (final by goal
  depth) or ``goals`` (final, one column per goal; ``goals.epochs_to_90``, that metric); ``seeds``,
  ``track``, ``first_skill`` (skill competence at epoch 0). With ``PROTOCOL:`` a row is a system,
  and its cell that protocol's reference entry's (``-`` where there is none).
- ``results:paired``: the reference entries of one protocol (``protocol=exp1``) named in
  ``systems=``, every pair compared on the final task competence of their shared seeds
  (paired bootstrap of the mean difference, Wilcoxon signed-rank, Holm over the block's pairs;
  :mod:`~hgrail_bench.analysis.paired`) with rliable's probability of improvement.
- ``results:suite``: entries of an official suite (``suite=random-test``), rows as above
  (``NAME/SYSTEM`` or ``track=``). ``columns=``: ``CURVE.IQM`` and ``CURVE.mean`` (of the final
  competence over every (seed, task) run, with the stratified-bootstrap CI), ``task.depths``
  (one column per goal depth), ``task.sizes`` (one per world size, for a suite of several)
  and ``CURVE.METRIC`` (the mean over tasks of a metric's mean
  over seeds).

Eleven kinds of block read committed files instead (paths from the repository's root), each
recomputed from its files every time (a second or two), so that ``--cached`` needs nothing
stored for them:

- ``results:run``: a run directory's systems (``dirs=DIR``), or several runs' side by side
  (``dirs=DIR:LABEL,DIR:LABEL``: a row per system and run, with a ``backend`` column of the
  labels), scored from the raw records as ``hgrail-bench report`` scores them; ``systems=``
  picks and orders the rows (default: the configs' order), ``columns=`` as a protocol block's
  (``seeds``, ``CURVE.METRIC``, ``CURVE.iqm``, ``CURVE.depth``).
- ``results:retention``: ``hgrail-bench evaluate``'s records under ``dir=``
  (``SYSTEM/seed_KKK.json``), the final agents' task and skill competence where they were
  trained and where they were evaluated, and the share kept (``systems=``;
  ``labels=kinematic:twin,robosuite:robot`` names the backends).
- ``results:tuning``: ``hgrail-bench tuning --json``'s file (``file=``).
- ``results:seeds``: the first seeds of reference submissions side by side, one value per seed
  (``systems=``, ``rows=PROTOCOL:CURVE.METRIC``, ``seeds=PROTOCOL:K``; ``CURVE.before`` and
  ``CURVE.after``: the mean of the evaluations just before and after the first change), read
  from their files in ``leaderboard/submissions/``.
- ``results:kinematic-bench``: ``hgrail-bench bench --backend kinematic --json``'s runs
  (``file=``, a list of runs or one), median (range), against the targets they record.
- ``results:robot-bench``, ``results:fidelity``: ``hgrail-bench bench --backend robosuite
  --json``'s runs (``file=``, a list of runs or one): speed and tracking, median (range);
  the twin's fidelity per family of action sequences (the runs must agree).
- ``results:learners``: ``hgrail-bench bench --learners --json`` (``file=``).
- ``results:scale-bench``: ``hgrail-bench bench --scale --json`` (``file=``).
- ``results:runs``: ``hgrail-bench bench --runs NAMES --json``'s timed runs (``file=``, a list of
  benches or one): per benchmark, the wall and CPU time, median (range), with the
  references and the records' agreement with the reference entries.
- ``results:audit``: ``hgrail-bench audit FILES --json``'s file (``file=``): the motor-remap
  audit of each entry, its seeds and remaps, its finals submitted and remapped, the verdict.
"""

from __future__ import annotations

import itertools
import json
import re
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ..analysis import paired
from ..analysis.report import (
    Submitted,
    depth_header,
    depth_keys,
    format_agg,
    format_depths,
    load_records,
    load_run_config,
    seed_cell,
)
from ..errors import UserError
from ..harness import untrusted
from ..harness.config import RunConfig
from ..harness.evaluate import retention_table
from ..harness.metrics import CURVES, METRIC, eval_curve, seed_metrics, summarize
from ..harness.storage import atomic_write_text
from .ledger import DEFAULT_MIN_SEEDS, trusted_lines
from .references import read_submitted
from .submissions import (
    OFFICIAL,
    OFFICIAL_SUITES,
    PROTOCOL_RANKINGS,
    apply_ledger,
    escape_cell,
    markdown_text,
    official_configs,
    submission_files,
    verify,
)
from .suites import SUITE_RANKINGS
from .tables import scores_by_seed
from .tracks import GIVEN, LEARNT, PRIVILEGED, TRACKS, Track, track_of

#: where the figures live, from the repository root
FIGURES = Path("docs") / "results" / "figures.json"
#: the Markdown files whose blocks are generated, from the repository root
DOC_FILES = ("README.md", "docs/*.md")

BLOCK = re.compile(
    r"^(?P<indent> *)<!-- results:(?P<kind>[\w-]+)(?P<args>[^\n]*?) -->\n"
    r"(?P<body>.*?)^(?P=indent)<!-- /results -->$",
    re.M | re.S,
)
#: ``task`` -> ``task_competence``: the short names of the curves in ``columns=``
SHORT = {"task": "task_competence", "skill": "skill_competence", "train": "train_success"}
TRACK_NAMES: dict[str, Track] = {"learnt": LEARNT, "given": GIVEN, "privileged": PRIVILEGED}


# -- the figures ------------------------------------------------------------------------------


def _without_per_seed(value: Any) -> Any:
    """A summary without its ``per_seed`` lists (no table shows them; ``report --per-seed``
    reads the records)."""
    if isinstance(value, dict):
        return {k: _without_per_seed(v) for k, v in value.items() if k != "per_seed"}
    return value


def _interval(value: Any) -> list[float] | None:
    return None if value is None else [value.point, value.lo, value.hi]


def _figures_of(entry: Mapping[str, Any]) -> dict[str, Any]:
    """What the tables read of one verified entry."""
    out: dict[str, Any] = {
        key: entry.get(key) for key in ("file", "sha256", "name", "system", "seeds", "verified")
    }
    out["track"] = track_of(entry)
    out["first_skill_competence"] = entry["first_skill_competence"]
    if entry.get("suite"):
        out["suite"] = entry["suite"]
        out["tasks"] = len(entry["tasks"])
        out["final"] = {
            curve: {stat: _interval(v) for stat, v in stats.items()}
            for curve, stats in entry["final"].items()
        }
        out["by_depth"] = {
            depth: {"tasks": len(v["tasks"]), "mean": _interval(v.get("mean"))}
            for depth, v in entry["by_depth"].items()
        }
        if "by_size" in entry:  # worlds of several sizes
            out["by_size"] = {
                size: {"tasks": len(v["tasks"]), "mean": _interval(v.get("mean"))}
                for size, v in entry["by_size"].items()
            }
        summaries = list(entry["task_summaries"].values())
        out["over_tasks"] = {
            curve: {
                key: sum(s[curve][key]["mean"] for s in summaries) / len(summaries)
                for key in ("final", "auc", "epochs_to_90")
            }
            for curve in ("task_competence", "skill_competence")
        }
    else:
        out["protocol"] = entry["protocol"]
        out["summary"] = _without_per_seed(entry["summary"])
        # what the paired comparisons read: the final task competence of each seed index
        out["task_final_by_seed"] = {str(k): v for k, v in scores_by_seed(entry).items()}
    return out


def collect(submissions_dir: Path, progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Score every submission from its raw records
    (:func:`~hgrail_bench.leaderboard.submissions.verify`, the ledger applied as the leaderboard
    applies it) and keep what the tables read.

    :return: ``{"entries": [...]}``, one per file that passes its checks, by file name.
    """
    ledger = trusted_lines(submissions_dir)
    verified = []
    files = submission_files(submissions_dir)
    for number, path in enumerate(files, start=1):
        if progress is not None:
            progress(f"[{number}/{len(files)}] {path.name}")
        try:
            entry = verify(path)
        except untrusted.REFUSALS:
            continue  # the leaderboard lists it as refused; no table shows it
        apply_ledger(entry, ledger, DEFAULT_MIN_SEEDS)
        entry["file"] = path.name
        verified.append(entry)
    # each entry's place in its track's order on the leaderboard, for tables of a track
    order: dict[str, int] = {}
    for scope, rankings in (("protocol", PROTOCOL_RANKINGS), ("suite", SUITE_RANKINGS)):
        mine = [e for e in verified if scope in e and (scope == "suite") == bool(e.get("suite"))]
        for track, ranking in rankings.items():
            for where in {e[scope] for e in mine}:
                group = [e for e in mine if e[scope] == where and track_of(e) == track]
                order.update({e["file"]: i for i, e in enumerate(ranking.order(group))})
    entries = [{**_figures_of(e), "order": order[e["file"]]} for e in verified]
    return {"entries": entries}


def figures_text(figures: Mapping[str, Any]) -> str:
    """``figures.json`` as written: one entry per line block, sorted keys (readable diffs)."""
    return json.dumps(figures, indent=1, sort_keys=True) + "\n"


def stale_files(submissions_dir: Path, figures: Mapping[str, Any]) -> list[str]:
    """The submission files whose SHA-256 differs from ``figures``' (or that it lacks, or
    that are gone): what ``hgrail-bench docs`` must re-score."""
    from .ledger import file_digest

    known = {e["file"]: e["sha256"] for e in figures["entries"]}
    present = {p.name: file_digest(p) for p in submission_files(submissions_dir)}
    changed = [name for name, digest in present.items() if known.get(name) != digest]
    return sorted(changed + [name for name in known if name not in present])


# -- the tables -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Block:
    """One marked block of a Markdown file: where it is and what it asks for."""

    path: Path
    line: int
    kind: str
    args: dict[str, str]
    indent: str
    start: int
    end: int
    body: str

    def where(self) -> str:
        return f"{self.path}:{self.line}"


def blocks(path: Path, text: str) -> Iterator[Block]:
    """The results blocks of one Markdown file, in order."""
    for match in BLOCK.finditer(text):
        line = text.count("\n", 0, match.start()) + 1
        args: dict[str, str] = {}
        for word in match["args"].split():
            key, sep, value = word.partition("=")
            if not sep or not value:
                raise UserError(f"{path}:{line}: results block argument {word!r}: use key=value")
            args[key] = value
        start, end = match.span("body")
        yield Block(path, line, match["kind"], args, match["indent"], start, end, match["body"])


def _rows(
    block: Block, entries: Sequence[Mapping[str, Any]], scope: str, scopes: Sequence[str]
) -> list[Mapping[str, Any]]:
    """The entries a block's ``rows=`` (or ``track=`` over ``scopes``) selects, in order."""
    if "rows" in block.args:
        chosen = []
        for item in block.args["rows"].split(","):
            name, _, system = item.rpartition("/")
            names = {name, f"reference-{name}"}
            found = [e for e in entries if e["name"] in names and e["system"] == system]
            if not found:
                raise UserError(f"{block.where()}: no entry {item!r} in the submissions")
            chosen.append(found[0])
        return chosen
    wanted = block.args.get("track", "")
    if wanted not in (*TRACK_NAMES, "any"):
        raise UserError(
            f"{block.where()}: give rows=NAME/SYSTEM,... or track= ({', '.join(TRACK_NAMES)}, any)"
        )
    tracks = TRACKS if wanted == "any" else (TRACK_NAMES[wanted],)
    chosen = []
    for where in scopes:  # each track in the leaderboard's order (``collect``)
        for track in tracks:
            mine = [e for e in entries if e.get(scope) == where and e["track"] == track]
            chosen += sorted(mine, key=lambda e: e["order"])
    return chosen


def _label(entries: Sequence[Mapping[str, Any]]) -> tuple[str, Callable[[Mapping], str]]:
    """The first column: the system when the rows share one entry name, else name / system."""
    if len({e["name"] for e in entries}) <= 1:
        return "system", lambda e: markdown_text(e["system"])
    return "entry", lambda e: markdown_text(f"{e['name']} / {e['system']}")


Cell = Callable[[Mapping[str, Any]], str]


def _curve(name: str) -> str:
    return SHORT.get(name, name)


#: the metrics that the summary keeps per goal (``metrics.summarize``)
PER_GOAL = ("final", "epochs_to_90")

#: the columns of an entry rather than of its curves, in protocol and suite blocks
ENTRY_COLUMNS: dict[str, tuple[str, Cell]] = {
    "seeds": ("seeds", lambda e: str(e["seeds"])),
    "track": ("track", lambda e: str(e["track"])),
    "first_skill": (
        "skill competence at epoch 0 (before training, measured)",
        lambda e: f"{e['first_skill_competence']:.3f}",
    ),
}


def _protocol_column(
    block: Block, spec: str, rows: Sequence[Mapping[str, Any]]
) -> list[tuple[str, Cell]]:
    """The columns of one ``columns=`` item of a protocol block: (header, cell of an entry)."""
    if spec in ENTRY_COLUMNS:
        return [ENTRY_COLUMNS[spec]]
    curve_name, _, metric = spec.partition(".")
    curve = _curve(curve_name)
    title = CURVES.get(curve, curve)

    def part(e: Mapping[str, Any]) -> Mapping[str, Any]:
        return e["summary"].get(curve) or {}

    if metric == "iqm":
        return [(f"{title}: IQM of final", lambda e: f"{part(e)['final']['iqm']:.2f}")]
    if metric == "depth":
        depths = depth_keys([e["summary"] for e in rows], curve)
        return [
            (
                f"{title}: {depth_header(depths)}",
                lambda e: format_depths(e["summary"].get("by_depth", {}).get(curve), depths),
            )
        ]
    if metric.partition(".")[0] == "goals":  # goals.epochs_to_90: that metric per goal
        key = metric.partition(".")[2] or "final"
        if key not in PER_GOAL:
            raise UserError(f"{block.where()}: column {spec!r}: per goal, {' or '.join(PER_GOAL)}")
        official = official_configs()  # the protocols' buttons in order, then any other
        goals = [b for e in rows for b in official[e["protocol"]].world.buttons]
        for e in rows:
            goals += list(e["summary"].get("per_goal", {}).get(curve, {}))
        goals = list(dict.fromkeys(goals))

        def goal_cell(goal: str) -> Cell:
            return lambda e: format_agg(
                e["summary"].get("per_goal", {}).get(curve, {}).get(goal, {}).get(key),
                METRIC[key].digits,
            )

        return [(goal, goal_cell(goal)) for goal in goals]
    if metric not in METRIC:
        raise UserError(
            f"{block.where()}: column {spec!r}: the metric is one of "
            f"{', '.join([*METRIC, 'iqm', 'depth', 'goals'])}"
        )
    found = METRIC[metric]
    return [
        (
            f"{title}{found.leaderboard}",
            lambda e: format_agg(part(e).get(found.key), found.digits),
        )
    ]


def protocol_table(block: Block, entries: Sequence[Mapping[str, Any]]) -> list[str]:
    """The table of a ``results:protocol`` block."""
    columns = block.args.get("columns", "").split(",")
    by_protocol = any(":" in spec for spec in columns)
    if by_protocol:  # rows are systems, each column one protocol's reference entry
        systems = block.args.get("systems", "").split(",")
        header, cells = ["system"], []
        for spec in columns:
            protocol, _, rest = spec.rpartition(":")
            if protocol not in OFFICIAL:
                raise UserError(
                    f"{block.where()}: column {spec!r}: give every column a protocol "
                    f"({', '.join(OFFICIAL)}:) or none"
                )
            mine = {
                e["system"]: e
                for e in entries
                if e.get("protocol") == protocol and e["name"] == f"reference-{protocol}"
            }
            rows = [mine[s] for s in systems if s in mine]
            for title, cell in _protocol_column(block, rest, rows):
                header.append(f"{protocol} {title}")
                cells.append((mine, cell))
        lines = _markdown(header)
        for system in systems:
            row = [markdown_text(system)]
            row += [escape_cell(cell(m[system])) if system in m else "-" for m, cell in cells]
            lines.append("| " + " | ".join(row) + " |")
        return lines
    rows = _rows(block, [e for e in entries if "protocol" in e], "protocol", _scopes(block))
    label, label_cell = _label(rows)
    chosen = [c for spec in columns for c in _protocol_column(block, spec, rows)]
    lines = _markdown([label, *(title for title, _ in chosen)])
    for e in rows:
        row = [label_cell(e), *(escape_cell(cell(e)) for _, cell in chosen)]
        lines.append("| " + " | ".join(row) + " |")
    return lines


#: bootstrap resamples of a paired block's intervals (the differences and P(X > Y))
PAIRED_REPS = 2000


def paired_table(block: Block, entries: Sequence[Mapping[str, Any]]) -> list[str]:
    """The table of a ``results:paired`` block: every pair of the reference entries of
    ``protocol=`` named in ``systems=`` (first listed against later), compared on the final
    task competence of the seeds they share (:mod:`~hgrail_bench.analysis.paired`: the paired
    bootstrap of the mean difference, the Wilcoxon signed-rank p-value, Holm-corrected over
    the block's pairs), with rliable's probability of improvement."""
    protocol = block.args.get("protocol", "")
    if protocol not in OFFICIAL:
        raise UserError(f"{block.where()}: protocol= one of {', '.join(OFFICIAL)}")
    mine = {
        e["system"]: e
        for e in entries
        if e.get("protocol") == protocol and e["name"] == f"reference-{protocol}"
    }
    systems = block.args.get("systems", "").split(",")
    if missing := [s for s in systems if s not in mine]:
        raise UserError(f"{block.where()}: no {protocol} reference entry of {', '.join(missing)}")
    scores = {
        s: {int(k): float(v) for k, v in mine[s]["task_final_by_seed"].items()} for s in systems
    }
    pairs = list(itertools.combinations(systems, 2))
    found = paired.compare_family([(scores[a], scores[b]) for a, b in pairs], PAIRED_REPS)
    lines = _markdown(
        [
            "A",
            "B",
            "shared seeds",
            "final task competence A - B [95% paired CI]",
            "Wilcoxon p",
            "Holm p",
            "verdict",
            "P(A > B) [95% CI]",
        ]
    )
    for (a, b), comparison in zip(pairs, found, strict=True):
        lo, hi = comparison.ci95
        verdict = {paired.AHEAD: f"{a} ahead", paired.BEHIND: f"{b} ahead"}.get(
            comparison.verdict, "tied"
        )
        improvement = paired.probability_of_improvement(
            list(scores[a].values()), list(scores[b].values()), PAIRED_REPS
        )
        row = [
            markdown_text(a),
            markdown_text(b),
            str(comparison.seeds),
            f"{comparison.difference:+.3f} [{lo:+.3f}, {hi:+.3f}]",
            f"{comparison.p_value:.3g}",
            f"{comparison.adjusted:.3g}",
            markdown_text(verdict),
            _format_interval(improvement),
        ]
        lines.append("| " + " | ".join(row) + " |")
    return lines


def _scopes(block: Block) -> list[str]:
    wanted = block.args.get("protocols", ",".join(OFFICIAL)).split(",")
    if unknown := [p for p in wanted if p not in OFFICIAL]:
        raise UserError(f"{block.where()}: protocols= {', '.join(unknown)} not official")
    return wanted


def _format_interval(value: Sequence[float] | None) -> str:
    return "-" if value is None else f"{value[0]:.2f} [{value[1]:.2f}, {value[2]:.2f}]"


def _suite_column(
    block: Block, spec: str, rows: Sequence[Mapping[str, Any]]
) -> list[tuple[str, Cell]]:
    """The columns of one ``columns=`` item of a suite block: (header, cell of an entry)."""
    if spec in ENTRY_COLUMNS:
        return [ENTRY_COLUMNS[spec]]
    curve_name, _, metric = spec.partition(".")
    curve = _curve(curve_name)
    title = CURVES.get(curve, curve)

    def estimate(e: Mapping[str, Any]) -> str:
        return _format_interval(e["final"][curve][metric])

    def at_depth(depth: str) -> Cell:
        return lambda e: _format_interval(e["by_depth"].get(depth, {}).get("mean"))

    def over_tasks(e: Mapping[str, Any]) -> str:
        return f"{e['over_tasks'][curve][metric]:.{METRIC[metric].digits}f}"

    if metric in ("IQM", "mean"):
        return [(f"{title}: {metric} of final [95% CI]", estimate)]
    if metric == "depths" and curve == "task_competence":
        found = {d: v["tasks"] for e in rows for d, v in e["by_depth"].items()}
        return [
            (f"{title}: final at goal depth {d} ({found[d]} tasks)", at_depth(d))
            for d in sorted(found, key=int)
        ]
    if metric == "sizes" and curve == "task_competence":
        sizes = {n: v["tasks"] for e in rows for n, v in e.get("by_size", {}).items()}

        def at_size(size: str) -> Cell:
            return lambda e: _format_interval(e.get("by_size", {}).get(size, {}).get("mean"))

        return [
            (f"{title}: final in worlds of {n} buttons ({sizes[n]} tasks)", at_size(n))
            for n in sorted(sizes, key=int)
        ]
    if metric in ("final", "auc", "epochs_to_90"):
        return [(f"{title}{METRIC[metric].leaderboard}, mean over tasks", over_tasks)]
    raise UserError(
        f"{block.where()}: column {spec!r}: use CURVE.IQM, CURVE.mean, task.depths, "
        "task.sizes or CURVE.final/auc/epochs_to_90"
    )


def suite_table(block: Block, entries: Sequence[Mapping[str, Any]]) -> list[str]:
    """The table of a ``results:suite`` block."""
    suite = block.args.get("suite", "")
    if suite not in OFFICIAL_SUITES:
        raise UserError(f"{block.where()}: suite= one of {', '.join(OFFICIAL_SUITES)}")
    rows = _rows(block, [e for e in entries if e.get("suite") == suite], "suite", [suite])
    label, label_cell = _label(rows)
    specs = block.args.get("columns", "").split(",")
    chosen = [c for spec in specs for c in _suite_column(block, spec, rows)]
    lines = _markdown([label, *(title for title, _ in chosen)])
    for e in rows:
        row = [label_cell(e), *(escape_cell(cell(e)) for _, cell in chosen)]
        lines.append("| " + " | ".join(row) + " |")
    return lines


# -- tables of committed files: run directories, evaluations, bench and tuning JSON -----------
#
# These blocks read files of the repository (``dir=``, ``dirs=``, ``file=``: paths from its
# root), not the submissions: each is recomputed from its files every time (a second or two at
# most), so ``--cached`` and ``--check`` need nothing stored for them.


def _repo_path(block: Block, root: Path, name: str) -> Path:
    """The file or directory ``name`` (from the repository root) of a block."""
    if not name:
        raise UserError(f"{block.where()}: give the path of its data (from the repository root)")
    path = root / name
    if not path.exists():
        raise UserError(f"{block.where()}: {name}: no such file or directory")
    return path


def _json_file(block: Block, root: Path) -> Any:
    path = _repo_path(block, root, block.args.get("file", ""))
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise UserError(f"{block.where()}: {path}: not readable JSON ({error})") from None


def _names(block: Block) -> dict[str, str]:
    """``labels=kinematic:twin,robosuite:robot``: what the table calls each backend."""
    pairs = [item.partition(":") for item in block.args.get("labels", "").split(",") if item]
    return {name: label for name, _, label in pairs}


@lru_cache(maxsize=32)
def _run_summary(run_dir: Path) -> dict[str, Any]:
    """Every system's summary of a run directory, recomputed from its raw records (those of
    the seeds finished, for a run stopped part way), in the config's order of systems."""
    config = load_run_config(run_dir)
    records = {name: seeds for name, seeds in load_records(run_dir, config).items() if seeds}
    return dict(summarize(config, records)) if records else {}


def run_table(block: Block, root: Path) -> list[str]:
    """The table of a ``results:run`` block (see the module's docstring)."""
    runs = []
    for item in block.args.get("dirs", "").split(","):
        name, _, label = item.partition(":")
        runs.append((_run_summary(_repo_path(block, root, name)), label))
    systems = block.args.get("systems", "").split(",")
    if systems == [""]:
        systems = list(dict.fromkeys(system for found, _ in runs for system in found))
    rows: list[tuple[dict[str, Any], str]] = []
    for system in systems:
        mine = [(found[system], label) for found, label in runs if system in found]
        if not mine:
            raise UserError(f"{block.where()}: no run of dirs= has finished seeds of {system!r}")
        rows += [({"system": system, "summary": s, "seeds": s["seeds"]}, lab) for s, lab in mine]
    specs = block.args.get("columns", "").split(",")
    if bad := [spec for spec in specs if spec.partition(".")[2].startswith("goals")]:
        raise UserError(f"{block.where()}: column {bad[0]!r}: a run block has no goals columns")
    if bad := [spec for spec in specs if spec in ("track", "first_skill")]:
        raise UserError(f"{block.where()}: column {bad[0]!r}: an entry's, not a run's")
    entries = [entry for entry, _ in rows]
    chosen = [c for spec in specs for c in _protocol_column(block, spec, entries)]
    labelled = any(label for _, label in rows)
    lines = _markdown(
        ["system", *(["backend"] if labelled else []), *(title for title, _ in chosen)]
    )
    for entry, label in rows:
        row = [markdown_text(entry["system"]), *([markdown_text(label)] if labelled else [])]
        row += [escape_cell(cell(entry)) for _, cell in chosen]
        lines.append("| " + " | ".join(row) + " |")
    return lines


def retention_rows(block: Block, root: Path) -> list[dict[str, Any]]:
    """:func:`~hgrail_bench.harness.evaluate.retention_table` of the evaluations under ``dir=``
    (``SYSTEM/seed_KKK.json``, as ``hgrail-bench evaluate`` writes them), ``systems=`` in
    order (default: every folder, sorted)."""
    folder = _repo_path(block, root, block.args.get("dir", ""))
    wanted = block.args.get("systems", "").split(",")
    systems = sorted(p.name for p in folder.iterdir() if p.is_dir()) if wanted == [""] else wanted
    results = {}
    for system in systems:
        seeds = sorted((folder / system).glob("seed_*.json"))
        if not seeds:
            raise UserError(f"{block.where()}: no evaluations of {system!r} in {folder}")
        results[system] = [json.loads(path.read_text()) for path in seeds]
    return retention_table(results)


def retention_block(block: Block, root: Path) -> list[str]:
    """The table of a ``results:retention`` block: per system, task and skill competence of
    the final agents on the backend they were trained on (their run's last evaluation) and on
    the one they were evaluated on, and the share of task competence kept
    (:func:`~hgrail_bench.analysis.report.print_retention`'s numbers)."""
    rows = retention_rows(block, root)
    names = _names(block)
    there = names.get(rows[0]["trained_on"], rows[0]["trained_on"])
    here = names.get(rows[0]["backend"], rows[0]["backend"])
    lines = _markdown(
        [
            *("system", "seeds", f"task: {there}", f"task: {here}", "kept"),
            *(f"skill: {there}", f"skill: {here}"),
        ]
    )
    for row in rows:
        kept = "-" if row["task_kept"] is None else f"{row['task_kept']:.0%}"
        cells = [markdown_text(row["system"]), str(row["seeds"])]
        cells += [format_agg(row["task_trained"]), format_agg(row["task"]), kept]
        cells += [format_agg(row["skill_trained"]), format_agg(row["skill"])]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def tuning_block(block: Block, root: Path) -> list[str]:
    """The table of a ``results:tuning`` block: ``hgrail-bench tuning --json``'s file
    (``file=``), one row per setting, ``*`` on the one the rule keeps
    (:func:`~hgrail_bench.analysis.tuning.tuning_table`'s columns)."""
    data = _json_file(block, root)
    lines = _markdown(["setting", "system", "runs", "task AUC", "skill AUC", "objective", "s/run"])
    chosen = set(data["chosen"].values())
    for name, s in data["settings"].items():
        mark = " \\*" if name in chosen else ""
        cells = [markdown_text(name) + mark, markdown_text(s["system"]), str(s["runs"])]
        cells += [f"{s[key]:.3f}" for key in ("task_auc", "skill_auc", "objective")]
        lines.append("| " + " | ".join([*cells, f"{s['wall_s']:.0f}"]) + " |")
    return lines


def _runs(data: Any) -> list[dict[str, Any]]:
    """A bench JSON's runs: a list of runs, or one run."""
    return data if isinstance(data, list) else [data]


def _median_range(values: Sequence[float], digits: int = 0, unit: str = "") -> str:
    """``152 (129-168)``: the median of the runs and their range (the value alone for one run,
    or when every run gave the same, to the digits shown)."""
    text = [f"{v:,.{digits}f}" for v in (float(np.median(values)), min(values), max(values))]
    if len(values) == 1 or text[1] == text[2]:
        return f"{text[0]}{unit}"
    return f"{text[0]}{unit} ({text[1]}-{text[2]})"


def robot_bench_block(block: Block, root: Path) -> list[str]:
    """The table of a ``results:robot-bench`` block: ``hgrail-bench bench --backend robosuite
    --json``'s runs (``file=``, a list of runs or one), the median of the runs (range)."""
    runs = _runs(_json_file(block, root))

    def figure(key: str, digits: int = 0, scale: float = 1.0, unit: str = "") -> str:
        return _median_range([r[key] * scale for r in runs], digits, unit)

    def tracking(side: str) -> str:
        mean, worst = f"{side}_tracking_error_m", f"{side}_tracking_error_max_m"
        values = [figure(mean, 2, 100), figure(worst, 1, 100)]
        points = [v.partition(" ")[0] for v in values]
        ranges = [v.partition(" ")[2].strip("()") for v in values]
        text = f"{points[0]} / {points[1]} cm"
        return (
            text
            if not any(ranges)
            else f"{text} ({ranges[0] or points[0]} / {ranges[1] or points[1]})"
        )

    steps = runs[0]["control"]["control_freq"]
    substeps = round(1 / steps / runs[0]["timestep"])
    first = f"{len(runs)} runs: median (range)" if len(runs) > 1 else "one run"
    lines = _markdown([first, "ours", "stock robosuite, same settings"])
    lines += [
        f"| control steps/s ({steps:g} Hz: {substeps} substeps each) | {figure('ours_steps_per_s')}"
        f" | {figure('stock_steps_per_s', 1)} |",
        f"| ratio | {figure('ratio', 1, unit='x')} | |",
        f"| tracking error, mean / max | {tracking('ours')} | {tracking('stock')} |",
        "| raw MuJoCo stepping of our scene, no controller (the ceiling) | "
        f"{figure('raw_mujoco_steps_per_s', unit=' steps/s')} | |",
    ]
    return lines


def kinematic_bench_block(block: Block, root: Path) -> list[str]:
    """The table of a ``results:kinematic-bench`` block: ``hgrail-bench bench --backend
    kinematic --json``'s runs (``file=``, a list of runs or one), the median of the runs
    (range) against the targets they record."""
    runs = _runs(_json_file(block, root))
    batches = {r["batch"] for r in runs}
    if len(batches) > 1:
        raise UserError(f"{block.where()}: the runs of {block.args['file']} differ in --batch")
    first = f"{len(runs)} runs: median (range)" if len(runs) > 1 else "one run"
    lines = _markdown([first, "steps/s", "target"])
    what = {
        "gym_env_steps_per_s": "through `gymnasium.make` (all wrappers, random actions, resets)",
        "batched_steps_per_s": f"a batch of {batches.pop()} worlds",
    }
    for key, text in what.items():
        target = runs[0]["targets"].get(key)
        cells = [
            text,
            _median_range([r[key] for r in runs]),
            "" if target is None else f"{target:,}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


@lru_cache(maxsize=32)
def _submitted(path: Path) -> Submitted:
    return read_submitted(path)


def _seed_values(config: RunConfig, record: Mapping[str, Any], curve: str, key: str) -> str:
    """One seed's value of ``CURVE.KEY`` in a seeds block: a metric of the metric table, or
    ``before`` / ``after``, the mean of the evaluations in the last ``final_fraction`` of the
    epochs before the first change and in as many epochs from it."""
    if key not in ("before", "after"):
        return seed_cell(seed_metrics(config, record)[curve], METRIC[key])
    change = config.task().schedule.change_epochs[0]
    window = config.metrics.final_fraction * change
    x = [int(e["epoch"]) for e in record["evals"]]
    y = eval_curve(record, curve.partition("_")[0])
    if key == "before":
        found = [v for e, v in zip(x, y, strict=True) if change - window <= e < change]
    else:
        found = [v for e, v in zip(x, y, strict=True) if change <= e < change + window]
    return f"{sum(found) / len(found):.2f}"


def seeds_block(block: Block, root: Path) -> list[str]:
    """The table of a ``results:seeds`` block: the first seeds of reference submissions, one
    column per system (``systems=``), one row per ``rows=PROTOCOL:CURVE.KEY`` (``KEY`` a metric
    of the metric table, or ``before`` / ``after`` the first change), ``seeds=PROTOCOL:K,...``
    how many seeds; each cell the seeds' values, one where they all agree. The records are
    read from ``leaderboard/submissions/reference-PROTOCOL_SYSTEM.json.gz``."""
    systems = block.args.get("systems", "").split(",")
    counts = dict(item.partition(":")[::2] for item in block.args.get("seeds", "").split(","))
    lines = _markdown(["per seed", *(markdown_text(system) for system in systems)])
    for spec in block.args.get("rows", "").split(","):
        protocol, _, rest = spec.partition(":")
        curve_name, _, key = rest.partition(".")
        curve = _curve(curve_name)
        by_change = key in ("before", "after") and curve != "train_success"
        if curve not in CURVES or (key not in METRIC and not by_change):
            raise UserError(f"{block.where()}: row {spec!r}: give PROTOCOL:CURVE.METRIC")
        if not counts.get(protocol, "").isdigit():
            raise UserError(f"{block.where()}: row {spec!r}: give seeds={protocol}:K")
        cells, title = [], ""
        for system in systems:
            name = f"leaderboard/submissions/reference-{protocol}_{system}.json.gz"
            found = _submitted(_repo_path(block, root, name))
            seeds = found.records[: int(counts[protocol])]
            values = [_seed_values(found.config, record, curve, key) for record in seeds]
            cells.append(values[0] if len(set(values)) == 1 else ", ".join(values))
            if key in ("before", "after"):
                change = found.config.task().schedule.change_epochs[0]
                step = found.config.protocol.eval_every
                window = int(found.config.metrics.final_fraction * change)
                start = change - window if key == "before" else change
                title = f"mean of epochs {start}-{start + window - step} ({key} the change)"
            else:
                title = METRIC[key].label
        header = f"{protocol}, {CURVES[curve]}: {title} (seeds 0-{int(counts[protocol]) - 1})"
        lines.append("| " + " | ".join([header, *cells]) + " |")
    return lines


#: the fidelity block's families of action sequences, as the table names them
FAMILIES = {
    "random": "random",
    "reach": "scripted reaches",
    "sweep": "low sweeps",
    "switch": "switching reaches",
    "directions": "presses from every direction",
    "idle": "presses, then idle",
    "corners": "workspace corners",
    "wide": "the four wider families",
}


def fidelity_block(block: Block, root: Path) -> list[str]:
    """The table of a ``results:fidelity`` block: the twin's fidelity to the robot in a
    bench JSON (``file=``; a list of runs must agree, as the fidelity block is deterministic),
    per family of action sequences and pooled."""
    runs = _runs(_json_file(block, root))
    found = runs[0]["fidelity"]
    if any(r["fidelity"] != found for r in runs):
        raise UserError(f"{block.where()}: the runs of {block.args['file']} differ in fidelity")
    lines = _markdown(
        [
            *(f"sequences ({found['steps']} steps each)", "wrist gap, mean", "wrist gap, max"),
            *("presses twin / robot", "press agreement"),
        ]
    )
    wide = [("wide", found["wide"])] if "wide" in found else []
    for key, family in [*found["families"].items(), *wide, ("all", found)]:
        name = FAMILIES.get(key, key)
        cells = [
            name,
            f"{family['wrist_gap_mean_m'] * 100:.2f} cm",
            f"{family['wrist_gap_max_m'] * 100:.1f} cm",
            f"{family['twin_presses']} / {family['robot_presses']}",
            f"{family['press_agreement']:.3f}",
        ]
        if key in ("wide", "all"):
            cells = [f"**{c}**" if i in (0, 1, 2, 4) else c for i, c in enumerate(cells)]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def learners_block(block: Block, root: Path) -> list[str]:
    """The table of a ``results:learners`` block: ``hgrail-bench bench --learners --json``
    (``file=``), the systems' step times in NumPy and compiled, per system."""
    data = _json_file(block, root)
    lines = _markdown(
        [
            *("system", "training step: NumPy / compiled µs", "ratio"),
            *("evaluation step: NumPy / compiled µs", "ratio"),
        ]
    )
    for system, s in data["systems"].items():
        e = s["eval"]
        cells = [
            markdown_text(system),
            f"{s['numpy_us_per_step']:.1f} / {s['compiled_us_per_step']:.1f}",
            f"{s['ratio']:.2f}",
            f"{e['numpy_us_per_step']:.1f} / {e['compiled_us_per_step']:.1f}",
            f"{e['ratio']:.2f}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def scale_bench_block(block: Block, root: Path) -> list[str]:
    """The table of a ``results:scale-bench`` block: ``hgrail-bench bench --scale --json``
    (``file=``), each system's cost of an epoch on the paper's world and at each size, its
    growth with the number of buttons and the goal."""
    data = _json_file(block, root)
    sizes = [str(n) for n in data["sizes"]]
    lines = _markdown(
        [
            "system",
            "paper's world ms/epoch",
            *(f"{n} buttons ms/epoch" for n in sizes),
            "growth",
            "goal",
            f"training ms/epoch, {sizes[0]} / {sizes[-1]} buttons",
            f"evaluation ms, {sizes[0]} / {sizes[-1]} buttons",
        ]
    )
    for system, s in data["systems"].items():
        verdict = "met" if s["meets_goal"] else "missed"
        cells = [
            markdown_text(system),
            f"{s['worlds']['paper']['ms_per_epoch']:,.1f}",
            *(f"{s['worlds'][n]['ms_per_epoch']:,.1f}" for n in sizes),
            f"n^{s['exponent']:.2f}",
            f"n^{s['goal_exponent_at_most']:g} ({verdict})",
            " / ".join(
                f"{s['worlds'][n]['train_ms_per_epoch']:,.1f}" for n in (sizes[0], sizes[-1])
            ),
            " / ".join(f"{s['worlds'][n]['eval_ms']:,.1f}" for n in (sizes[0], sizes[-1])),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def runs_block(block: Block, root: Path) -> list[str]:
    """The table of a ``results:runs`` block: ``hgrail-bench bench --runs ... --json``'s
    timed runs (``file=``, a list of benches or one), one row per benchmark: its command, the
    wall and CPU time (median and range over the benches that timed it), the CartPole-v1
    reference of those benches, what its records gave against the reference entries, and
    its goal."""
    benches = _runs(_json_file(block, root))
    names = list(dict.fromkeys(name for bench in benches for name in bench["runs"]))
    lines = _markdown(
        [
            *("benchmark", "command", "wall time", "CPU time (user + sys)"),
            *("CartPole-v1 steps/s, same bench", "records against the reference entries"),
            "goal",
        ]
    )
    for name in names:
        timed = [(b, b["runs"][name]) for b in benches if name in b["runs"]]
        if len({run["command"] for _, run in timed}) > 1:
            raise UserError(f"{block.where()}: the benches time {name} with different commands")
        cartpole = [
            rate
            for bench, _ in timed
            for rate in (
                bench["reference"]["before"]["cartpole_v1_steps_per_s"],
                bench["reference"]["after"]["cartpole_v1_steps_per_s"],
            )
        ]
        dates = sorted({bench["date"][:10] for bench, _ in timed})
        wall = _median_range([run["wall_s"] for _, run in timed], unit=" s")
        cells = [
            f"{markdown_text(timed[0][1]['what'])} ({len(timed)} timed, {', '.join(dates)})",
            f"`{timed[0][1]['command']}`",
            f"**{wall}**",
            _median_range([run["cpu_s"] for _, run in timed], unit=" s"),
            _median_range(cartpole),
            matches_text([run.get("matches", {}) for _, run in timed]),
            f"{timed[0][1]['goal_s']:,.0f} s",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def matches_text(found: Sequence[Mapping[str, Any]]) -> str:
    """What timed runs' records gave against the reference entries (``found``: each
    timing's comparison, by system)."""
    counts = [sum(m["seeds_compared"] for m in run.values()) for run in found]
    diverging = [sum(m["diverging_seeds"] for m in run.values()) for run in found]
    if not any(counts):
        return "not compared"
    gaps = [m["largest_relative_diagnostic_gap"] for run in found for m in run.values()]
    each = f", in each of the {len(found)} timings" if len(found) > 1 else ""
    if any(diverging):
        return ", ".join(
            f"{d} of {c} seeds differ in an outcome" for d, c in zip(diverging, counts, strict=True)
        )
    seeds = counts[0] if len(set(counts)) == 1 else sum(counts)
    # A gap of 0 is bit for bit: "within 0" would read as a tolerance.
    diagnostics = f"within {max(gaps):.2g}" if max(gaps) > 0 else "bit for bit"
    return f"all {seeds} seeds identical in every outcome{each} (diagnostics {diagnostics})"


def _markdown(header: Sequence[str]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]


def audit_block(block: Block, root: Path) -> list[str]:
    """The table of a ``results:audit`` block: ``hgrail-bench audit --json``'s file
    (``file=``), one row per audited entry (:func:`~hgrail_bench.leaderboard.audit.audit_table`)."""
    from .audit import audit_table

    return audit_table(_json_file(block, root)["entries"])


KINDS: dict[str, Callable[[Block, Sequence[Mapping[str, Any]]], list[str]]] = {
    "protocol": protocol_table,
    "paired": paired_table,
    "suite": suite_table,
}
#: the blocks of committed files (read from the repository root), not of the submissions
FILE_KINDS: dict[str, Callable[[Block, Path], list[str]]] = {
    "run": run_table,
    "retention": retention_block,
    "tuning": tuning_block,
    "kinematic-bench": kinematic_bench_block,
    "seeds": seeds_block,
    "robot-bench": robot_bench_block,
    "fidelity": fidelity_block,
    "learners": learners_block,
    "scale-bench": scale_bench_block,
    "runs": runs_block,
    "audit": audit_block,
}


def render(path: Path, text: str, figures: Mapping[str, Any], root: Path = Path(".")) -> str:
    """``text`` with every results block regenerated from ``figures`` (the blocks of committed
    files from the files under ``root``, the repository's root)."""
    out, at = [], 0
    for block in blocks(path, text):
        if block.kind in FILE_KINDS:
            lines = FILE_KINDS[block.kind](block, root)
        elif block.kind in KINDS:
            lines = KINDS[block.kind](block, figures["entries"])
        else:
            raise UserError(
                f"{block.where()}: unknown results block {block.kind!r} (one of "
                f"{', '.join([*KINDS, *FILE_KINDS])})"
            )
        out += [text[at : block.start], *(f"{block.indent}{line}\n" for line in lines)]
        at = block.end
    return "".join(out) + text[at:]


def doc_files(root: Path) -> list[Path]:
    """The Markdown files whose blocks are generated (:data:`DOC_FILES`)."""
    return sorted(path for pattern in DOC_FILES for path in root.glob(pattern))


def load_figures(root: Path) -> dict[str, Any]:
    path = root / FIGURES
    if not path.is_file():
        raise UserError(f"{path} not found: run `hgrail-bench docs` to score the submissions")
    figures: dict[str, Any] = json.loads(path.read_text())
    return figures


def differences(root: Path, figures: Mapping[str, Any]) -> list[str]:
    """The files whose committed blocks differ from what they regenerate to."""
    return [
        str(path.relative_to(root))
        for path in doc_files(root)
        if render(path, text := path.read_text(), figures, root) != text
    ]


def write_docs(root: Path, figures: Mapping[str, Any]) -> list[Path]:
    """Rewrite every block of the docs from ``figures``; return the files that changed."""
    changed = []
    for path in doc_files(root):
        text = path.read_text()
        new = render(path, text, figures, root)
        if new != text:
            atomic_write_text(path, new)
            changed.append(path)
    return changed


def regenerate(
    root: Path,
    submissions_dir: Path,
    check: bool = False,
    cached: bool = False,
    progress: Callable[[str], None] | None = None,
) -> list[str]:
    """What ``hgrail-bench docs`` does: re-score the submissions into ``figures.json`` (or, with
    ``cached``, read it, refusing it when a submission changed since) and rewrite every block;
    with ``check``, write nothing and raise when a submission changed or a block differs.

    :return: the files written (or, with ``check``, an empty list: nothing differs).
    :raises UserError: naming the stale submissions or the differing files.
    """
    if check or cached:
        figures = load_figures(root)
        if stale := stale_files(submissions_dir, figures):
            raise UserError(
                f"{root / FIGURES} is out of date for {', '.join(stale)}: run `hgrail-bench "
                "docs` to re-score the submissions and regenerate the tables"
            )
    else:
        figures = collect(submissions_dir, progress)
    if check:
        if changed := differences(root, figures):
            raise UserError(
                f"results tables differ from the records in {', '.join(changed)}: run "
                "`hgrail-bench docs --cached` to regenerate them"
            )
        return []
    written = [str(path.relative_to(root)) for path in write_docs(root, figures)]
    path = root / FIGURES
    text = figures_text(figures)
    if not path.is_file() or path.read_text() != text:
        atomic_write_text(path, text)
        written.append(str(FIGURES))
    return written
