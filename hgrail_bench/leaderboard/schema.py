"""What a leaderboard entry is: the official protocols and suites, the submission format
and the checks a submission passes before it is scored (every number is recomputed from the
raw records), and the code an entry records.

A submission's shape (keys, JSON types, the ranges a record alone fixes) is its model in
:mod:`hgrail_bench.records` (:func:`checked_submission`); what only the official protocol
decides (epochs, trials, goals, the step budget, competences that are the outcomes' means,
distinct seeds) is checked here, on the models' attributes.

``leaderboard.py`` submits, verifies and builds with these; the suites' section
(``leaderboard_suites.py``) and the page (``leaderboard_page.py``) read them too.
"""

from __future__ import annotations

import gzip
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from ..agents import registry
from ..errors import UserError
from ..harness import untrusted
from ..harness.config import RunConfig, first_difference, load_config, protocol_part
from ..harness.shipped import DEFAULT_SUBMISSIONS_DIR, shipped_configs
from ..harness.storage import atomic_write_bytes
from ..harness.suites import Suite, load_suite
from ..harness.systems import _entry_points, installed_version
from ..records import LEGACY_FORMATS as LEGACY_FORMATS
from ..records import PREVIOUS_FORMATS as PREVIOUS_FORMATS
from ..records import (
    SUBMISSION_FORMAT,
    EvalRecord,
    Problem,
    ProtocolSubmission,
    RunRecord,
    SuiteSubmission,
    TaskResults,
    first_problem,
    short_repr,
    submission_model,
)
from .replicate import is_diagnostic

#: the format written today; the shapes of every format are the models of
#: :mod:`hgrail_bench.records.submission`
FORMAT = SUBMISSION_FORMAT
OFFICIAL = {
    "exp1": "exp1.yaml",  # the paper's experiment 1: stationary graph
    "exp2": "exp2.yaml",  # experiment 2: the graph changes half-way
    "exp1_robot": "exp1_robot.yaml",  # experiment 1 trained on the robot (robosuite's Baxter)
}
# Suites reported on the leaderboard, each scored across its tasks (hgrail_bench.leaderboard.
# suites). Not random-dev or hard-dev: a development split is for tuning, and a leaderboard on
# it would turn it into a test set.
OFFICIAL_SUITES = {
    "random-test": "suites/random-test.yaml",  # held-out random graphs, depths 1 to 5
    "hard-test": "suites/hard-test.yaml",  # generated worlds of 8-12 buttons, depth 2-8
    "scale": "suites/scale.yaml",  # one graph family at 6, 8, 10 and 12 buttons
}
DEFAULT_OFFICIAL_DIR = shipped_configs()  # a checkout's configs/, or a wheel's package data


class SubmissionError(UserError):
    """A submission that cannot be scored: one line naming the file and the reason."""

    def __init__(self, path: Path | str, reason: str) -> None:
        super().__init__(f"{path}: {reason}")


def official_configs(official_dir: Path | None = None) -> dict[str, RunConfig]:
    """The official protocols whose config file exists, by name (``exp1``, ``exp2``)."""
    folder = DEFAULT_OFFICIAL_DIR if official_dir is None else official_dir
    return {
        name: load_config(folder / filename)
        for name, filename in OFFICIAL.items()
        if (folder / filename).is_file()
    }


def official_suites(official_dir: Path | None = None) -> dict[str, Suite]:
    """The official suites whose file exists, by name (``random-test``), every task loaded."""
    folder = DEFAULT_OFFICIAL_DIR if official_dir is None else official_dir
    return {
        name: load_suite(str(folder / filename))
        for name, filename in OFFICIAL_SUITES.items()
        if (folder / filename).is_file()
    }


#: an entry may run more seeds than its protocol's (more power), up to this factor: every seed
#: of a new entry is re-run by the maintainers, so its size is their cost
MAX_SEEDS_FACTOR = 5


