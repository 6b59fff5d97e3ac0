"""The motor-remap audit of the learnt-skills track (``docs/metrics.md``, "The motor-remap
audit").

The track's measured test reads the first evaluation only (epoch 0, before training), so an
agent that moves at random until its first training epoch and then scripts straight-line
reaches from the perception's offsets passes it. What such an agent relies on is the action's
known meaning (the wrist's Cartesian displacement). The audit re-runs drawn seeds of an entry
from scratch with the world's action axes hidden behind a signed permutation
(:class:`~hgrail_bench.envs.remap.Remap`, a fresh one per seed, drawn with :mod:`secrets`):
a learner learns the remapped world as it learns the plain one, since nothing in it prefers
an axis or a sign, while scripted motion moves the wrist the wrong way. The entry passes when
its final task competence under the remap, mean over the drawn seeds, is not below its own
submitted finals of the same seeds by more than :func:`tolerance`.

Each re-run is also under a hidden relabelling of the graph
(:class:`~hgrail_bench.envs.relabel.Relabel`, a fresh one per seed, drawn with :mod:`secrets`):
the buttons permuted in every graph of the schedule, the world unchanged, so that an agent
that looks its graph up in a table keyed by what it sees (the suites' graphs are public)
pursues the wrong preconditions, while a learner faces a graph of the same structure. One
re-run, one verdict for both: the relabelling costs no re-run of its own, and an entry that
fails it is out of learnt skills as scripted motion is. An audit stored before the
relabelling existed (no ``relabels``) reads and rescores as it was.

It cannot see an agent that identifies the remap in a few moves (it observes the offsets
change) and then scripts: that agent learns 9 numbers of motor map, and the audit treats it
as a learner; nor one that tells a relabelled graph from its table's in a few presses.
"""

from __future__ import annotations

import math
import secrets
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..envs.relabel import Relabel
from ..envs.remap import Remap
from ..errors import UserError
from ..harness.config import RunConfig
from ..harness.metrics import seed_metrics
from .budget import seed_budget
from .replicate import draw_seeds, rerun_seed
from .tables import markdown_text

#: seeds re-run under a remap (each its own): with the tolerance below, enough to separate
#: a learner from scripted motion (the delayed-scripting agent of ``tests/test_audit.py``
#: falls by 0.72-0.89 over three seeds, whichever the remaps) at an affordable cost (three
#: re-runs of the entry's seeds, as many as ``verify --rerun 3``).
AUDIT_SEEDS = 3
#: the one-sided normal quantile of 0.001: a learner whose outcomes a remap does not change
#: fails the test with probability about 0.001 (the normal approximation of a difference of
#: means; a false failure moves an honest entry out of its track, so it is kept rare, while
#: scripted motion falls several tolerances below).
Z_ONE_SIDED = 3.09
#: the smallest tolerance: one goal lost at every final evaluation of one of the three seeds
#: costs 1 / (6 goals x 3 seeds) = 0.056 of the mean, and an entry whose seeds agree
#: exactly (M-GRAIL: 0.33 on each, a sample deviation of 0) must be allowed that and a little
#: more; still far below the fall of scripted motion.
TOLERANCE_FLOOR = 0.10
#: the largest tolerance, whatever the spread the entry's own seeds show (an entry could
#: spread its seeds on purpose to widen it): an agent whose motion collapses under the remap
#: to a random mover's (exp1: 0.13) can then claim at most 0.53 of its own, below every
#: learnt reference but the two lowest (M-GRAIL 0.33, flat_ppo 0.31), the place a cap of 0.30
#: would leave it too; 0.40 keeps the most spread references' false failures near 1%
#: (flat_sac, sd 0.29 over 20 seeds: 0.40 is 2.3 standard deviations of the difference).
TOLERANCE_CAP = 0.40


def final_task_competence(config: RunConfig, records: Mapping[str, Any]) -> float:
    """One seed's final task competence (``summarize``'s per-seed ``final``: the mean of the
    last ``metrics.final_fraction`` of its evaluations)."""
    return float(seed_metrics(config, records)["task_competence"]["final"] or 0.0)


def spread(own_finals: Sequence[float]) -> float:
    """The seed-to-seed standard deviation (ddof 1) of an entry's final task competence;
    NaN for fewer than two seeds (unknown)."""
    return float(np.std(own_finals, ddof=1)) if len(own_finals) > 1 else float("nan")


