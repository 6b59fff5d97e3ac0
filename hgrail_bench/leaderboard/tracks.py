"""Leaderboard tracks: which problem an entry solved, decided from its records where they can
tell and from what its agent declares where they cannot (``docs/metrics.md``, "Tracks").

- *learnt skills* (the paper's problem): the agent learns its skills. An entry is here only if
  its agent does not declare ``scripted_motion`` and its skill competence at the first
  evaluation (epoch 0, before any training) is at most :data:`LEARNT_SKILL_BOUND`: what
  untrained systems get, plus a margin.
  An entry whose motor-remap audit (``audit.py``) failed is moved out of it.
- *given skills* (goal discovery and practice allocation only): every other learner.
- *privileged* (told the dependency graph: ``privileged`` non-empty), as the oracle.

Reading an entry's declarations imports nothing it names beyond the installed systems (a
built-in or an entry point): an import path ``module:Class`` is never imported here, and its
declarations count as unknown (the measured test still applies).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..errors import UserError
from ..harness import untrusted

Track = Literal["learnt skills", "given skills", "privileged"]
LEARNT: Track = "learnt skills"
GIVEN: Track = "given skills"
PRIVILEGED: Track = "privileged"
#: in the order the leaderboard lists them (the paper's track first)
TRACKS: tuple[Track, ...] = (LEARNT, GIVEN, PRIVILEGED)
DESCRIPTIONS: dict[Track, str] = {
    LEARNT: "skills learnt from scratch, and the goals, their interdependencies and the "
    "practice allocation (the paper's problem)",
    GIVEN: "skills scripted or competent before training (declared scripted motion, or "
    "first-evaluation skill competence above the untrained bound): goal discovery and "
    "practice allocation only",
    PRIVILEGED: "told the dependency graph (the oracle)",
}

#: random's skill competence at epoch 0 on its reference records: the largest mean over seeds
#: of its entries in the six-button world (exp1: 5 of 120 outcomes; random-test: 0 of 600).
#: What an untrained system gets by chance; ``tests/test_tracks.py`` recomputes it from the
#: records, and checks that random in the generated worlds (scale) gets about as much.
UNTRAINED_SKILL_COMPETENCE = 5 / 120
#: the margin above it. Chance alone stays far below (an untrained rate of 0.05 over the 120
#: outcomes of 20 seeds reaches 0.24 with probability below 1e-9; single seeds of untrained
#: learners reach 0.5, but means over 20 do not pass 0.05), while scripted motion is at 1.00:
#: the bound catches an agent competent at a quarter of its goals before training.
UNTRAINED_MARGIN = 0.2
#: the most first-evaluation skill competence the learnt-skills track admits.
LEARNT_SKILL_BOUND = UNTRAINED_SKILL_COMPETENCE + UNTRAINED_MARGIN

PERCEPTIONS = {"paper": "paper (d, s)", "vector": "vector (d, s, offsets)"}


def first_skill_competence(runs: Sequence[Mapping[str, Any]]) -> float:
    """The mean over runs of the skill competence (mean over goals) at the first evaluation,
    epoch 0, before any training.

    :param runs: raw per-seed records (a suite's: every task's).
    :raises UserError: a run whose first evaluation is not at epoch 0.
    """
    firsts = []
    for run in runs:
        first = run["evals"][0]
        if first["epoch"] != 0:
            raise UserError(f"seed {run.get('seed_index')}: the first evaluation is not at epoch 0")
        firsts.append(float(np.mean(first["skill"])))
    return float(np.mean(firsts))


@dataclass(frozen=True)
class Declared:
    """What an entry's agent class declares; ``None`` where the class is not installed here.

    :param scripted_motion: :attr:`Agent.scripted_motion`.
    :param perception: :attr:`Agent.perception` (``paper`` or ``vector``).
    :param privileged: :attr:`Agent.privileged` is non-empty.
    """

    scripted_motion: bool | None
    perception: str | None
    privileged: bool


def declared(system_type: str) -> Declared:
    """The declarations of a built-in system; unknown for anything else, which is not
    imported to find out (as :func:`hgrail_bench.leaderboard.schema.is_privileged`)."""
    from ..agents import registry

    if ":" in system_type or system_type not in registry.TARGETS:
        return Declared(None, None, False)
    # the registry's table, not the class: a system of an optional extra that is not
    # installed here (hgrail_torchrl) is still listed with its declarations
    found = registry.declaration(system_type)
    return Declared(found.scripted_motion, found.perception, bool(found.privileged))


def assign(
    privileged: bool,
    scripted_motion: bool | None,
    first_skill: float,
    motor_audit: Mapping[str, Any] | None = None,
    audit_required: bool = False,
) -> Track:
    """The track of an entry: privileged if told the graph; given skills if it declares
    scripted motion, its first-evaluation skill competence is above the bound, it failed
    the motor-remap audit (``motor_audit``: an :meth:`AuditResult.as_json`, ``None`` when not
    audited), or it needs a passed audit (``audit_required``: an outside system) and has
    none; else learnt."""
    if privileged:
        return PRIVILEGED
    if scripted_motion or first_skill > LEARNT_SKILL_BOUND or failed_audit(motor_audit):
        return GIVEN
    if audit_required and motor_audit is None:
        return GIVEN
    return LEARNT


def failed_audit(motor_audit: Mapping[str, Any] | None) -> bool:
    """Whether a motor-remap audit's verdict (``None``: not audited) is a failure."""
    return motor_audit is not None and not motor_audit["passed"]