def mismatch(config: RunConfig, reference: RunConfig, name: str) -> str | None:
    """Why ``config`` does not run the official ``reference`` (named ``name``): the first field
    of the backend, world or protocol that differs, or too few seeds; ``None`` if it does."""
    where = first_difference(protocol_part(reference, False), protocol_part(config, False))
    if where is not None:
        return f"differs from {name} at {where}"
    if config.seeds < reference.seeds:
        return f"{name} needs at least {reference.seeds} seeds, not {config.seeds}"
    if config.seeds > MAX_SEEDS_FACTOR * reference.seeds:
        most = MAX_SEEDS_FACTOR * reference.seeds
        return (
            f"{name} takes at most {most} seeds ({MAX_SEEDS_FACTOR}x its {reference.seeds}), not "
            f"{config.seeds}: every seed of a new entry is re-run"
        )
    return None


def write_submission(submission: Mapping[str, Any], out: Path | None, stem: str) -> Path:
    """Write a submission to ``out`` (a file, or a folder to write ``<stem>.json.gz`` in;
    ``None``: the repository's ``leaderboard/submissions/``); the path written."""
    out = DEFAULT_SUBMISSIONS_DIR if out is None else out
    path = out / f"{stem}.json.gz" if out.is_dir() else out
    text = json.dumps(submission, separators=(",", ":")) + "\n"
    # gzip (mtime 0, so the same results give the same bytes) keeps committed entries small
    data = gzip.compress(text.encode(), mtime=0) if path.suffix == ".gz" else text.encode()
    atomic_write_bytes(path, data)
    return path


def run_code(run_dir: Path, config: RunConfig, system: str) -> dict[str, Any] | None:
    """The code identity recorded when the run started (``manifest.json``), else today's."""
    try:
        manifest = untrusted.load_json_file(run_dir / "manifest.json")  # bounded
        return manifest["systems"][system]["code"]
    except (untrusted.UntrustedFileError, KeyError, TypeError):
        return config.system_code(system)


def system_source(system_type: str) -> dict[str, Any]:
    """Where ``system_type`` comes from *here*, found without importing anything it names:
    ``{"origin", "distribution", "version", "rerunnable"}``. Only a built-in or an installed
    entry point can be re-run by a verifier; an import path names code that a verifier does
    not run (package it with an entry point, ``docs/byo_agent.md``)."""
    if ":" not in system_type and system_type in registry.TARGETS:
        version = installed_version("hgrail-bench")
        source = {
            "origin": "built-in",
            "distribution": "hgrail-bench",
            "version": version,
            "rerunnable": True,
        }
        if (extra := registry.missing_extra(system_type)) is not None:
            # listed from its records all the same; a re-run says which extra to install
            source["missing_extra"] = extra
        return source
    if ":" not in system_type and (ep := _entry_points().get(system_type)) is not None:
        dist = ep.dist
        return {
            "origin": "entry point",
            "distribution": dist.name if dist else None,
            "version": dist.version if dist else None,
            "rerunnable": True,
        }
    origin = "import path" if ":" in system_type else "not installed here"
    return {"origin": origin, "distribution": None, "version": None, "rerunnable": False}


def code_label(source: Mapping[str, Any]) -> str:
    """How the table shows an entry's code: what the verifier resolved (:func:`system_source`,
    or the ledger's record of what it re-ran), never what the submission says."""
    if source["origin"] == "built-in":
        extra = source.get("missing_extra")
        return f"built-in (needs the {extra} extra, not installed here)" if extra else "built-in"
    if source["origin"] == "entry point":
        return f"{source.get('distribution')} {source.get('version')}"
    if source["origin"] == "import path":
        return "import path (not re-runnable here)"
    return "not installed here"


# -- verification -----------------------------------------------------------------------------


def _expected_eval_epochs(config: RunConfig) -> list[int]:
    """The evaluation epochs of the protocol: 0, every eval_every epochs, and the end."""
    epochs, every = config.protocol.epochs, config.protocol.eval_every
    return [0] + [e for e in range(1, epochs + 1) if e % every == 0 or e == epochs]