def pooled_spread(own_by_task: Sequence[Sequence[float]]) -> float:
    """A suite entry's within-task seed-to-seed standard deviation, pooled over its tasks
    (the root of the mean of each task's variance): a remapped seed of a task is compared
    with its own task's level, so the tasks' different levels are no part of the noise.
    NaN when no task has two seeds."""
    variances = [float(np.var(f, ddof=1)) for f in own_by_task if len(f) > 1]
    return float(np.sqrt(np.mean(variances))) if variances else float("nan")


def tolerance(sd: float, count: int, submitted: int) -> float:
    """How far below the entry's own level the remapped mean may fall over ``count`` seeds.

    Under the remap a learner's seed is another draw from the distribution its seeds come
    from (the remap is a symmetry of its learning problem, not of its seed's random numbers,
    so the remapped and the own run of a seed are as independent as two seeds). So the
    remapped mean over ``count`` seeds is compared with the entry's mean over all its
    ``submitted`` seeds (pairing a seed with its own run would add nothing but the luck of
    the seeds drawn), and their difference has standard deviation
    ``sd * sqrt(1 / count + 1 / submitted)``, where ``sd`` is the seed-to-seed standard
    deviation of the final task competence, estimated from every submitted seed of the
    entry (:func:`spread`, :func:`pooled_spread`). The tolerance is :data:`Z_ONE_SIDED` of
    those, within [:data:`TOLERANCE_FLOOR`, :data:`TOLERANCE_CAP`] (the cap alone where the
    spread is unknown: one seed).

    :param sd: the entry's seed-to-seed standard deviation (NaN: unknown).
    :param count: seeds audited.
    :param submitted: the entry's seeds (a suite's: the fewest of a task audited).
    """
    if math.isnan(sd):
        return TOLERANCE_CAP
    sigma = sd * math.sqrt(1.0 / count + 1.0 / submitted)
    return float(np.clip(Z_ONE_SIDED * sigma, TOLERANCE_FLOOR, TOLERANCE_CAP))


@dataclass(frozen=True)
class AuditResult:
    """The verdict of :func:`motor_audit`.

    :param system: the entry's system.
    :param seeds: the seed indices re-run (drawn by the verifier).
    :param remaps: each seed's remap (drawn per seed, shown after the fact).
    :param remapped: each seed's final task competence under its remap.
    :param own: the same seeds' final task competence in the submitted records (shown).
    :param reference: the entry's level: the mean final task competence of all its
        submitted seeds (a suite's: the mean over the audited runs of their task's mean).
    :param own_sd: the seed-to-seed standard deviation of the entry's own finals (all seeds;
        a suite's pooled within tasks; NaN: one seed).
    :param submitted: the entry's submitted seeds (a suite's: the fewest of a task audited).
    :param tolerance: how far below ``reference`` the remapped mean may be.
    :param passed: the remapped mean is at least ``reference`` minus the tolerance.
    :param reason: one line saying why.
    :param tasks: a suite entry's task of each seed (``None`` for a protocol's entry).
    :param relabels: each seed's relabelling of the graph (drawn per seed, shown after the
        fact); ``None``: an audit stored before the relabelling existed (remap alone).
    """

    system: str
    seeds: list[int]
    remaps: list[Remap]
    remapped: list[float]
    own: list[float]
    reference: float
    own_sd: float
    submitted: int
    tolerance: float
    passed: bool
    reason: str
    tasks: list[str] | None = None
    relabels: list[Relabel] | None = None

    @property
    def remapped_mean(self) -> float:
        return float(np.mean(self.remapped))

    @property
    def own_mean(self) -> float:
        """The submitted finals of the audited seeds, mean (shown; the test uses
        :attr:`reference`)."""
        return float(np.mean(self.own))

    def as_json(self) -> dict[str, Any]:
        """A ledger line's ``motor_audit`` block (plain JSON)."""
        return {
            "test": "motor remap" if self.relabels is None else "motor remap and graph relabel",
            "system": self.system,
            "seeds": list(self.seeds),
            **({} if self.tasks is None else {"tasks": list(self.tasks)}),
            "remaps": [r.as_json() for r in self.remaps],
            **({} if self.relabels is None else {"relabels": [r.as_json() for r in self.relabels]}),
            "remapped_final": [round(v, 6) for v in self.remapped],
            "own_final": [round(v, 6) for v in self.own],
            "remapped_mean": round(self.remapped_mean, 6),
            "own_mean": round(self.own_mean, 6),
            "reference_mean": round(self.reference, 6),
            "own_sd": None if math.isnan(self.own_sd) else round(self.own_sd, 6),
            "submitted_seeds": self.submitted,
            "tolerance": round(self.tolerance, 6),
            "rule": {
                "z": Z_ONE_SIDED,
                "floor": TOLERANCE_FLOOR,
                "cap": TOLERANCE_CAP,
                "tolerance": "clip(z * own_sd * sqrt(1 / seeds + 1 / submitted_seeds), floor, cap)",
                "pass": "remapped_mean >= reference_mean - tolerance",
            },
            "passed": self.passed,
            "reason": self.reason,
        }


