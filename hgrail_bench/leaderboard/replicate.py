"""Re-running a submission's seeds, and what a re-run must reproduce.

Runs are deterministic, but the last digits of a float computed by NumPy, OpenBLAS or torch
depend on the SIMD kernels the CPU selects at run time. So a re-run must reproduce the
protocol's *outcomes* exactly (every training and evaluation record: goals, targets,
successes, step counts, per-goal outcomes, executed chains, and the ``curriculum_*``
scalars that reports plot: every number a metric is computed from), and the logged float
*diagnostics* (the other ``evals[].scalars``: losses, values, motivations) within
:data:`DIAGNOSTIC_RTOL`. ``docs/trust.md`` states the rule.
"""

from __future__ import annotations

import json
import math
import secrets
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from ..envs.relabel import Relabel
from ..envs.remap import Remap
from ..harness.config import RunConfig, parse_config, resolve_graph
from ..harness.storage import raw_bytes as raw_bytes
from .budget import SeedBudget, wall_clock

#: relative tolerance on a logged float diagnostic between a record and its re-run
DIAGNOSTIC_RTOL = 1e-6
#: absolute tolerance under it, for diagnostics that are (nearly) zero
DIAGNOSTIC_ATOL = 1e-12


def draw_seeds(runs: Sequence[Any], count: int, done: Collection[int] = ()) -> list[int]:
    """``count`` seed indices drawn without replacement from the verifier's own randomness
    (the operating system's), never from anything a submitter controls; seeds in ``done``
    (re-run before) only once the others are drawn, so that re-runs add coverage.

    :param runs: the submission's per-seed records.
    :param count: how many (all of them when it is at least their number).
    :param done: seeds already re-run.
    """
    indices = sorted(int(run["seed_index"]) for run in runs)
    fresh = [i for i in indices if i not in done]
    again = [i for i in indices if i in done]
    draw = secrets.SystemRandom().sample
    first = draw(fresh, min(count, len(fresh)))
    return sorted(first + draw(again, min(count - len(first), len(again))))


def like(new: Any, old: Any) -> Any:
    """``new`` without the mapping keys ``old`` lacks, at every depth: how a legacy record
    (written before a field was added) is compared with a re-run, key for key on what it
    has. A key ``old`` has and ``new`` lacks stays a difference."""
    if isinstance(new, Mapping) and isinstance(old, Mapping):
        return {key: like(value, old[key]) for key, value in new.items() if key in old}
    if isinstance(new, list) and isinstance(old, list) and len(new) == len(old):
        return [like(a, b) for a, b in zip(new, old, strict=True)]
    return new


def is_diagnostic(path: Sequence[str | int]) -> bool:
    """Whether the record field at ``path`` is a float diagnostic (compared within the
    tolerance): a scalar logged at an evaluation, other than the ``curriculum_*`` readouts."""
    return (
        len(path) == 4
        and path[0] == "evals"
        and path[2] == "scalars"
        and not str(path[3]).startswith("curriculum_")
    )


#: where a divergence of a re-run's robot evaluation (not of the records) is reported
TRANSFER_PREFIX = "transfer."


@dataclass(frozen=True)
class Divergence:
    """Where a re-run first departs from the submitted records.

    :param where: the dotted path of the field (``evals.3.task.2``).
    :param kind: ``outcome`` (must be identical) or ``diagnostic`` (beyond the tolerance).
    :param rerun: the re-run's value there (``None`` when absent).
    :param submitted: the submitted value there.
    """

    where: str
    kind: str
    rerun: Any
    submitted: Any

    def describe(self) -> str:
        if self.kind == "diagnostic":
            return (
                f"diagnostic {self.where} is {self.rerun!r} on re-run, {self.submitted!r} "
                f"submitted (beyond the relative tolerance {DIAGNOSTIC_RTOL:g})"
            )
        rerun, submitted = _short(self.rerun), _short(self.submitted)
        return f"outcome {self.where} is {rerun} on re-run, {submitted} submitted"


