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

Four kinds of block read the submissions (``key=value`` arguments, lists comma-separated, no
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
- ``results:ablations``: a system's ablations beside it: the reference entry of ``base=``
  (default ``hgrail``) of ``protocol=``, then each system of ``systems=`` from the entry named
  ``entry=``, with final task and skill competence, epochs to 90% and the paired difference of
  final task competence from the full system on their shared seeds (Holm over the block's
  ablations); a system not submitted yet keeps its row, naming the file it is expected in.
- ``results:suite``: entries of an official suite (``suite=random-test``), rows as above
  (``NAME/SYSTEM`` or ``track=``). ``columns=``: ``CURVE.IQM`` and ``CURVE.mean`` (of the final
  competence over every (seed, task) run, with the stratified-bootstrap CI), ``task.depths``
  (one column per goal depth), ``task.sizes`` (one per world size, for a suite of several)
  and ``CURVE.METRIC`` (the mean over tasks of a metric's mean
  over seeds).

Fourteen kinds of block read committed files instead (paths from the repository's root), each
recomputed from its files every time (a second or two), so that ``--cached`` needs nothing
stored for them:

- ``results:run``: a run directory's systems (``dirs=DIR``), or several runs' side by side
  (``dirs=DIR:LABEL,DIR:LABEL``: a row per system and run, with a ``backend`` column of the
  labels), scored from the raw records as ``hgrail-bench report`` scores them; ``systems=``
  picks and orders the rows (default: the configs' order), ``columns=`` as a protocol block's
  (``seeds``, ``CURVE.METRIC``, ``CURVE.iqm``, ``CURVE.depth``).
- ``results:power``: a run directory's systems (``dir=DIR``, ``systems=``), every pair's
  chance of an "ahead" verdict from the paired test (Wilcoxon, Holm over the block's pairs)
  on ``n`` of the shared seeds, for each ``n`` of ``sizes=`` (subsets of the seeds drawn
  without replacement, :func:`~hgrail_bench.analysis.paired.power_by_seeds`), beside the
  verdict of all of them: how many seeds a study of those systems needs.
- ``results:retention``: ``hgrail-bench evaluate``'s records under ``dir=``
  (``SYSTEM/seed_KKK.json``), the final agents' task and skill competence where they were
  trained and where they were evaluated, and the share kept (``systems=``;
  ``labels=kinematic:twin,robosuite:robot`` names the backends).
- ``results:tuning``: ``hgrail-bench tuning --json``'s file (``file=``).
- ``results:sensitivity``: ``hgrail-bench sensitivity --json``'s file (``file=``): each
  setting's headline systems, final task and skill competence, and whether the ordering holds.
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
- ``results:compute``: the ledger beside the submissions (``dir=``, default
  ``leaderboard/submissions``): each file's cost as the newest signed, passed re-run of
  its content (its SHA-256, never its name) measured it (CPU and wall seconds per seed,
  CPU-hours of every seed, the verifier's CPU).

The blocks are parsed and rendered by the modules of ``leaderboard/blocks/``, one per family
(the submissions' tables, the committed results files', the benches', the audit's); this module
scores the submissions into ``figures.json``, names each kind's renderer (:data:`KINDS`,
:data:`FILE_KINDS`) and rewrites the files.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ..errors import UserError
from ..harness import untrusted
from ..harness.storage import atomic_write_text
from .blocks.audit import audit_block
from .blocks.benches import (
    fidelity_block,
    kinematic_bench_block,
    learners_block,
    robot_bench_block,
    runs_block,
    scale_bench_block,
)
from .blocks.compute import compute_block
from .blocks.entries import ablations_table, paired_table, protocol_table, suite_table
from .blocks.parse import Block, blocks
from .blocks.result_files import (
    power_block,
    retention_block,
    run_table,
    seeds_block,
    sensitivity_block,
    tuning_block,
)
from .ledger import DEFAULT_MIN_SEEDS, trusted_lines
from .submissions import (
    PROTOCOL_RANKINGS,
    apply_ledger,
    submission_files,
    verify,
)
from .suites import SUITE_RANKINGS
from .tables import scores_by_seed
from .tracks import track_of

#: where the figures live, from the repository root
FIGURES = Path("docs") / "results" / "figures.json"
#: the Markdown files whose blocks are generated, from the repository root
DOC_FILES = ("README.md", "docs/*.md")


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


KINDS: dict[str, Callable[[Block, Sequence[Mapping[str, Any]]], list[str]]] = {
    "protocol": protocol_table,
    "paired": paired_table,
    "suite": suite_table,
    "ablations": ablations_table,
}
#: the blocks of committed files (read from the repository root), not of the submissions
FILE_KINDS: dict[str, Callable[[Block, Path], list[str]]] = {
    "run": run_table,
    "power": power_block,
    "retention": retention_block,
    "tuning": tuning_block,
    "sensitivity": sensitivity_block,
    "kinematic-bench": kinematic_bench_block,
    "seeds": seeds_block,
    "robot-bench": robot_bench_block,
    "fidelity": fidelity_block,
    "learners": learners_block,
    "scale-bench": scale_bench_block,
    "runs": runs_block,
    "audit": audit_block,
    "compute": compute_block,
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