def verdict(
    system: str,
    seeds: Sequence[int],
    remaps: Sequence[Remap],
    remapped: Sequence[float],
    own: Sequence[float],
    finals: Sequence[float] | Mapping[str, Sequence[float]],
    tasks: Sequence[str] | None = None,
    relabels: Sequence[Relabel] | None = None,
) -> AuditResult:
    """The audit's test on measured finals (:func:`motor_audit` without the re-runs).

    :param own: the submitted finals of the audited seeds.
    :param finals: the entry's submitted final of every seed; a suite's by task (every task
        of ``tasks`` at least).
    :param tasks: a suite entry's task of each audited seed.
    :param relabels: each seed's relabelling of the graph (``None``: a remap alone, as audits
        stored before the relabelling were).
    """
    if isinstance(finals, Mapping):
        if tasks is None:
            raise ValueError("a suite's finals by task need the task of each audited seed")
        audited = {t: [float(v) for v in finals[t]] for t in tasks}
        reference = float(np.mean([np.mean(audited[t]) for t in tasks]))
        sd = pooled_spread([list(f) for f in finals.values()])
        submitted = min(len(f) for f in audited.values())
    else:
        reference, sd, submitted = float(np.mean(finals)), spread(finals), len(finals)
    tol = tolerance(sd, len(seeds), submitted)
    low = float(np.mean(remapped))
    passed = low >= reference - tol
    sign = ">=" if passed else "<"
    where = (
        [str(s) for s in seeds]
        if tasks is None
        else [f"{t}/{s}" for t, s in zip(tasks, seeds, strict=True)]
    )
    hidden = "a hidden motor remap" + ("" if relabels is None else " and graph relabelling")
    reason = (
        f"final task competence under {hidden} {low:.2f} {sign} submitted "
        f"{reference:.2f} - tolerance {tol:.2f} (seeds {', '.join(where)})"
    )
    if not passed and relabels is None:
        reason += ": its motion does not survive remapping the action axes (scripted motion?)"
    elif not passed:
        reason += (
            ": its motion does not survive remapping the action axes, or its goals "
            "relabelling the graph (scripted motion? a graph looked up?)"
        )
    return AuditResult(
        system=system,
        seeds=list(seeds),
        remaps=list(remaps),
        remapped=list(remapped),
        own=list(own),
        reference=reference,
        own_sd=sd,
        submitted=submitted,
        tolerance=tol,
        passed=passed,
        reason=reason,
        tasks=None if tasks is None else list(tasks),
        relabels=None if relabels is None else list(relabels),
    )


