"""What a leaderboard entry is: the official protocols and suites, the submission format
and the checks a submission passes before it is scored (every number is recomputed from the
raw records), and the code an entry records.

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
from ..analysis.report import (
    first_difference,
    protocol_part,
)
from ..errors import UserError
from ..harness.config import RunConfig, load_config
from ..harness.shipped import DEFAULT_SUBMISSIONS_DIR, shipped_configs
from ..harness.storage import atomic_write_bytes
from ..harness.suites import Suite, load_suite
from ..harness.systems import _entry_points, installed_version
from .replicate import is_diagnostic

FORMAT = 3
PREVIOUS_FORMATS = (2,)  # before submissions carried the CPU


TASK_KEYS = frozenset({"config", "config_hash", "versions", "git_commit", "runs", "code"})
#: the keys of one seed's records, of its training log and of one evaluation (as the
#: protocol writes them: hgrail_bench/harness/protocol.py); the evaluation's last two are optional
#: (records made before executed chains were kept)
RUN_KEYS = frozenset(
    {"system", "type", "seed_index", "buttons", "epochs_done", "train", "evals", "config_hash"}
)
TRAIN_KEYS = frozenset({"goal", "target", "success", "steps"})
EVAL_KEYS = frozenset({"epoch", "task", "skill", "task_competence", "skill_competence", "scalars"})
EVAL_OPTIONAL_KEYS = frozenset({"task_subgoals", "task_lit_order"})
OFFICIAL = {
    "exp1": "exp1.yaml",  # the paper's experiment 1: stationary graph
    "exp2": "exp2.yaml",  # experiment 2: the graph changes half-way
    "exp1_robot": "exp1_robot.yaml",  # experiment 1 trained on the robot (robosuite's Baxter)
}
# Suites reported on the leaderboard, each scored across its tasks (hgrail_bench.leaderboard.
# suites). Not random-dev: the development split is for tuning, and a leaderboard on it would
# turn it into a test set.
OFFICIAL_SUITES = {
    "random-test": "suites/random-test.yaml",  # held-out random graphs, depths 1 to 5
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


def mismatch(config: RunConfig, reference: RunConfig, name: str) -> str | None:
    """Why ``config`` does not run the official ``reference`` (named ``name``): the first field
    of the backend, world or protocol that differs, or too few seeds; ``None`` if it does."""
    where = first_difference(protocol_part(reference, False), protocol_part(config, False))
    if where is not None:
        return f"differs from {name} at {where}"
    if config.seeds < reference.seeds:
        return f"{name} needs at least {reference.seeds} seeds, not {config.seeds}"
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
        manifest = json.loads((run_dir / "manifest.json").read_text())
        return manifest["systems"][system]["code"]
    except (OSError, ValueError, KeyError, TypeError):
        return config.system_code(system)


def system_source(system_type: str) -> dict[str, Any]:
    """Where ``system_type`` comes from *here*, found without importing anything it names:
    ``{"origin", "distribution", "version", "rerunnable"}``. Only a built-in or an installed
    entry point can be re-run by a verifier; an import path names code that a verifier does
    not run (package it with an entry point, ``docs/byo_agent.md``)."""
    if ":" not in system_type and system_type in registry.TARGETS:
        version = installed_version("hgrail-bench")
        return {
            "origin": "built-in",
            "distribution": "hgrail-bench",
            "version": version,
            "rerunnable": True,
        }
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
        return "built-in"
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


def _is_int(value: Any, low: int, high: int) -> bool:
    """An int (never a bool) in ``low..high``."""
    return isinstance(value, int) and not isinstance(value, bool) and low <= value <= high


def _is_outcome_list(value: Any, size: int) -> bool:
    """``size`` outcomes, each the number 0 or 1 (int or float as the runner writes them;
    never a bool, which the runner does not write)."""
    return (
        isinstance(value, list)
        and len(value) == size
        and all(
            not isinstance(v, bool) and isinstance(v, int | float) and v in (0, 1) for v in value
        )
    )


def _unknown(keys: Any, allowed: frozenset[str]) -> str | None:
    """The first key of ``keys`` that is not in ``allowed``, or ``None``."""
    extra = sorted(str(k) for k in keys if k not in allowed)
    return extra[0] if extra else None


def _check_train(train: Any, epochs: int, trials: int, steps: int, goals: int) -> str | None:
    if not isinstance(train, dict):
        return "train is not a mapping"
    if (key := _unknown(train, TRAIN_KEYS)) is not None:
        return f"train has an unknown key {key!r}"
    for key in ("goal", "target", "success", "steps"):
        rows = train.get(key)
        if not isinstance(rows, list) or len(rows) != epochs:
            return f"train.{key} does not have {epochs} epochs"
        if any(not isinstance(row, list) or len(row) != trials for row in rows):
            return f"train.{key} does not have {trials} trials in every epoch"
    for key in ("goal", "target"):
        if any(not _is_int(g, 0, goals - 1) for row in train[key] for g in row):
            return f"train.{key} holds values other than goal indices 0..{goals - 1}"
    if any(not _is_int(v, 0, 1) for row in train["success"] for v in row):
        return "train.success holds values other than the integers 0/1"
    if any(not _is_int(t, 1, steps) for row in train["steps"] for t in row):
        return f"train.steps holds values other than integers 1..{steps}"
    return None


def _check_chains(e: Mapping[str, Any], goals: int, trials: int) -> str | None:
    """The executed chains of an evaluation (records made before they were kept have none)."""
    for key, most, distinct in (("task_subgoals", trials, False), ("task_lit_order", goals, True)):
        if key not in e:
            continue
        rows = e[key]
        if not isinstance(rows, list) or len(rows) != goals:
            return f"{key} does not have one list per goal"
        for row in rows:
            # every goal's trials execute at least one goal; a button lights at most once
            if not isinstance(row, list) or len(row) > most or (not distinct and not row):
                return f"{key} holds a list of the wrong length"
            if any(not _is_int(g, 0, goals - 1) for g in row):
                return f"{key} holds values other than goal indices 0..{goals - 1}"
            if distinct and len(set(row)) != len(row):
                return f"{key} lists a button twice"
    return None


def _check_evals(evals: Any, expected: list[int], goals: int, trials: int) -> str | None:
    if not isinstance(evals, list) or any(not isinstance(e, dict) for e in evals):
        return "evals is not a list of mappings"
    if [e.get("epoch") for e in evals] != expected:
        return (
            f"evaluation epochs are not the protocol's ({len(expected)} from 0 to {expected[-1]})"
        )
    for e in evals:
        if (key := _unknown(e, EVAL_KEYS | EVAL_OPTIONAL_KEYS)) is not None:
            return f"evals at epoch {e['epoch']}: unknown key {key!r}"
        for key in ("task", "skill"):
            if not _is_outcome_list(e.get(key), goals):
                return f"evals at epoch {e['epoch']}: {key} is not {goals} outcomes of 0/1"
            # the per-goal outcomes decide the metrics; their mean must say the same
            if e.get(f"{key}_competence") != float(sum(e[key]) / goals):
                return f"evals at epoch {e['epoch']}: {key}_competence is not the mean of {key}"
        scalars = e.get("scalars", {})
        if not isinstance(scalars, dict) or any(
            isinstance(v, bool) or not isinstance(v, int | float) for v in scalars.values()
        ):
            return f"evals at epoch {e['epoch']}: scalars are not numbers"
        bad = sorted(k for k, v in scalars.items() if not math.isfinite(v))
        if bad:
            return f"evals at epoch {e['epoch']}: scalar {bad[0]} is not finite ({scalars[bad[0]]})"
        why = _check_chains(e, goals, trials)
        if why is not None:
            return f"evals at epoch {e['epoch']}: {why}"
    return None


def _check_run(run: Any, system: str, config: RunConfig, config_hash: str) -> str | None:
    """Why one seed's records do not have the protocol's shape, or ``None``."""
    if not isinstance(run, dict):
        return "is not a mapping"
    if (key := _unknown(run, RUN_KEYS)) is not None:
        return f"has an unknown key {key!r}"
    protocol = config.protocol
    if run.get("system") != system:
        return f"is of system {run.get('system')!r}, not {system!r}"
    if run.get("type") != config.system_type(system):
        return f"is of type {run.get('type')!r}, but the config runs {config.system_type(system)!r}"
    if run.get("config_hash") != config_hash:
        return (
            f"was run under config {run.get('config_hash')!r}, not the submission's {config_hash}"
        )
    if run.get("buttons") != list(config.world.buttons):
        return "buttons differ from the config's"
    if run.get("epochs_done") != protocol.epochs:
        return f"is unfinished ({run.get('epochs_done')} of {protocol.epochs} epochs)"
    goals = len(config.world.buttons)
    why = _check_train(
        run.get("train"), protocol.epochs, protocol.trials_per_epoch, protocol.trial_steps, goals
    )
    return why or _check_evals(
        run.get("evals"), _expected_eval_epochs(config), goals, protocol.trials_per_epoch
    )


def check_fields(path: Path, data: Mapping[str, Any], legacy: bool, where: str = "") -> None:
    """The fields of one config's results: ``config``, ``config_hash``, ``runs`` and (unless
    ``legacy``) ``versions`` and ``git_commit``, of the right types."""
    if where and (key := _unknown(data, TASK_KEYS)) is not None:
        raise SubmissionError(path, f"{where}unknown key {key!r}")
    for key, kind in (("config", dict), ("config_hash", str)):
        if not isinstance(data.get(key), kind):
            raise SubmissionError(path, f"{where}{key!r} is missing or not a {kind.__name__}")
    if not legacy:
        versions = data.get("versions")
        if not isinstance(versions, dict) or not all(isinstance(v, str) for v in versions.values()):
            raise SubmissionError(path, f"{where}'versions' is missing or not a mapping of strings")
        if not isinstance(data.get("git_commit"), str | None):
            raise SubmissionError(path, f"{where}'git_commit' is not a string or null")
    if not isinstance(data.get("runs"), list) or not data["runs"]:
        raise SubmissionError(path, f"{where}'runs' is missing or empty")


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


def _check_distinct(path: Path, runs: Sequence[dict[str, Any]], where: str = "") -> None:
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


def checked_config(path: Path, data: Mapping[str, Any], where: str = "") -> RunConfig:
    """The submitted ``config`` of ``data``, validated, resolved and hashing to its
    ``config_hash``; ``where`` prefixes the reasons (``"task t: "`` in a suite)."""
    try:
        config = RunConfig.model_validate(data["config"])
    except ValidationError as error:
        first = error.errors()[0]
        field = ".".join(str(p) for p in first["loc"])
        raise SubmissionError(path, f"{where}config.{field}: {first['msg']}") from None
    # Only the resolved form (every default written out) pins down what was run.
    if config.resolved() != data["config"]:
        raise SubmissionError(path, f"{where}config is not a resolved config (defaults missing)")
    if config.config_hash() != data["config_hash"]:
        raise SubmissionError(
            path,
            f"{where}config_hash {data['config_hash']} does not match the config "
            f"(which hashes to {config.config_hash()})",
        )
    return config


def check_records(
    path: Path,
    config: RunConfig,
    reference: RunConfig,
    label: str,
    system: str,
    runs: Sequence[Any],
    config_hash: str,
    where: str = "",
) -> None:
    """The checks of :func:`verify` of one config and its seeds against the official
    ``reference`` (called ``label`` in the reasons; ``where`` prefixes them).

    :raises SubmissionError: at the first check that fails.
    """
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
    indices = [run.get("seed_index") if isinstance(run, dict) else None for run in runs]
    if {i for i in indices if _is_int(i, 0, len(runs))} != set(range(len(runs))):
        raise SubmissionError(path, f"{where}seed indices are not 0..{len(runs) - 1}, each once")
    for run, index in zip(runs, indices, strict=True):
        why = _check_run(run, system, config, config_hash)
        if why is not None:
            raise SubmissionError(path, f"{where}seed {index} {why}")
    _check_distinct(path, runs, where)


def is_privileged(system_type: str) -> bool:
    """Whether a built-in system declares privileged reads. Anything else is not imported to
    find out: its re-run records what it declares (``ledger.jsonl``), and until then it
    counts as an unverified learner."""
    if ":" in system_type or system_type not in registry.TARGETS:
        return False
    return bool(registry.load(system_type).privileged)