def _short(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 60 else text[:57] + "..."


@dataclass
class Comparison:
    """A re-run against its submitted records: the first outcome that differs, the first
    diagnostic beyond the tolerance, and how many diagnostics differ within it."""

    outcome: Divergence | None = None
    diagnostic: Divergence | None = None
    within_tolerance: int = 0
    largest_relative: float = 0.0

    @property
    def divergence(self) -> Divergence | None:
        """What makes the re-run fail (an outcome first), or ``None`` when it replicates."""
        return self.outcome or self.diagnostic


def _same(a: Any, b: Any) -> bool:
    """Equal and of the same JSON type (``1`` is not ``1.0`` nor ``true``)."""
    return type(a) is type(b) and a == b


def _close(a: Any, b: Any) -> tuple[bool, float]:
    numbers = all(isinstance(v, int | float) and not isinstance(v, bool) for v in (a, b))
    if not numbers or not (math.isfinite(a) and math.isfinite(b)):
        return a == b, 0.0
    gap = abs(a - b)
    relative = gap / max(abs(a), abs(b)) if gap else 0.0
    return gap <= DIAGNOSTIC_ATOL or relative <= DIAGNOSTIC_RTOL, relative


def compare_records(rerun: Any, submitted: Any) -> Comparison:
    """Compare a re-run seed's records with the submitted ones under the replication rule
    (outcomes identical, diagnostics within :data:`DIAGNOSTIC_RTOL`)."""
    found = Comparison()
    _walk(rerun, submitted, (), found)
    return found


def _walk(a: Any, b: Any, path: tuple[str | int, ...], found: Comparison) -> None:
    if found.outcome is not None:
        return
    where = ".".join(str(p) for p in path) or "(top)"
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b), key=str):
            if key not in a or key not in b:
                if found.outcome is None:
                    found.outcome = Divergence(
                        f"{where}.{key}" if path else str(key), "outcome", a.get(key), b.get(key)
                    )
                return
            _walk(a[key], b[key], (*path, key), found)
        return
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _walk(x, y, (*path, i), found)
        return
    if is_diagnostic(path):
        _diagnostic(a, b, where, found)
    elif not _same(a, b):
        found.outcome = Divergence(where, "outcome", a, b)


def _diagnostic(a: Any, b: Any, where: str, found: Comparison) -> None:
    if _same(a, b):
        return
    close, relative = _close(a, b)
    if close:
        found.within_tolerance += 1
        found.largest_relative = max(found.largest_relative, relative)
    elif found.diagnostic is None:
        found.diagnostic = Divergence(where, "diagnostic", a, b)


def relabelled_config(config: RunConfig, relabel: Relabel) -> RunConfig:
    """``config`` with every graph of its schedule (changes included) and its decoys
    relabelled (:class:`~hgrail_bench.envs.relabel.Relabel`), as explicit mappings; the world
    itself (buttons, layout, moves, perception), the protocol and the systems as they are.
    Validated as a run directory's config is (its systems resolved already)."""
    names = tuple(config.world.buttons)
    data = config.resolved()
    world = data["world"]
    for entry in world["schedule"]:
        if entry.get("graph") is not None:
            entry["graph"] = relabel.mapping(names, resolve_graph(entry["graph"]))
    if world.get("decoys"):
        world["decoys"] = relabel.buttons(names, world["decoys"])
    return parse_config(data, resolve_systems=False)


def rerun_seed(
    config: RunConfig,
    system: str,
    seed_index: int,
    config_hash: str,
    isolated: bool = False,
    action_remap: Remap | None = None,
    budget: SeedBudget | None = None,
    graph_relabel: Relabel | None = None,
) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """One seed run from scratch in this process, as a worker runs it, with the config hash
    the runner adds: the submission's, which is the hash of its config as recorded (a
    config recorded before a parameter existed resolves here with that parameter's default,
    so it hashes differently although it runs the same).

    :param isolated: run the agent in its own process (:mod:`hgrail_bench.harness.isolation`), for
        systems that are not built in.
    :param action_remap: the motor-remap audit's hidden remap (``leaderboard/audit.py``): the
        same run with the world's action axes remapped; ``None`` for a replication.
    :param graph_relabel: the audit's hidden relabelling of the graphs: the same run in the
        same world with every graph of the schedule relabelled (:func:`relabelled_config`);
        ``None`` for a replication.
    :param budget: the wall seconds the seed may take in this process (``budget.py``; an
        isolated agent's limits are its sandbox's); ``None``: none.
    :return: the records, and the final agent's state (what a transfer evaluation needs).
    :raises OverBudget: when the seed passes ``budget``.
    """
    from ..harness.protocol import UnitRun, UnitStopped, single_threaded_torch

    if graph_relabel is not None:
        config = relabelled_config(config, graph_relabel)
    if not isolated:  # an outside class is the sandbox's: never resolved in this process
        single_threaded_torch(config, system)  # as run_unit: one torch thread for torch
    unit_run = UnitRun(config, system, seed_index, isolated=isolated, action_remap=action_remap)
    if budget is None or isolated:
        records = unit_run.run()
    else:
        with wall_clock(budget, lambda: unit_run.at) as spent:
            try:
                records = unit_run.run(should_stop=spent)
            except UnitStopped as stopped:
                epochs = f"{stopped.epochs_done} of {config.protocol.epochs}"
                raise budget.exceeded(f"the end of training epoch {epochs}") from None
    records["config_hash"] = config_hash
    return records, unit_run.final_state