def _limits(config: Any) -> dict[str, object]:
    """What a refusal's text names of a submitted (not yet validated) config: the number of
    goals and the steps of a trial, where the config has them."""
    limits: dict[str, object] = {}
    try:
        goals = len(config["world"]["buttons"])
        limits.update(goals=goals, last_goal=goals - 1)
    except (KeyError, TypeError):
        pass
    try:
        limits["trial_steps"] = config["protocol"]["trial_steps"]
    except (KeyError, TypeError):
        pass
    return limits


def _entry(node: Any, key: int | str) -> Any:
    """``node[key]`` of raw JSON, or ``None`` where there is none."""
    try:
        return node[key]
    except (KeyError, IndexError, TypeError):
        return None


def problem_reason(problem: Problem, data: Mapping[str, Any]) -> str:
    """One line for what is wrong with the submission ``data``: where (the task, the seed by
    its index, the evaluation by its epoch), the field and what it holds, and the full path
    (``runs.3.train.success.2.1``)."""
    loc, field = list(problem.loc), list(problem.field)
    where, node = "", _entry(data, "tasks") if loc[:1] == ["tasks"] else None
    if node is not None and len(loc) >= 2:
        where, node = f"task {loc[1]}: ", _entry(node, loc[1])
        loc, field = loc[2:], field[1:]
    else:
        node = data
    if loc[:1] == ["runs"] and len(loc) >= 2 and isinstance(loc[1], int):
        run = _entry(_entry(node, "runs"), loc[1])
        index = _entry(run, "seed_index")
        where += f"seed {index if type(index) is int else '#' + str(loc[1])} "
        loc, field = loc[2:], field[1:]
        if loc[:1] == ["evals"] and len(loc) >= 2 and isinstance(loc[1], int):
            epoch = _entry(_entry(_entry(run, "evals"), loc[1]), "epoch")
            where += f"evals at epoch {epoch}: "
            loc, field = loc[2:], field[1:]
    dotted = ".".join(str(part) for part in loc)
    if problem.kind == "unknown":
        parent, key = ".".join(str(part) for part in loc[:-1]), loc[-1]
        if not where and not parent:
            return f"unknown key {key!r} (a submission holds only {', '.join(problem.known)})"
        if not parent and where.endswith(": "):
            return f"{where}unknown key {key!r}"
        return f"{where}{parent + ' ' if parent else ''}has an unknown key {key!r}"
    if problem.kind == "missing":
        return f"{where}{dotted!r} is missing"
    if problem.rule:  # a model's own rule says what is wrong, naming the fields
        return f"{where}{problem.reason}".rstrip(": ")
    named = ".".join(field) if loc else ""  # nothing below the seed: the seed itself
    return (
        f"{where}{named + ' ' if named else ''}{problem.reason} "
        f"({problem.path} is {short_repr(problem.value)})"
    )


def checked_submission(path: Path, data: Mapping[str, Any]) -> ProtocolSubmission | SuiteSubmission:
    """``data`` validated by its model (:mod:`hgrail_bench.records`): the keys of the file, of
    every task, seed, training log and evaluation, and the JSON type and range of every value.

    :raises SubmissionError: one line naming the field path (:func:`problem_reason`).
    """
    model = submission_model(dict(data))
    try:
        return model.model_validate(data)
    except ValidationError as error:
        loc = error.errors()[0]["loc"]
        in_task = loc[:1] == ("tasks",) and len(loc) >= 2
        results = _entry(_entry(data, "tasks"), loc[1]) if in_task else data
        problem = first_problem(error, model, _limits(_entry(results, "config")))
        raise SubmissionError(path, problem_reason(problem, data)) from None


def _out_of_range(rows: Sequence[Sequence[int]], low: int, high: int) -> bool:
    return any(not low <= value <= high for row in rows for value in row)