def motor_audit(
    config: RunConfig,
    system: str,
    runs: Sequence[Mapping[str, Any]],
    count: int = AUDIT_SEEDS,
    isolated: bool = False,
    *,
    seeds: Sequence[int] | None = None,
    remaps: Sequence[Remap] | None = None,
    relabels: Sequence[Relabel] | None = None,
    relabel: bool = False,
    progress: Callable[[str], None] | None = None,
    seed_budget_s: float | None = None,
) -> AuditResult:
    """Re-run ``count`` seeds of an entry from scratch, each under its own hidden motor remap
    (and graph relabelling, with ``relabel``), and compare their final task competence with
    the entry's own records of the same seeds.

    Every re-run is the original run (same world, seed index, backend, isolation) with the
    world's action axes remapped in training and evaluation alike and every graph of the
    schedule relabelled; nothing the agent, the records or the entry's config hold tells
    either.

    :param config: the entry's config (as recorded, defaults filled in; its ``metrics``
        decide the final, so pass the official ones to score as the leaderboard does).
    :param system: the entry's system.
    :param runs: its submitted per-seed records.
    :param count: seeds to draw (:func:`~hgrail_bench.leaderboard.replicate.draw_seeds`:
        the operating system's randomness).
    :param isolated: run the agent in its own process (systems that are not built in).
    :param seeds: these seeds instead of drawn ones (tests, or redoing an audit).
    :param remaps: these remaps instead of drawn ones, one per seed (tests).
    :param relabels: these relabellings instead of drawn ones, one per seed (tests).
    :param relabel: draw a relabelling per seed too (``audit --relabel``: a diagnostic, not
        the track's test; ``docs/metrics.md``).
    :param progress: called with one line per seed re-run.
    :param seed_budget_s: a built-in seed's wall-clock budget (``budget.py``; its protocol's
        when ``None``).
    :raises OverBudget: when a seed passes it.
    """
    by_index = {int(run["seed_index"]): run for run in runs}
    chosen = sorted(set(seeds)) if seeds else draw_seeds(runs, count)
    if unknown := sorted(set(chosen) - set(by_index)):
        raise UserError(f"{system}: no submitted seed {unknown[0]} to audit")
    drawn = list(remaps) if remaps is not None else [Remap.draw() for _ in chosen]
    labels = _relabels(relabels, [config] * len(chosen), relabel)
    if len(drawn) != len(chosen) or len(labels or chosen) != len(chosen):
        raise ValueError(
            f"{len(drawn)} remaps, {len(labels or ())} relabels for {len(chosen)} seeds"
        )
    finals = [final_task_competence(config, run) for run in runs]
    remapped, own = [], []
    for index, remap, label in zip(chosen, drawn, _each(labels, len(chosen)), strict=True):
        budget = seed_budget(config, seed_budget_s)
        records, _ = rerun_seed(config, system, index, "", isolated, remap, budget, label)
        remapped.append(final_task_competence(config, records))
        own.append(final_task_competence(config, by_index[index]))
        if progress is not None:
            under = f"remap {remap}" + ("" if label is None else f", relabel {label}")
            progress(
                f"{system}: seed {index} under {under}: final task "
                f"competence {remapped[-1]:.2f} (own {own[-1]:.2f})"
            )
    return verdict(system, chosen, drawn, remapped, own, finals, relabels=labels)


def _each(labels: list[Relabel] | None, count: int) -> list[Relabel | None]:
    """One relabelling (or none) per audited run."""
    return list(labels) if labels is not None else [None] * count


def _relabels(
    given: Sequence[Relabel] | None, configs: Sequence[RunConfig], draw: bool
) -> list[Relabel] | None:
    """``given``, else with ``draw`` a relabelling drawn for each config's graphs (with
    :mod:`secrets`), else none (the remap alone)."""
    if given is not None:
        return list(given)
    if not draw:
        return None
    return [Relabel.draw([g for _, g in c.task().schedule.entries]) for c in configs]


def suite_audit(
    tasks: Mapping[str, tuple[RunConfig, Sequence[Mapping[str, Any]]]],
    system: str,
    count: int = AUDIT_SEEDS,
    isolated: bool = False,
    *,
    pairs: Sequence[tuple[str, int]] | None = None,
    remaps: Sequence[Remap] | None = None,
    relabels: Sequence[Relabel] | None = None,
    relabel: bool = False,
    progress: Callable[[str], None] | None = None,
    seed_budget_s: float | None = None,
) -> AuditResult:
    """:func:`motor_audit` of a suite entry: ``count`` (task, seed) runs drawn among all of
    its tasks' (with :mod:`secrets`), each re-run under its own remap (and relabelling of its
    task's graphs, with ``relabel``) with its task's config,
    against the same run's submitted final; the spread is pooled within tasks
    (:func:`pooled_spread`).

    :param tasks: task -> (its config, the entry's runs of it).
    :param pairs: these (task, seed index) runs instead of drawn ones.
    """
    every = [(task, int(run["seed_index"])) for task, (_, runs) in tasks.items() for run in runs]
    chosen = list(pairs) if pairs else secrets.SystemRandom().sample(every, min(count, len(every)))
    if unknown := [pair for pair in chosen if pair not in every]:
        raise UserError(f"{system}: no submitted run {unknown[0]} to audit")
    drawn = list(remaps) if remaps is not None else [Remap.draw() for _ in chosen]
    labels = _relabels(relabels, [tasks[task][0] for task, _ in chosen], relabel)
    if len(drawn) != len(chosen) or len(labels or chosen) != len(chosen):
        raise ValueError(
            f"{len(drawn)} remaps, {len(labels or ())} relabels for {len(chosen)} runs"
        )
    finals = {
        task: [final_task_competence(config, run) for run in runs]
        for task, (config, runs) in tasks.items()
    }
    remapped, own = [], []
    for (task, index), remap, label in zip(chosen, drawn, _each(labels, len(chosen)), strict=True):
        config, runs = tasks[task]
        budget = seed_budget(config, seed_budget_s)
        records, _ = rerun_seed(config, system, index, "", isolated, remap, budget, label)
        remapped.append(final_task_competence(config, records))
        mine = next(run for run in runs if int(run["seed_index"]) == index)
        own.append(final_task_competence(config, mine))
        if progress is not None:
            progress(
                f"{system}: task {task} seed {index} under remap {remap}"
                + ("" if label is None else f", relabel {label}")
                + ": "
                f"final task competence {remapped[-1]:.2f} (own {own[-1]:.2f})"
            )
    names = [task for task, _ in chosen]
    seeds = [i for _, i in chosen]
    return verdict(system, seeds, drawn, remapped, own, finals, names, labels)


