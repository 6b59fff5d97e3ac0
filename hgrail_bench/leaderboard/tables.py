"""The leaderboard's tables: columns, the ranking of each track and the Markdown they make,
shared by the protocol tables (``leaderboard.py``), the suites' section
(``leaderboard_suites.py``) and the HTML page (``leaderboard_page.py``).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ..analysis.formatting import (
    depth_keys,
    describe_changes,
    format_agg,
    format_depths,
)
from ..analysis.paired import AHEAD, BEHIND, TIED, down_the_ranking
from ..harness.config import RunConfig
from ..harness.machine import describe_cpu
from ..harness.metrics import CURVES, METRIC, METRICS, Metric
from .tracks import (
    DESCRIPTIONS,
    GIVEN,
    LEARNT,
    PRIVILEGED,
    TRACK_COLUMNS,
    Track,
    by_track,
    open_problems_line,
)
from .transfer import (
    KEPT_HEADER,
    ROBOT_HEADER,
    kept_cell,
    robot_cell,
)

if TYPE_CHECKING:
    pass


def escape_cell(text: str) -> str:
    """Text of ours (numbers, fixed words) in a Markdown table cell: no ``|`` ends the cell."""
    return text.replace("|", "\\|").replace("\n", " ")


#: columns whose text comes from the submitter or from the ledger (the code and the
#: verification that a verifier's re-run recorded): escaped so that it renders as plain text
SUBMITTED_COLUMNS = frozenset({"name", "system", "code"})
_MARKDOWN_SPECIAL = re.compile(r"([\\`*_{}\[\]|~])")  # no link without [ ], no code without `
_HTML_SPECIAL = {"&": "&amp;", "<": "&lt;", ">": "&gt;"}  # entities: literal in Markdown and HTML
# control characters, and the bidirectional overrides that would reorder what is shown
_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u200e\u200f\u202a-\u202e\u2066-\u2069]")
# GitHub's autolinks of bare text (GFM's "autolinks (extension)"): a URL starts at a scheme's
# ``://`` (http, https, ftp) or at ``www.``, an e-mail address (``mailto:``, ``xmpp:``) at an
# ``@`` that follows its local part. The colon and the dot are escaped (``\:``, ``\.``:
# CommonMark's escapes of ASCII punctuation, shown as the character); such an ``@`` gets a
# zero-width space before it, as GitHub joins the text around an escape before it looks for
# addresses (an ``@`` after a space, ``pkg 0.1.0 @ 1a2b3c4``, starts none)
_SCHEME = re.compile(r"://")
_WWW = re.compile(r"(?<![0-9A-Za-z])(www)\.", re.IGNORECASE)
_ADDRESS_AT = re.compile(r"(?<=\S)@")


def is_submitted(title: str) -> bool:
    """Whether the column ``title`` shows text from a submission or the ledger."""
    return title in SUBMITTED_COLUMNS or title.startswith("verified")


def markdown_text(text: str) -> str:
    """``text`` shown literally in Markdown, in a table cell or a line of prose: no link
    (``[x](y)``, nor GitHub's autolink of a bare ``http://``, ``www.`` or e-mail address),
    emphasis, code, HTML tag or entity, and one line. Every field of a submission or the
    ledger that the leaderboard's Markdown prints goes through here."""
    one_line = " ".join(_CONTROL.sub(" ", str(text)).split())
    html_safe = re.sub(r"[&<>]", lambda m: _HTML_SPECIAL[m.group()], one_line)
    escaped = _MARKDOWN_SPECIAL.sub(r"\\\1", html_safe)
    no_scheme = _SCHEME.sub(r"\\://", escaped)
    return _ADDRESS_AT.sub("&#8203;@", _WWW.sub(r"\1\\.", no_scheme))


def describe_protocol(config: RunConfig) -> str:
    changes = describe_changes(config.task().schedule)
    graphs = " → ".join(
        entry.graph if isinstance(entry.graph, str) else "custom"
        for entry in config.world.schedule
        if entry.graph is not None
    )
    text = f"{config.protocol.epochs} epochs, graph {graphs}"
    if changes:
        text += f" (changes at epoch {changes})"
    return text + f", at least {config.seeds} seeds, {config.backend} backend"


def verification_cell(entry: Mapping[str, Any]) -> str:
    """What the ledger says: seeds re-run (fewest over a suite's tasks), when, on what CPU."""
    verification = entry.get("verification") or {}
    latest = verification.get("latest")
    if not latest:
        return verification.get("status", "not re-run")
    legacy = "; legacy file (no versions, commit)" if entry["legacy"] else ""
    choice = SEED_CHOICE_TEXT.get(str(latest.get("seed_choice", "unrecorded")), "")
    return (
        f"{verification['seeds']} seeds re-run ({choice}), {str(latest.get('when'))[:10]}, "
        f"{describe_cpu(latest.get('cpu'))}, signed by {latest.get('verifier')}{legacy}"
    )


#: how a verified cell names the latest line's seed choice (``ledger.SEED_CHOICES``)
SEED_CHOICE_TEXT = {
    "drawn": "drawn",
    "all": "every seed",
    "unrecorded": "choice unrecorded: a line of before signing",
}


#: how the learners are ranked, stated on the Markdown table and the HTML page
RANKING_RULE = (
    "Only entries whose seeds a verifier re-ran (the verification ledger) are ranked; the "
    "others are listed apart as unverified. Every protocol and suite has one table per track, "
    "each with its ranking rule: learnt skills (the problem of the paper), given skills (skills "
    "scripted or competent before training: goal discovery and practice allocation only) and "
    "privileged (told the dependency graph, such as the oracle: bounds, not ranked). The "
    "track is measured from the records where it can be (skill competence at epoch 0, before "
    "any training, above that of random plus a margin puts an entry in given skills) and declared "
    "by the agent where it cannot (scripted motion); definitions in docs/metrics.md, Tracks. "
    "The rank column gives the paired verdict of each ranked entry against the one above it "
    "(2 (1 ahead), or 2 (tied with 1): a Wilcoxon signed-rank test on the seeds they share of "
    "the metric the track ranks by, Holm-corrected within the table; docs/metrics.md, Paired "
    "comparisons)."
)


@dataclass(frozen=True)
class TrackRanking:
    """How one track's table is ordered, and the rule stated above it.

    :param rule: the ranking rule, one sentence.
    :param order: the entries in that order.
    :param column: the header of the column that orders them (shown right after the names).
    :param compared_on: the task-competence metric whose per-seed values the paired verdict
        of the ranking column compares (:func:`rank_cells`).
    """

    rule: str
    order: Order
    column: str
    compared_on: str = "final"


Column = tuple[str, Callable[[Mapping[str, Any]], str]]


def _task(entry: Mapping[str, Any]) -> Mapping[str, Any]:
    return entry["summary"]["task_competence"]


def metric_column(metric: Metric, curve: str = "task_competence") -> Column:
    """The column of one metric of a curve (:data:`~hgrail_bench.harness.metrics.METRICS`):
    ``task competence: AUC``, an entry's ``mean [95% CI]`` (and fractions of seeds)."""

    def cell(entry: Mapping[str, Any]) -> str:
        return format_agg(entry["summary"][curve].get(metric.key), metric.digits)

    return (f"{CURVES[curve]}{metric.leaderboard}", cell)


def table_columns(change: bool, depths: Sequence[str], transfer: bool = False) -> list[Column]:
    """The leaderboard's columns, each header naming its metric: (header, cell of an entry).
    The Markdown table and the HTML page show the same; the metrics' columns come from the
    metric table (:data:`~hgrail_bench.harness.metrics.METRICS`); ``transfer``: with the robot's
    (:mod:`hgrail_bench.leaderboard.transfer`), in a table where an entry has a transfer score."""
    columns: list[Column] = [
        ("name", lambda e: e["name"]),
        ("system", lambda e: e["system"]),
        ("code", lambda e: e["code_label"]),
        ("seeds", lambda e: str(e["seeds"])),
        *TRACK_COLUMNS,
        metric_column(METRIC["final"]),
        ("task competence: IQM of final", lambda e: f"{_task(e)['final']['iqm']:.2f}"),
    ]
    if depths:
        columns.append(
            (
                f"task competence: final by goal depth {'/'.join(depths)}",
                lambda e: format_depths(
                    e["summary"].get("by_depth", {}).get("task_competence"), depths
                ),
            )
        )
    columns += [metric_column(m) for m in METRICS if m.key != "final" and not m.change]
    columns.append(metric_column(METRIC["final"], "skill_competence"))
    if transfer:
        columns += [(ROBOT_HEADER, robot_cell), (KEPT_HEADER, kept_cell)]
    if change:
        columns += [metric_column(m) for m in METRICS if m.change]
    columns += [
        ("config hash", lambda e: f"`{e['config_hash']}`"),
        ("verified (seeds re-run, when, CPU)", verification_cell),
    ]
    return columns


def rank_key(entry: Mapping[str, Any], *keys: str) -> tuple[Any, ...]:
    """A sort key of an entry: the means over seeds of its task-competence metrics ``keys``,
    each the better first (:meth:`~hgrail_bench.harness.metrics.Metric.sort_key`), then its name."""
    task = _task(entry)
    return (*(METRIC[key].sort_key(task[key]["mean"]) for key in keys), entry["name"])


def ranked(entries: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """Entries by the mean final task competence (ties: its AUC, then the name)."""

    return sorted(entries, key=lambda entry: rank_key(entry, "final", "auc"))


def ranked_by_auc(entries: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """Entries by the mean task-competence AUC (ties: fewer epochs to 90%, first hit, then
    the name): sample efficiency, for a track whose final level saturates."""

    return sorted(entries, key=lambda entry: rank_key(entry, "auc", "epochs_to_90"))


#: each track's order and rule on a protocol's tables
PROTOCOL_RANKINGS: dict[Track, TrackRanking] = {
    LEARNT: TrackRanking(
        "Ranked by the mean over seeds of the final task competence (ties: its AUC, then the "
        "name); both perceptions are ranked together (the perception column says which one "
        "each entry reads).",
        ranked,
        metric_column(METRIC["final"])[0],
    ),
    GIVEN: TrackRanking(
        "Ranked by the mean over seeds of the task-competence AUC, that is sample efficiency, "
        "since the final level saturates (ties: fewer epochs to 90%, first hit, then the name).",
        ranked_by_auc,
        metric_column(METRIC["auc"])[0],
        compared_on="auc",
    ),
    PRIVILEGED: TrackRanking(
        "Bounds, not ranked (listed by final task competence).",
        ranked,
        metric_column(METRIC["final"])[0],
    ),
}


def protocol_best_by_depth(entries: Sequence[Mapping[str, Any]]) -> dict[str, tuple[float, str]]:
    """For each goal depth, the best mean final task competence of ``entries`` there and the
    entry that has it (``name / system``)."""
    best: dict[str, tuple[float, str]] = {}
    for entry in entries:
        for depth, found in (
            entry["summary"].get("by_depth", {}).get("task_competence") or {}
        ).items():
            value = found.get("final", {}).get("mean")
            if value is not None and (depth not in best or value > best[depth][0]):
                best[depth] = (float(value), f"{entry['name']} / {entry['system']}")
    return best


def protocol_depths(entries: Sequence[Mapping[str, Any]]) -> list[str]:
    return depth_keys([e["summary"] for e in entries], "task_competence")


Order = Callable[[Sequence[Mapping[str, Any]]], list[Mapping[str, Any]]]


def scores_by_seed(entry: Mapping[str, Any], metric: str = "final") -> dict[int, float]:
    """A protocol entry's per-seed task competence ``metric`` by seed index."""
    values = _task(entry)[metric]["per_seed"]
    return dict(zip(entry["seed_indices"], values, strict=True))


def rank_cells(ordered: Sequence[Mapping[str, Any]], compared_on: str = "final") -> list[str]:
    """The ranking column of a ranked table, in its order: each rank with the paired verdict
    against the entry above on their shared seeds (:func:`~hgrail_bench.analysis.paired.
    down_the_ranking` of the per-seed task competence ``compared_on``, Holm-corrected within
    the table): ``2 (1 ahead)``, ``3 (tied with 2)``; the rank alone for the first entry, one
    sharing no seed with the entry above, or entries without per-seed seed indices (suites)."""
    ranks = [str(rank) for rank in range(1, len(ordered) + 1)]
    if not all("seed_indices" in e for e in ordered):
        return ranks
    found = down_the_ranking([scores_by_seed(e, compared_on) for e in ordered])
    for i, comparison in enumerate(found):
        if comparison is not None:
            ranks[i] += {
                AHEAD: f" ({i} ahead)",
                TIED: f" (tied with {i})",
                BEHIND: f" (ahead of {i})",
            }[comparison.verdict]
    return ranks


#: the columns that describe an entry rather than measure it (where its code comes from, its
#: seeds, why it is in its track, its hash and verification): a table's second part, so that
#: the ranking figure comes right after the names
DETAIL_COLUMNS = frozenset(
    {"code", "seeds", "tasks", "seeds per task", "config hash", *(t for t, _ in TRACK_COLUMNS)}
)
#: the columns that name an entry, first in both parts of a table
NAME_COLUMNS = ("name", "system")


def is_detail(title: str) -> bool:
    """Whether the column ``title`` goes to a table's details part."""
    return title in DETAIL_COLUMNS or title.startswith("verified")


@dataclass(frozen=True)
class TableLayout:
    """A track's table in two parts: the ranking (the names, the ranking figure, the other
    metrics) and the details (the names again, then what describes an entry).

    :param names: the name columns.
    :param ranking: the column the track is ranked by.
    :param metrics: the other measured columns, in the metric table's order.
    :param details: the describing columns.
    """

    names: list[Column]
    ranking: Column
    metrics: list[Column]
    details: list[Column]


def layout(columns: Sequence[Column], ranking_header: str) -> TableLayout:
    """Split ``columns`` into :class:`TableLayout`'s parts; ``ranking_header`` must be one
    of them."""
    names = [c for c in columns if c[0] in NAME_COLUMNS]
    (ranking,) = [c for c in columns if c[0] == ranking_header]
    rest = [c for c in columns if c[0] not in NAME_COLUMNS and c is not ranking]
    return TableLayout(
        names,
        ranking,
        [c for c in rest if not is_detail(c[0])],
        [c for c in rest if is_detail(c[0])],
    )


def ranking_cell(entry: Mapping[str, Any], ranking: Column) -> str:
    """The text of an entry's ranking cell: its figure with the 95% CI (one function, so that
    what the ranking column says is decided in one place)."""
    return ranking[1](entry)


def _markdown_cell(title: str, text: str) -> str:
    return markdown_text(text) if is_submitted(title) else escape_cell(text)


def _markdown_table(
    entries: Sequence[Mapping[str, Any]], columns: Sequence[Column], ranks: Sequence[str]
) -> list[str]:
    header = ["rank"] + [title for title, _ in columns]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for rank, entry in zip(ranks, entries, strict=True):
        row = [rank] + [_markdown_cell(title, cell(entry)) for title, cell in columns]
        lines.append("| " + " | ".join(row) + " |")
    return lines


def _markdown_ranking(
    entries: Sequence[Mapping[str, Any]], parts: TableLayout, ranks: Sequence[str]
) -> list[str]:
    """The ranking part; its ranking cells from :func:`ranking_cell`."""
    ranking = (parts.ranking[0], lambda e: ranking_cell(e, parts.ranking))
    return _markdown_table(entries, [*parts.names, ranking, *parts.metrics], ranks)


def markdown_tables(
    entries: Sequence[Mapping[str, Any]],
    columns: Sequence[Column],
    heading: str,
    rankings: Mapping[Track, TrackRanking] = PROTOCOL_RANKINGS,
    best_by_depth: Callable[[Sequence[Mapping[str, Any]]], Mapping[str, tuple[float, str]]] = (
        protocol_best_by_depth
    ),
    level: float = 0.9,
) -> list[str]:
    """One table per track that has entries (:func:`~hgrail_bench.leaderboard.tracks.by_track`),
    each under a heading ``Track (heading)`` with its ranking rule, then which goal depths no entry
    of the track solves (final below ``level``)."""
    lines = []
    for track, mine in by_track(entries):
        ranking = rankings[track]
        ordered = ranking.order(mine)
        ranked = track != PRIVILEGED
        ranks = rank_cells(ordered, ranking.compared_on) if ranked else ["-"] * len(ordered)
        parts = layout(columns, ranking.column)
        lines += [
            f"### {track.capitalize()} ({heading})",
            "",
            f"{DESCRIPTIONS[track].capitalize()}. {ranking.rule}",
        ]
        lines += ["", *_markdown_ranking(ordered, parts, ranks), ""]
        # the best entry of each depth is named in prose: its name is the submitter's
        best = {d: (v, markdown_text(who)) for d, (v, who) in best_by_depth(mine).items()}
        if problems := open_problems_line(track, best, level):
            lines += [problems, ""]
        lines += [f"Details ({track}, {heading}): {DETAILS_SENTENCE}", ""]
        lines += [*_markdown_table(ordered, [*parts.names, *parts.details], ranks), ""]
    return lines


#: what a table's details part holds, said above it
DETAILS_SENTENCE = (
    "where the code comes from, the seeds, why the entry is in its track, the config hash and "
    "the verification, in the ranking's order."
)


def heading_anchor(heading: str) -> str:
    """The anchor GitHub gives a Markdown heading: lower case, punctuation but ``-`` and ``_``
    dropped, spaces as ``-``."""
    return re.sub(r"[^\w\- ]", "", heading.lower()).replace(" ", "-")


def markdown_contents(lines: Sequence[str]) -> list[str]:
    """A contents list of the ``##`` sections in ``lines``, each with its ``###`` tables."""
    sections: list[tuple[str, list[str]]] = []
    for line in lines:
        if line.startswith("## "):
            sections.append((line[3:], []))
        elif line.startswith("### ") and sections:
            sections[-1][1].append(line[4:])
    out = ["Contents:", ""]
    for section, tables in sections:
        links = ", ".join(f"[{t.split(' (')[0].lower()}](#{heading_anchor(t)})" for t in tables)
        out.append(f"- [{section}](#{heading_anchor(section)})" + (f": {links}" if links else ""))
    return [*out, ""]