def _check_train(run: RunRecord, epochs: int, trials: int, steps: int, goals: int) -> str | None:
    """The training log against the protocol (its shape and types are the model's)."""
    train = run.train
    if len(train.goal) != epochs:
        return f"train.goal does not have {epochs} epochs"
    for key in ("goal", "target", "success", "steps"):
        if any(len(row) != trials for row in getattr(train, key)):
            return f"train.{key} does not have {trials} trials in every epoch"
    for key in ("goal", "target"):
        if _out_of_range(getattr(train, key), 0, goals - 1):
            return f"train.{key} holds values other than goal indices 0..{goals - 1}"
    if _out_of_range(train.steps, 1, steps):
        return f"train.steps holds values other than integers 1..{steps}"
    return None


def _check_chains(e: EvalRecord, goals: int, trials: int) -> str | None:
    """The executed chains of an evaluation (records made before they were kept have none)."""
    for key, rows, most in (
        ("task_subgoals", e.task_subgoals, trials),
        ("task_lit_order", e.task_lit_order, goals),
    ):
        if rows is None:
            continue
        if len(rows) != goals:
            return f"{key} does not have one list per goal"
        if any(len(row) > most for row in rows):
            return f"{key} holds a list of the wrong length"
        if _out_of_range(rows, 0, goals - 1):
            return f"{key} holds values other than goal indices 0..{goals - 1}"
    return None


def _check_evals(
    evals: Sequence[EvalRecord], expected: list[int], goals: int, trials: int
) -> str | None:
    if [e.epoch for e in evals] != expected:
        return (
            f"evaluation epochs are not the protocol's ({len(expected)} from 0 to {expected[-1]})"
        )
    for e in evals:
        for key in ("task", "skill"):
            outcomes: list[float] = getattr(e, key)
            if len(outcomes) != goals:
                return f"evals at epoch {e.epoch}: {key} is not {goals} outcomes of 0/1"
            # the per-goal outcomes decide the metrics; their mean must say the same
            if getattr(e, f"{key}_competence") != float(sum(outcomes) / goals):
                return f"evals at epoch {e.epoch}: {key}_competence is not the mean of {key}"
        bad = sorted(k for k, v in e.scalars.items() if not math.isfinite(v))
        if bad:
            return f"evals at epoch {e.epoch}: scalar {bad[0]} is not finite ({e.scalars[bad[0]]})"
        why = _check_chains(e, goals, trials)
        if why is not None:
            return f"evals at epoch {e.epoch}: {why}"
    return None


def _check_run(run: RunRecord, system: str, config: RunConfig, config_hash: str) -> str | None:
    """Why one seed's records (of the model's shape) are not the protocol's, or ``None``."""
    protocol = config.protocol
    if run.system != system:
        return f"is of system {run.system!r}, not {system!r}"
    if run.type != config.system_type(system):
        return f"is of type {run.type!r}, but the config runs {config.system_type(system)!r}"
    if run.config_hash != config_hash:
        return f"was run under config {run.config_hash!r}, not the submission's {config_hash}"
    if run.buttons != list(config.world.buttons):
        return "buttons differ from the config's"
    if run.epochs_done != protocol.epochs:
        return f"is unfinished ({run.epochs_done} of {protocol.epochs} epochs)"
    goals = len(config.world.buttons)
    why = _check_train(run, protocol.epochs, protocol.trials_per_epoch, protocol.trial_steps, goals)
    return why or _check_evals(
        run.evals, _expected_eval_epochs(config), goals, protocol.trials_per_epoch
    )


def outcome_body(run: Mapping[str, Any]) -> str:
    """A seed's records without its index, config hash and float diagnostics: what two runs
    share when one is a copy of the other (a nudged loss does not make a copy new)."""
    evals = [
        {
            **e,
            "scalars": {
                k: v
                for k, v in e.get("scalars", {}).items()
                if not is_diagnostic(("evals", 0, "scalars", k))
            },
        }
        for e in run["evals"]
    ]
    body = {k: v for k, v in run.items() if k not in ("seed_index", "config_hash", "evals")}
    return json.dumps({**body, "evals": evals}, sort_keys=True)


