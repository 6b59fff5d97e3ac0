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
records (:func:`~hgrail_bench.leaderboard.verify`, the leaderboard's own numbers), writes the
figures the tables read to ``docs/results/figures.json`` (each file's SHA-256 beside them), and
rewrites every block; ``--cached`` rewrites the blocks from ``figures.json`` alone, and
``--check`` fails when a submission changed since ``figures.json`` or a committed block differs
from what it regenerates to (``tests/test_results_docs.py`` runs it).

Two kinds of block (``key=value`` arguments, lists comma-separated, no spaces):

- ``results:protocol``: entries of the official protocols (``exp1``, ``exp2``), one row each.
  ``rows=`` lists them as ``NAME/SYSTEM`` (``NAME`` an entry's name, or a protocol for its
  reference entry ``reference-PROTOCOL``), or ``protocols=exp1,exp2`` with ``track=`` (``learnt``,
  ``given``, ``privileged``) takes every entry of those protocols in that track, in the
  leaderboard's order, so that new submissions join the table by themselves. ``columns=``:
  ``[PROTOCOL:]CURVE.METRIC``, with ``CURVE`` one of ``task``, ``skill``, ``train`` or a
  readout of the summary (``curriculum_recall``), and ``METRIC`` a key of the metric table
  (:data:`~hgrail_bench.metrics.METRICS`), ``iqm`` (of final), ``depth`` (final by goal depth)
  or ``goals`` (final, one column per goal; ``goals.epochs_to_90``, that metric); ``seeds``,
  ``track``, ``first_skill`` (skill competence at epoch 0). With ``PROTOCOL:`` a row is a system,
  and its cell that protocol's reference entry's (``-`` where there is none).
- ``results:suite``: entries of an official suite (``suite=random-test``), rows as above
  (``NAME/SYSTEM`` or ``track=``). ``columns=``: ``CURVE.IQM`` and ``CURVE.mean`` (of the final
  competence over every (seed, task) run, with the stratified-bootstrap CI), ``task.depths``
  (one column per goal depth) and ``CURVE.METRIC`` (the mean over tasks of a metric's mean
  over seeds).
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import UserError
from .leaderboard import (
    OFFICIAL,
    OFFICIAL_SUITES,
    PROTOCOL_RANKINGS,
    SubmissionError,
    apply_ledger,
    escape_cell,
    markdown_text,
    official_configs,
    submission_files,
    verify,
)
from .leaderboard_suites import SUITE_RANKINGS
from .ledger import DEFAULT_MIN_SEEDS, ledger_path, read_ledger
from .metrics import CURVES, METRIC
from .report import depth_header, depth_keys, format_agg, format_depths
from .storage import atomic_write_text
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
    return out


def collect(submissions_dir: Path, progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Score every submission from its raw records (:func:`~hgrail_bench.leaderboard.verify`,
    the ledger applied as the leaderboard applies it) and keep what the tables read.

    :return: ``{"entries": [...]}``, one per file that passes its checks, by file name.
    """
    ledger = read_ledger(ledger_path(submissions_dir))
    verified = []
    files = submission_files(submissions_dir)
    for number, path in enumerate(files, start=1):
        if progress is not None:
            progress(f"[{number}/{len(files)}] {path.name}")
        try:
            entry = verify(path)
        except SubmissionError:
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
    if metric in ("final", "auc", "epochs_to_90"):
        return [(f"{title}{METRIC[metric].leaderboard}, mean over tasks", over_tasks)]
    raise UserError(
        f"{block.where()}: column {spec!r}: use CURVE.IQM, CURVE.mean, task.depths or "
        "CURVE.final/auc/epochs_to_90"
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


def _markdown(header: Sequence[str]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]


KINDS: dict[str, Callable[[Block, Sequence[Mapping[str, Any]]], list[str]]] = {
    "protocol": protocol_table,
    "suite": suite_table,
}


def render(path: Path, text: str, figures: Mapping[str, Any]) -> str:
    """``text`` with every results block regenerated from ``figures``."""
    out, at = [], 0
    for block in blocks(path, text):
        if block.kind not in KINDS:
            raise UserError(
                f"{block.where()}: unknown results block {block.kind!r} (one of {', '.join(KINDS)})"
            )
        lines = KINDS[block.kind](block, figures["entries"])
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
        if render(path, text := path.read_text(), figures) != text
    ]


def write_docs(root: Path, figures: Mapping[str, Any]) -> list[Path]:
    """Rewrite every block of the docs from ``figures``; return the files that changed."""
    changed = []
    for path in doc_files(root):
        text = path.read_text()
        new = render(path, text, figures)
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