def reason(
    track: Track,
    scripted_motion: bool | None,
    first_skill: float,
    motor_audit: Mapping[str, Any] | None = None,
    audit_required: bool = False,
) -> str:
    """Why an entry is in ``track``, in a few words."""
    if track == PRIVILEGED:
        return "told the graph"
    if track == LEARNT:
        bound = LEARNT_SKILL_BOUND
        why = f"no scripted motion; epoch-0 skill competence {first_skill:.2f} <= {bound:.2f}"
        if motor_audit is not None:
            why += f"; passed the motor-remap audit ({motor_audit['remapped_mean']:.2f} remapped)"
        return why
    reasons = ["declares scripted motion"] if scripted_motion else []
    if first_skill > LEARNT_SKILL_BOUND:
        reasons.append(f"epoch-0 skill competence {first_skill:.2f} > {LEARNT_SKILL_BOUND:.2f}")
    if motor_audit is not None and not motor_audit["passed"]:
        reasons.append(f"failed the motor-remap audit: {motor_audit['reason']}")
    if audit_required and motor_audit is None:
        reasons.append(
            "an outside system without a passed motor-remap audit (learnt skills need one)"
        )
    return "; ".join(reasons)


def entry_fields(system_type: str, runs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """What ``verify`` adds to a leaderboard entry for its track: ``first_skill_competence``
    (measured), ``scripted_motion`` and ``perception`` (declared; ``None``: unknown). The
    track itself is decided at table time by :func:`track_of`, from these and the entry's
    ``privileged`` (which a verified re-run may set).

    :param system_type: the config's ``type`` of the entry's system.
    :param runs: its raw per-seed records (a suite's: every task's).
    """
    found = declared(system_type)
    return {
        "first_skill_competence": first_skill_competence(runs),
        "scripted_motion": found.scripted_motion,
        "perception": found.perception,
    }


def track_of(entry: Mapping[str, Any]) -> Track:
    """The track of a leaderboard entry (:func:`assign` on its fields; ``motor_audit``, the
    verdict of its motor-remap audit, when ``verify`` has recorded one)."""
    return assign(
        entry["privileged"],
        entry["scripted_motion"],
        entry["first_skill_competence"],
        entry.get("motor_audit"),
        bool(entry.get("audit_required")),
    )


def track_reason(entry: Mapping[str, Any]) -> str:
    """Why the entry is in its track (:func:`reason`)."""
    return reason(
        track_of(entry),
        entry["scripted_motion"],
        entry["first_skill_competence"],
        entry.get("motor_audit"),
        bool(entry.get("audit_required")),
    )


def format_perception(perception: str | None) -> str:
    # the ledger's record of a re-run may say anything: only a known perception is shown
    known = isinstance(perception, str) and perception in PERCEPTIONS
    return PERCEPTIONS[perception] if known else "unknown (not installed)"  # type: ignore[index]


def format_scripted(scripted_motion: bool | None) -> str:
    if scripted_motion is None or type(scripted_motion) is not bool:
        return "unknown (not installed)"
    return "yes" if scripted_motion else "no"


#: the columns that decide the track, as (header, cell of an entry), shown in every table
TRACK_COLUMNS = [
    ("track: why", track_reason),
    (
        "skill competence at epoch 0 (before training, measured)",
        lambda e: f"{e['first_skill_competence']:.2f}",
    ),
    ("scripted motion (declared)", lambda e: format_scripted(e["scripted_motion"])),
    ("perception (declared)", lambda e: format_perception(e["perception"])),
]


def by_track(entries: Sequence[Mapping[str, Any]]) -> list[tuple[Track, list[Mapping[str, Any]]]]:
    """The entries of each track that has some, in :data:`TRACKS` order."""
    groups = [(track, [e for e in entries if track_of(e) == track]) for track in TRACKS]
    return [(track, mine) for track, mine in groups if mine]


def identical_seeds(runs: Sequence[Mapping[str, Any]]) -> tuple[int, int] | None:
    """The first two seed indices whose records are the same apart from their index."""
    seen: dict[str, int] = {}
    for position, run in enumerate(runs):
        body = repr(sorted((k, repr(v)) for k, v in run.items() if k != "seed_index"))
        index = int(run.get("seed_index", position))
        if body in seen:
            return seen[body], index
        seen[body] = index
    return None


def deterministic_message(system: str, pair: tuple[int, int]) -> str:
    """The one line that tells the author of a deterministic agent what to do."""
    return (
        f"{system}: seeds {pair[0]} and {pair[1]} have identical records, so the agent draws "
        "nothing from its seed: draw every random choice from self.rng (training) and the rng "
        "given to act (evaluation); a truly deterministic agent has one result, and the "
        "leaderboard needs distinct seeds"
    )


def refuse_identical_seeds(system: str, runs: Sequence[Mapping[str, Any]], where: str = "") -> None:
    """Raise the one-line :class:`UserError` of :func:`deterministic_message` if two seeds
    have identical records (``where`` prefixes it: ``task t: ``)."""
    pair = identical_seeds(runs)
    if pair is not None:
        raise UserError(where + deterministic_message(system, pair))


def _problem_order(key: str) -> tuple[int, int]:
    """Goal depths (``"3"``) first, then world sizes (``"12 buttons"``), each in order."""
    return (0, int(key)) if key.isdigit() else (1, int(key.split()[0]))


def unsolved_depths(
    best: Mapping[str, tuple[float, str]], level: float
) -> list[tuple[str, float, str]]:
    """The goal depths (and world sizes, keyed ``"N buttons"``) that no entry solves:
    ``(key, best final, its entry)`` for each whose best final task competence is below
    ``level``.

    :param best: depth -> (the best final task competence of any entry there, that entry).
    :param level: what counts as solved (the threshold of epochs to 90%).
    """
    return [
        (d, v, who)
        for d, (v, who) in sorted(best.items(), key=lambda i: _problem_order(i[0]))
        if v < level
    ]


def _problem_label(key: str) -> str:
    return f"depth {key}" if key.isdigit() else f"the worlds of {key}"


def open_problems_line(track: Track, best: Mapping[str, tuple[float, str]], level: float) -> str:
    """One sentence: which goal depths (and world sizes) no entry of ``track`` solves (final
    below ``level``)."""
    if not best:
        return ""
    open_ = unsolved_depths(best, level)
    if not open_:
        what = "goal depth" if all(k.isdigit() for k in best) else "goal depth and world size"
        return f"Open problems ({track}): none, every {what} has an entry at {level:.1f} or above."
    listed = "; ".join(f"{_problem_label(d)} (best: {who} {v:.2f})" for d, v, who in open_)
    return (
        f"Open problems ({track}): no entry reaches {level:.1f} final task competence on the "
        f"goals of {listed}."
    )


def reference_figures(folder: Path) -> list[tuple[str, str, float, Track]]:
    """Each submission file of ``folder`` with its system, first-evaluation skill competence
    and track (a readout of the records, without the leaderboard's checks).

    :param folder: a folder of submissions (``leaderboard/submissions/``).
    """
    out = []
    for path in sorted([*folder.glob("*.json"), *folder.glob("*.json.gz")]):
        # bounded as the leaderboard reads a submission (harness/untrusted.py)
        data = untrusted.load_json_file(
            path, untrusted.MAX_SUBMISSION_BYTES, gunzip=path.suffix == ".gz", follow=False
        )
        if "suite" in data:
            runs = [r for task in data["tasks"].values() for r in task["runs"]]
            kind = next(iter(data["tasks"].values()))["config"]["systems"][data["system"]]["type"]
        else:
            runs, kind = data["runs"], data["config"]["systems"][data["system"]]["type"]
        found = declared(kind)
        first = first_skill_competence(runs)
        out.append(
            (
                path.name,
                data["system"],
                first,
                assign(found.privileged, found.scripted_motion, first),
            )
        )
    return out


# python -m hgrail_bench.leaderboard.tracks [FOLDER]: the figure of every entry
if __name__ == "__main__":
    import sys

    from ..harness.shipped import DEFAULT_SUBMISSIONS_DIR

    where = Path(sys.argv[1]) if len(sys.argv) > 1 else DEFAULT_SUBMISSIONS_DIR
    print(f"learnt skills admit an epoch-0 skill competence of at most {LEARNT_SKILL_BOUND:.3f}")
    for name, system, first, track in reference_figures(where):
        print(f"{name}\t{system}\t{first:.3f}\t{track}")