def _check_distinct(path: Path, runs: Sequence[Mapping[str, Any]], where: str = "") -> None:
    """Refuse seeds whose outcomes are the same (one seed copied, diagnostics nudged)."""
    seen: dict[str, int] = {}
    for run in runs:
        body = outcome_body(run)
        if body in seen:
            raise SubmissionError(
                path,
                f"{where}seeds {seen[body]} and {run['seed_index']} have identical outcomes: "
                "a seed copied, or an agent that never draws from self.rng (draw from it, so "
                "that seeds differ)",
            )
        seen[body] = run["seed_index"]


def checked_config(path: Path, results: TaskResults, where: str = "") -> RunConfig:
    """The submitted ``config`` of ``results``, validated, resolved and hashing to its
    ``config_hash``; ``where`` prefixes the reasons (``"task t: "`` in a suite)."""
    try:
        config = RunConfig.model_validate(results.config)
    except ValidationError as error:
        first = error.errors()[0]
        field = ".".join(str(p) for p in first["loc"])
        raise SubmissionError(path, f"{where}config.{field}: {first['msg']}") from None
    # Only the resolved form (every default written out) pins down what was run.
    if config.resolved() != results.config:
        raise SubmissionError(path, f"{where}config is not a resolved config (defaults missing)")
    if config.config_hash() != results.config_hash:
        raise SubmissionError(
            path,
            f"{where}config_hash {results.config_hash} does not match the config "
            f"(which hashes to {config.config_hash()})",
        )
    return config


def check_records(
    path: Path,
    config: RunConfig,
    reference: RunConfig,
    label: str,
    system: str,
    results: TaskResults,
    raw_runs: Sequence[Mapping[str, Any]],
    where: str = "",
) -> None:
    """The checks of :func:`verify` of one config and its seeds (``results``, validated by
    the model, and the same seeds as raw JSON, ``raw_runs``) against the official
    ``reference`` (called ``label`` in the reasons; ``where`` prefixes them).

    :raises SubmissionError: at the first check that fails.
    """
    runs = results.runs
    differs = first_difference(protocol_part(reference, False), protocol_part(config, False))
    if differs is not None:
        raise SubmissionError(path, f"{where}config differs from the official {label} at {differs}")
    if config.seed != reference.seed:
        raise SubmissionError(
            path,
            f"{where}base seed {config.seed}: the official {label} runs base seed {reference.seed}",
        )
    if system not in config.systems:
        raise SubmissionError(path, f"{where}system {system!r} is not in its config")
    if len(runs) < reference.seeds:
        raise SubmissionError(
            path, f"{where}{len(runs)} seeds; the official {label} needs at least {reference.seeds}"
        )
    if len(runs) != config.seeds:
        raise SubmissionError(
            path, f"{where}{len(runs)} seeds, but its config runs {config.seeds}: submit them all"
        )
    if sorted(run.seed_index for run in runs) != list(range(len(runs))):
        raise SubmissionError(path, f"{where}seed indices are not 0..{len(runs) - 1}, each once")
    for run in runs:
        why = _check_run(run, system, config, results.config_hash)
        if why is not None:
            raise SubmissionError(path, f"{where}seed {run.seed_index} {why}")
    _check_distinct(path, raw_runs, where)


def is_privileged(system_type: str) -> bool:
    """Whether a built-in system declares privileged reads. Anything else is not imported to
    find out: its re-run records what it declares (``ledger.jsonl``), and until then it
    counts as an unverified learner."""
    if ":" in system_type or system_type not in registry.TARGETS:
        return False
    # the registry's table: importing the class would need its optional extra installed
    return bool(registry.declaration(system_type).privileged)