#: a seed re-run ahead of its comparison: its records and final state, or what ended it
Rerun = tuple[dict[str, Any], dict[str, Any] | None] | BaseException


def rerun_seeds(
    config: RunConfig, system: str, seed_indices: Sequence[int], config_hash: str, isolated: bool
) -> dict[int, Rerun]:
    """Several seeds of an outside system re-run together, in one sandbox whose calls are
    batched (:mod:`hgrail_bench.harness.isolated_batch`): per seed, what :func:`rerun_seed`
    returns, or the exception that ended that seed (the others went on). Each seed's records
    are the ones it has alone, and one of them, drawn by the verifier, is left out of the
    batch to be re-run alone: an agent that carries state from one seed to another (a module
    global of the one process) makes records that only a batch of the same make-up
    replicates, and the seed alone then differs. Nothing (``{}``: re-run each seed on its
    own) for a built-in or for two seeds or fewer.
    """
    if not isolated or len(seed_indices) < 3:
        return {}
    from ..harness.isolated_batch import run_seeds

    alone = secrets.choice(list(seed_indices))
    batch = [index for index in seed_indices if index != alone]
    try:
        ran = run_seeds(config, system, batch)
    except Exception as error:  # the batch did not start: every seed's failure (the first told)
        return dict.fromkeys(batch, error)
    for result in ran.values():
        if not isinstance(result, BaseException):
            result[0]["config_hash"] = config_hash
    return dict(ran)


def transfer_divergence(
    rerun: Mapping[str, Any], submitted: Mapping[str, Any]
) -> Divergence | None:
    """Where a re-run's robot evaluation (:mod:`hgrail_bench.leaderboard.transfer`) departs from the
    submitted one: its outcomes must be identical."""
    for key in ("epoch", "task", "skill"):
        if rerun[key] != submitted[key]:
            return Divergence(f"{TRANSFER_PREFIX}{key}", "outcome", rerun[key], submitted[key])
    return None


def replication_problem(
    config: RunConfig,
    config_hash: str,
    system: str,
    submitted: Mapping[str, Any],
    legacy: bool,
    isolated: bool = False,
    transfer: Mapping[str, Any] | None = None,
    rerun: Rerun | None = None,
    budget: SeedBudget | None = None,
) -> tuple[Divergence | None, Comparison]:
    """Re-run one submitted seed and compare it under the replication rule.

    :param config: the submission's config (as recorded, defaults filled in).
    :param config_hash: the submission's config hash.
    :param system: the submitted system.
    :param submitted: that seed's submitted records.
    :param legacy: compare only the fields the submitted records have (see :func:`like`).
    :param isolated: run the agent in its own process.
    :param transfer: that seed's submitted robot evaluation (a transfer block's entry), to
        redo with the re-run's final agent; ``None``: none submitted.
    :param rerun: the seed already re-run (:func:`rerun_seeds`), else ``None``: re-run it here.
    :param budget: the wall seconds a seed re-run here may take (:func:`rerun_seed`).
    :return: the divergence that fails it (``None`` when it replicates) and the comparison.
    :raises BaseException: what ended the re-run (``rerun``'s, when it is an exception).
    """
    seed_index = int(submitted["seed_index"])
    if isinstance(rerun, BaseException):
        raise rerun
    records, final_state = rerun or rerun_seed(
        config, system, seed_index, config_hash, isolated, budget=budget
    )
    if legacy:
        records = like(records, submitted)
    comparison = compare_records(json.loads(raw_bytes(records)), submitted)
    if comparison.divergence is not None or transfer is None or final_state is None:
        return comparison.divergence, comparison
    from .transfer import reevaluate  # the robot: only a re-run of a transfer score needs it

    again = reevaluate(config, system, seed_index, final_state, isolated)
    return transfer_divergence(again, transfer), comparison