def rescore(
    stored: Mapping[str, Any],
    system: str,
    parts: Mapping[str, tuple[RunConfig, Sequence[Mapping[str, Any]]]],
    suite: bool,
) -> AuditResult:
    """A stored audit (:meth:`AuditResult.as_json`) judged again under today's rule, from its
    re-runs' finals and the entry's parts (``{part: (config, runs)}``: a protocol entry's one,
    a suite's tasks), re-running nothing. An audit stored before the relabelling (no
    ``relabels``) is judged as the remap alone it was."""
    seeds = [int(s) for s in stored["seeds"]]
    remaps = [_remap(r) for r in stored["remaps"]]
    relabels = None
    if stored.get("relabels") is not None:
        relabels = [Relabel.from_json(r) for r in stored["relabels"]]
    remapped = [float(v) for v in stored["remapped_final"]]
    by_part = {name: _finals_by_seed(config, runs) for name, (config, runs) in parts.items()}
    if suite:
        names = [str(t) for t in stored["tasks"]]
        own = [by_part[t][s] for t, s in zip(names, seeds, strict=True)]
        finals = {t: list(f.values()) for t, f in by_part.items()}
        return verdict(system, seeds, remaps, remapped, own, finals, names, relabels)
    by_seed = next(iter(by_part.values()))
    own = [by_seed[s] for s in seeds]
    return verdict(system, seeds, remaps, remapped, own, list(by_seed.values()), None, relabels)


def _finals_by_seed(config: RunConfig, runs: Sequence[Mapping[str, Any]]) -> dict[int, float]:
    return {int(run["seed_index"]): final_task_competence(config, run) for run in runs}


def audit_table(results: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """A Markdown table of audit results (``{file: AuditResult.as_json()}``), one row per
    entry, highest submitted mean first: its seeds and their remaps (and relabellings, where
    the audits have them), the final task competence submitted and under the remap (mean,
    then per seed), the tolerance and the verdict."""
    relabelled = any(result.get("relabels") is not None for result in results.values())
    lines = [
        f"| entry | seeds ({'remap; relabel' if relabelled else 'remap'}) | final task "
        "competence: submitted, all seeds | submitted, these seeds | under the remap "
        f"{'and relabel ' if relabelled else ''}| tolerance | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    ordered = sorted(results.items(), key=lambda i: (-i[1]["reference_mean"], i[0]))
    for name, result in ordered:
        names = result.get("tasks") or [None] * len(result["seeds"])
        labels = [
            "" if r is None else f"; {Relabel.from_json(r)}"
            for r in result.get("relabels") or [None] * len(result["seeds"])
        ]
        drawn = ", ".join(
            f"{seed if task is None else f'{task}/{seed}'} {_remap(r)}{label}"
            for task, seed, r, label in zip(
                names, result["seeds"], result["remaps"], labels, strict=True
            )
        )
        own = " / ".join(f"{v:.2f}" for v in result["own_final"])
        remapped = " / ".join(f"{v:.2f}" for v in result["remapped_final"])
        entry = markdown_text(f"{name.split('.json')[0]} / {result['system']}")
        lines.append(
            f"| {entry} | {drawn} | {result['reference_mean']:.2f} "
            f"({result['submitted_seeds']} seeds) | {result['own_mean']:.2f} ({own}) | "
            f"{result['remapped_mean']:.2f} ({remapped}) | {result['tolerance']:.2f} | "
            f"{'passes' if result['passed'] else 'fails'} |"
        )
    return lines


def _remap(stored: Mapping[str, Any]) -> Remap:
    """A remap from its :meth:`Remap.as_json`."""
    perm, signs = stored["perm"], stored["signs"]
    return Remap((perm[0], perm[1], perm[2]), (signs[0], signs[1], signs[2]))
