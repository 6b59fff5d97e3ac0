"""Leaderboard submissions: raw per-seed records plus the resolved config, verified and scored
here (every number recomputed from the raw records, never taken from the submission).

A submission is one JSON file::

    {"format": 3, "name": "...", "system": "...", "config": {resolved config},
     "config_hash": "...", "protocol": "exp1" | "exp2", "versions": {package: version},
     "git_commit": "..." | null, "cpu": {"machine", "model", "simd"},
     "runs": [per-seed raw records, ...], "code": {"distribution", "version", "commit"}}

``code`` says what code the submitter says produced the records; the table never shows it
as fact: it shows what the verifier resolved (a built-in, or an installed distribution).
``versions``, ``git_commit`` and ``cpu`` come from the run's ``manifest.json``: what a re-run
needs to reproduce it. Format 2 is the same without ``cpu``; format 1 (without versions and
commit) is accepted as *legacy* and marked so. Unknown keys, in the file or in a record, are
refused.

Reading, checking and tabulating a submission imports nothing that it names: only built-in
systems and installed entry points are resolved, and only when a re-run is asked for.
``submit`` builds one from a run directory, ``verify`` checks and scores one (and re-runs
some of its seeds when asked, writing the verification ledger, :mod:`hgrail_bench.ledger`),
``build`` turns a folder of them into the Markdown tables of ``leaderboard/README.md``,
ranking only entries that the ledger shows re-run.
"""

from __future__ import annotations

import gzip
import json
import math
import re
import sys
import time
import zlib
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pydantic import ValidationError

from .config import RunConfig, load_config, parse_config
from .envs.calibration import backend_calibration, stored_calibration
from .errors import UserError
from .ledger import ledger_path
from .metrics import CURVES, METRIC, METRICS, Metric, eval_curve, summarize
from .report import (
    depth_keys,
    describe_changes,
    first_difference,
    format_agg,
    format_depths,
    load_records,
    load_run_config,
    protocol_part,
)
from .runner import RunDir
from .shipped import DEFAULT_SUBMISSIONS_DIR, shipped_configs
from .storage import atomic_write_bytes, atomic_write_text, load_json, safe_filename
from .tracks import (
    DESCRIPTIONS,
    GIVEN,
    LEARNT,
    PRIVILEGED,
    TRACK_COLUMNS,
    Track,
    by_track,
    entry_fields,
    open_problems_line,
    refuse_identical_seeds,
)
from .transfer import (
    KEPT_HEADER,
    ROBOT_HEADER,
    block_from_run,
    check_block,
    fidelity_line,
    kept_cell,
    official_calibration,
    robot_cell,
    score,
)

if TYPE_CHECKING:
    from .suites import Suite

FORMAT = 3
PREVIOUS_FORMATS = (2,)  # before submissions carried the CPU
LEGACY_FORMATS = (1,)  # before submissions carried versions and commit
#: the keys a protocol submission may have (format 1 has fewer), a suite's, a suite task's
PROTOCOL_KEYS = frozenset(
    {"format", "name", "system", "config", "config_hash", "protocol", "versions"}
    | {"git_commit", "cpu", "runs", "code", "transfer", "calibration"}
)
SUITE_KEYS = frozenset({"format", "name", "system", "suite", "tasks", "cpu"})
TASK_KEYS = frozenset({"config", "config_hash", "versions", "git_commit", "runs", "code"})
#: the keys of one seed's records, of its training log and of one evaluation (as the
#: protocol writes them: hgrail_bench/protocol.py); the evaluation's last two are optional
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
# Suites reported on the leaderboard, each scored across its tasks (hgrail_bench.leaderboard_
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
    from .suites import load_suite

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


def match_protocol(config: RunConfig, official: Mapping[str, RunConfig]) -> tuple[str | None, str]:
    """The official protocol that ``config`` runs (backend, world, protocol, enough seeds), or
    ``None`` and why not."""
    reasons = []
    for name, reference in official.items():
        why = mismatch(config, reference, name)
        if why is None:
            return name, ""
        reasons.append(why)
    if not official:
        return None, "no official protocol config found (configs/exp1.yaml, configs/exp2.yaml)"
    return None, "; ".join(reasons)


def submit(
    run_dir: Path,
    system: str,
    out: Path | None,
    name: str,
    official_dir: Path | None = None,
) -> Path:
    """Write the submission of one system of a finished run directory.

    :param run_dir: the run directory (``config.yaml`` and ``raw/<system>/``).
    :param system: which of its systems to submit.
    :param out: the file to write, or an existing folder to write ``<name>_<system>.json`` in;
        ``None`` for the repository's ``leaderboard/submissions/``.
    :param name: the entry's name on the leaderboard (the method or team).
    :param official_dir: where ``exp1.yaml``/``exp2.yaml`` are (default: the repo's configs/).
    :return: the path written.
    """
    from .suite_report import is_suite_dir

    if is_suite_dir(run_dir):
        from .leaderboard_suites import submit_suite

        return submit_suite(run_dir, system, out, name, official_dir)
    config = load_run_config(run_dir)
    if system not in config.systems:
        known = ", ".join(config.systems)
        raise UserError(f"{run_dir} has no system {system!r} (it has: {known})")
    if not name.strip() or "\n" in name:
        raise UserError("the submission name must be one non-empty line")
    protocol, why = match_protocol(config, official_configs(official_dir))
    if protocol is None:
        raise UserError(f"{run_dir} does not run an official protocol: {why}")
    runs = load_records(run_dir, config)[system]
    finished = [r for r in runs if r.get("epochs_done") == config.protocol.epochs]
    if len(finished) < config.seeds:
        raise UserError(
            f"{run_dir}: {len(finished)} of {config.seeds} seeds of {system} are finished; "
            "finish the run first"
        )
    refuse_identical_seeds(system, finished)  # tracks: a deterministic agent is told what to do
    manifest = load_json(RunDir(run_dir).root / "manifest.json")
    if not isinstance(manifest, dict) or not isinstance(manifest.get("versions"), dict):
        raise UserError(f"{run_dir}/manifest.json has no package versions")
    submission = {
        "format": FORMAT,
        "name": name.strip(),
        "system": system,
        "config": config.resolved(),
        "config_hash": config.config_hash(),
        "protocol": protocol,
        "versions": manifest["versions"],
        "git_commit": manifest.get("git_commit"),
        "cpu": manifest.get("cpu"),
        "runs": finished,
        "code": run_code(run_dir, config, system),
    }
    if config.backend != "kinematic":  # a robot run's figures hold for its calibration only
        submission["calibration"] = stored_calibration(config.backend, manifest.get("calibration"))
    # the final agents evaluated on the robot (hgrail-bench evaluate --backend robosuite)
    seeds = [run["seed_index"] for run in finished]
    if (transfer := block_from_run(run_dir, config, system, seeds)) is not None:
        submission["transfer"] = transfer
    return write_submission(submission, out, f"{safe_filename(name)}_{safe_filename(system)}")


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
    from .agents import registry
    from .systems import _entry_points, installed_version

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


def submission_files(submissions_dir: Path) -> list[Path]:
    """The submissions of a folder: ``*.json`` and gzipped ``*.json.gz``."""
    return sorted([*submissions_dir.glob("*.json"), *submissions_dir.glob("*.json.gz")])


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


def _decompressed(path: Path) -> bytes:
    """The file's bytes, gunzipped for ``.gz``; unreadable is a one-line SubmissionError."""
    try:
        raw = path.read_bytes()
        return gzip.decompress(raw) if path.suffix == ".gz" else raw
    except FileNotFoundError:
        raise SubmissionError(path, "no such file") from None
    except (OSError, EOFError, zlib.error) as error:  # gzip.BadGzipFile is an OSError
        raise SubmissionError(path, f"not a readable file ({type(error).__name__})") from None


def _read_submission(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(_decompressed(path))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise SubmissionError(path, f"not readable JSON ({type(error).__name__})") from None
    if not isinstance(data, dict):
        raise SubmissionError(path, "not a JSON object")
    if data.get("format") not in (FORMAT, *PREVIOUS_FORMATS, *LEGACY_FORMATS):
        raise SubmissionError(path, f"format is {data.get('format')!r}, expected {FORMAT}")
    allowed = SUITE_KEYS if "suite" in data else PROTOCOL_KEYS
    if (key := _unknown(data, allowed)) is not None:
        raise SubmissionError(
            path, f"unknown key {key!r} (a submission holds only {_keys(allowed)})"
        )
    for key in ("name", "system"):
        if not isinstance(data.get(key), str):
            raise SubmissionError(path, f"{key!r} is missing or not a str")
    if "suite" not in data:  # a suite's tasks are read by verify_suite
        check_fields(path, data, legacy=data["format"] in LEGACY_FORMATS)
    return data


def _keys(allowed: frozenset[str]) -> str:
    return ", ".join(sorted(allowed))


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
    from .replicate import is_diagnostic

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


def verify(
    submission: Path,
    official_dir: Path | None = None,
    rerun: int = 0,
    seeds: Sequence[int] | None = None,
    ledger: Path | None = None,
) -> dict[str, Any]:
    """Check a submission and score it from its raw records; with ``rerun`` or ``seeds``,
    re-run seeds of it and write the result to the verification ledger.

    Checks: the format (format 1, without versions and commit, is accepted as legacy) and no
    unknown key in the file or its records; the config hashes to ``config_hash``; its
    backend, world and protocol equal the stated official protocol's, with its base seed, at
    least its number of seeds and exactly the config's; every seed's records have the
    protocol's shape (epochs, trials, evaluation epochs, one outcome per goal, competences
    that are the means of the outcomes), the submission's system, type and config hash,
    goals, outcomes and step counts in range and of the runner's types, finite scalars; no
    two seeds have the same outcomes. Then every metric is recomputed with
    :func:`hgrail_bench.metrics.summarize` under the official metric settings; any number in
    the submission is ignored. Nothing the submission names is imported.

    With ``rerun`` (that many seeds, drawn by :func:`~hgrail_bench.replicate.draw_seeds`
    from the verifier's own randomness) or ``seeds`` (the verifier's choice), a built-in or
    installed system is run again at the recorded config (an outside one in its own
    process) and must reproduce the records under the replication rule of
    :mod:`hgrail_bench.replicate`; the result, passed or failed, is appended to ``ledger``
    (default: ``ledger.jsonl`` beside the submission).

    :param submission: the JSON file.
    :param official_dir: where ``exp1.yaml``/``exp2.yaml`` are (default: the repo's configs/).
    :param rerun: how many seeds to re-run (0: none).
    :param seeds: which seeds to re-run (instead of a draw).
    :param ledger: the ledger to write re-runs to.
    :return: ``{"file", "sha256", "name", "system", "type", "privileged", "legacy",
        "git_commit", "protocol", "config_hash", "source", "code_label", "seeds", "rerun",
        "summary", "curves"}``, where ``source`` is :func:`system_source`, ``rerun`` lists the
        seeds re-run, ``summary`` is the system's entry of :func:`summarize` and ``curves``
        holds the evaluation ``epochs`` and each seed's ``task_competence`` and
        ``skill_competence`` there (recomputed from the outcomes).
    :raises SubmissionError: (a :class:`UserError`) naming the file and the reason; a re-run
        that does not replicate is written to the ledger first.
    """
    from .ledger import file_digest

    path = Path(submission)
    data = _read_submission(path)
    if "suite" in data:
        from .leaderboard_suites import verify_suite

        entry = verify_suite(path, data, official_dir)
    else:
        entry = _verify_protocol(path, data, official_dir)
    entry["sha256"] = file_digest(path)
    if rerun or seeds:
        parts = data["tasks"] if "suite" in data else {data["protocol"]: data}
        out = ledger if ledger is not None else ledger_path(path.parent)
        entry["rerun"] = rerun_entry(path, entry, parts, rerun, seeds, out)
    return entry


def _verify_protocol(
    path: Path, data: Mapping[str, Any], official_dir: Path | None
) -> dict[str, Any]:
    config = checked_config(path, data)
    official = official_configs(official_dir)
    protocol = data.get("protocol")
    if protocol not in official:
        known = ", ".join(official) or "none found"
        raise SubmissionError(path, f"unknown protocol {protocol!r} (official: {known})")
    reference = official[protocol]
    system, runs = data["system"], data["runs"]
    check_records(path, config, reference, protocol, system, runs, data["config_hash"])
    if (why := _calibration_problem(config, data)) is not None:
        raise SubmissionError(path, why)
    transfer = None
    if "transfer" in data:
        if (why := check_block(data["transfer"], config, runs)) is not None:
            raise SubmissionError(path, why)
        transfer = {"transfer": score(data["transfer"], runs)}
    kind = config.system_type(system)
    source = system_source(kind)
    # Score under the official metric settings, whatever the submitted config says.
    scoring = config.model_copy(update={"metrics": reference.metrics})
    return {
        "file": str(path),
        "name": data["name"],
        "system": system,
        "type": kind,
        "privileged": is_privileged(kind),
        "legacy": data["format"] in LEGACY_FORMATS,
        "git_commit": data.get("git_commit"),
        "protocol": protocol,
        "config_hash": data["config_hash"],
        "source": source,
        "code_label": code_label(source),
        "seeds": len(runs),
        "rerun": {},
        "summary": summarize(scoring, {system: runs})[system],
        **entry_fields(kind, runs),  # tracks: what decides the entry's track (tracks.py)
        "curves": {
            "epochs": [int(e["epoch"]) for e in runs[0]["evals"]],
            **{
                f"{key}_competence": [eval_curve(r, key) for r in runs] for key in ("task", "skill")
            },
        },
        **(transfer or {}),  # only an entry with a transfer score has the key
    }


def _calibration_problem(config: RunConfig, data: Mapping[str, Any]) -> str | None:
    """Why a robot entry's calibration (the robot's model and its settings) is not the one the
    official protocol is scored under, or ``None``; a twin entry names none."""
    if config.backend == "kinematic":
        return None if "calibration" not in data else "calibration: a twin entry names none"
    stated = data.get("calibration")
    official = backend_calibration(config.backend)
    if stated != official:
        return (
            f"trained under robot calibration {stated!r}, not the official {official!r}: its "
            "figures are not comparable (re-run it on this version)"
        )
    return None


def is_privileged(system_type: str) -> bool:
    """Whether a built-in system declares privileged reads. Anything else is not imported to
    find out: its re-run records what it declares (``ledger.jsonl``), and until then it
    counts as an unverified learner."""
    from .agents import registry

    if ":" in system_type or system_type not in registry.TARGETS:
        return False
    return bool(registry.load(system_type).privileged)


def _declared(system_type: str) -> dict[str, Any]:
    """What a system class declares, read when it is resolved for a re-run."""
    from .systems import resolve_system

    cls = resolve_system(system_type)
    return {
        "privileged": list(cls.privileged),
        "perception": cls.perception,
        "scripted_motion": bool(getattr(cls, "scripted_motion", False)),
    }


def rerun_entry(
    path: Path,
    entry: Mapping[str, Any],
    parts: Mapping[str, Mapping[str, Any]],
    count: int,
    seeds: Sequence[int] | None,
    ledger: Path,
) -> dict[str, list[int]]:
    """Re-run seeds of every part of a submission (the protocol's results, or each task of a
    suite: ``{part: results}``), write one ledger line, and return the seeds re-run by part.

    :raises SubmissionError: on the first seed that does not replicate (after writing the
        failure to the ledger), or when the system cannot be re-run here.
    """
    from . import ledger as ledger_io
    from .machine import cpu_identity
    from .replicate import DIAGNOSTIC_RTOL
    from .runner import git_commit, package_versions

    source = entry["source"]
    if not source["rerunnable"]:
        raise SubmissionError(
            path,
            f"system type {entry['type']!r} cannot be re-run here ({source['origin']}): only "
            "built-in systems and installed entry points are run by a verifier",
        )
    line: dict[str, Any] = {
        "file": path.name,
        "sha256": entry["sha256"],
        "name": entry["name"],
        "system": entry["system"],
        "when": ledger_io.now(),
        "cpu": cpu_identity(),
        "versions": package_versions(),
        "commit": git_commit(),
        "source": source,
        "declared": _declared(entry["type"]),
        "rule": {"outcomes": "identical", "diagnostics_rtol": DIAGNOSTIC_RTOL},
        "seeds": {},
        "passed": False,
        "reason": None,
    }
    within, largest = 0, 0.0
    before = ledger_io.standing(ledger_io.read_ledger(ledger), entry["sha256"]).seeds
    try:
        for part, results in parts.items():
            where = f"task {part}: " if entry.get("suite") else ""
            done = before.get(part, set())  # drawn last: a new re-run covers new seeds
            reran, w, big = replicate(path, results, entry["system"], count, seeds, where, done)
            line["seeds"][part] = reran
            within, largest = within + w, max(largest, big)
    except SubmissionError as error:
        line["reason"] = str(error)
        ledger_io.append(ledger, line)
        raise
    line.update(passed=True, diagnostics_within_tolerance=within, largest_relative=largest)
    ledger_io.append(ledger, line)
    return line["seeds"]


def replicate(
    path: Path,
    data: Mapping[str, Any],
    system: str,
    count: int,
    seeds: Sequence[int] | None = None,
    where: str = "",
    done: Collection[int] = (),
) -> tuple[list[int], int, float]:
    """Re-run ``seeds`` (else ``count`` drawn ones) of the results ``data`` (``config``,
    ``config_hash``, ``runs``, ``versions``, ``git_commit``), an outside system in its own
    process.

    :return: the indices re-run, how many diagnostics differed within the tolerance, and the
        largest relative difference among them.
    :raises SubmissionError: (its reason prefixed by ``where``) at the first seed that does
        not replicate, naming the divergence and the versions or commit that differ here.
    """
    from .replicate import draw_seeds, replication_problem
    from .runner import git_commit, package_versions

    config = parse_config(data["config"])  # the systems' parameters validated here
    runs = {run["seed_index"]: run for run in data["runs"]}
    if seeds:
        unknown = sorted(set(seeds) - set(runs))
        if unknown:
            raise SubmissionError(path, f"{where}has no seed {unknown[0]} to re-run")
        drawn = sorted(set(seeds))
    else:
        drawn = draw_seeds(data["runs"], count, done)
    isolated = system_source(config.system_type(system))["origin"] != "built-in"
    legacy = data.get("format") in LEGACY_FORMATS or "versions" not in data
    # a transfer score is re-evaluated on the robot when it was made under today's calibration
    # (another calibration's is not shown, and could not be reproduced here)
    block = data.get("transfer")
    transfer = (
        {seed["seed_index"]: seed for seed in block["seeds"]}
        if block is not None and block["calibration"] == official_calibration()
        else {}
    )
    within, largest = 0, 0.0
    for number, index in enumerate(drawn, start=1):
        started = time.perf_counter()
        problem, comparison = replication_problem(
            config, data["config_hash"], system, runs[index], legacy, isolated, transfer.get(index)
        )
        within += comparison.within_tolerance
        largest = max(largest, comparison.largest_relative)
        took = time.perf_counter() - started
        verdict = "replicates" if problem is None else "differs"
        print(
            f"{path.name}: {where}seed {index} re-run ({number}/{len(drawn)}): {verdict}, "
            f"{took:.0f} s; about {took * (len(drawn) - number):.0f} s left for this part",
            file=sys.stderr,
            flush=True,
        )
        if problem is None:
            continue
        reason = f"seed {index} does not replicate: {problem.describe()}"
        here = package_versions()
        differ = sorted(k for k, v in data.get("versions", {}).items() if here.get(k) != v)
        if differ:
            reason += f" (versions differ here: {', '.join(differ)})"
        elif data.get("git_commit") and data["git_commit"] != git_commit():
            reason += f" (it was run at commit {data['git_commit'][:12]})"
        raise SubmissionError(path, where + reason)
    return drawn, within, largest


# -- the table --------------------------------------------------------------------------------


def escape_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


#: columns whose text comes from the submitter: escaped so that it renders as plain text
SUBMITTED_COLUMNS = frozenset({"name", "system"})
_MARKDOWN_SPECIAL = re.compile(r"([\\`*_{}\[\]<>|~])")  # no link without [ ]


def markdown_text(text: str) -> str:
    """``text`` shown literally in a Markdown table cell: no link, emphasis, HTML or code."""
    one_line = " ".join(text.split())
    return _MARKDOWN_SPECIAL.sub(r"\\\1", one_line.replace("&", "&amp;"))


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
    from .machine import describe_cpu

    verification = entry.get("verification") or {}
    latest = verification.get("latest")
    if not latest:
        return verification.get("status", "not re-run")
    legacy = "; legacy file (no versions, commit)" if entry["legacy"] else ""
    return (
        f"{verification['seeds']} seeds re-run, {str(latest.get('when'))[:10]}, "
        f"{describe_cpu(latest.get('cpu'))}{legacy}"
    )


#: how the learners are ranked, stated on the Markdown table and the HTML page
RANKING_RULE = (
    "Only entries whose seeds a verifier re-ran (the verification ledger) are ranked; the "
    "others are listed apart as unverified. Every protocol and suite has one table per track, "
    "each with its ranking rule: learnt skills (the problem of the paper), given skills (skills "
    "scripted or competent before training: goal discovery and practice allocation only) and "
    "privileged (told the dependency graph, such as the oracle: bounds, not ranked). The "
    "track is measured from the records where it can be (skill competence at epoch 0, before "
    "any training, above that of random plus a margin puts an entry in given skills) and declared "
    "by the agent where it cannot (scripted motion); definitions in docs/metrics.md, Tracks."
)


@dataclass(frozen=True)
class TrackRanking:
    """How one track's table is ordered, and the rule stated above it.

    :param rule: the ranking rule, one sentence.
    :param order: the entries in that order.
    """

    rule: str
    order: Order


Column = tuple[str, Callable[[Mapping[str, Any]], str]]


def _task(entry: Mapping[str, Any]) -> Mapping[str, Any]:
    return entry["summary"]["task_competence"]


def metric_column(metric: Metric, curve: str = "task_competence") -> Column:
    """The column of one metric of a curve (:data:`~hgrail_bench.metrics.METRICS`):
    ``task competence: AUC``, an entry's ``mean [95% CI]`` (and fractions of seeds)."""

    def cell(entry: Mapping[str, Any]) -> str:
        return format_agg(entry["summary"][curve].get(metric.key), metric.digits)

    return (f"{CURVES[curve]}{metric.leaderboard}", cell)


def table_columns(change: bool, depths: Sequence[str], transfer: bool = False) -> list[Column]:
    """The leaderboard's columns, each header naming its metric: (header, cell of an entry).
    The Markdown table and the HTML page show the same; the metrics' columns come from the
    metric table (:data:`~hgrail_bench.metrics.METRICS`); ``transfer``: with the robot's
    (:mod:`hgrail_bench.transfer`), in a table where an entry has a transfer score."""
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
    each the better first (:meth:`~hgrail_bench.metrics.Metric.sort_key`), then its name."""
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
    ),
    GIVEN: TrackRanking(
        "Ranked by the mean over seeds of the task-competence AUC, that is sample efficiency, "
        "since the final level saturates (ties: fewer epochs to 90%, first hit, then the name).",
        ranked_by_auc,
    ),
    PRIVILEGED: TrackRanking(
        "Bounds, not ranked (listed by final task competence).",
        ranked,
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


def _rows(
    entries: Sequence[Mapping[str, Any]], columns: Sequence[Column], ranked_: bool, order: Order
) -> list[str]:
    lines = []
    for rank, entry in enumerate(order(entries), start=1):
        row = [str(rank) if ranked_ else "-"] + [
            markdown_text(cell(entry)) if title in SUBMITTED_COLUMNS else escape_cell(cell(entry))
            for title, cell in columns
        ]
        lines.append("| " + " | ".join(row) + " |")
    return lines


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
    """One table per track that has entries (:func:`~hgrail_bench.tracks.by_track`), each
    under a heading ``Track (heading)`` with its ranking rule, then which goal depths no entry
    of the track solves (final below ``level``)."""
    header = ["rank"] + [title for title, _ in columns]
    table = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines = []
    for track, mine in by_track(entries):
        ranking = rankings[track]
        lines += [
            f"### {track.capitalize()} ({heading})",
            "",
            f"{DESCRIPTIONS[track].capitalize()}. {ranking.rule}",
        ]
        lines += ["", *table, *_rows(mine, columns, track != PRIVILEGED, ranking.order), ""]
        if problems := open_problems_line(track, best_by_depth(mine), level):
            lines += [problems, ""]
    return lines


def _protocol_table(name: str, reference: RunConfig | None, entries: Sequence[dict]) -> list[str]:
    lines = [f"## {name}", ""]
    if reference is None:
        return [*lines, f"Official config `configs/{OFFICIAL[name]}` not found.", ""]
    lines += [describe_protocol(reference) + ".", ""]
    if not entries:
        return [*lines, "No submissions yet.", ""]
    if reference.backend != "kinematic" or any("transfer" in e for e in entries):
        picture = "![A reference agent's evaluation on the robot](../docs/img/baxter_oracle.png)"
        lines += [fidelity_line(), "", picture, ""]
    change = bool(reference.task().schedule.change_epochs)
    columns = table_columns(change, protocol_depths(entries), any("transfer" in e for e in entries))
    return lines + markdown_tables(entries, columns, name, level=reference.metrics.threshold)


@dataclass
class Build:
    """What :func:`build` made: the Markdown text, the entries (each with its
    ``verification``), and the refused files with their one-line reasons."""

    text: str
    entries: list[dict[str, Any]]
    refused: list[tuple[str, str]]


def apply_ledger(
    entry: dict[str, Any],
    lines: Sequence[Mapping[str, Any]],
    min_seeds: int,
    min_seeds_per_task: int | None = None,
) -> dict[str, Any]:
    """Mark ``entry`` verified when the ledger holds passing re-runs of that very file (its
    SHA-256) covering at least ``min_seeds`` seeds (``min_seeds_per_task`` of every task,
    for a suite; default :data:`~hgrail_bench.ledger.DEFAULT_MIN_SEEDS_PER_TASK`; all of
    them when it has fewer) and no failed one; a verified entry shows what the verifier
    resolved when it re-ran it (the code, and whether the system is privileged)."""
    from .ledger import DEFAULT_MIN_SEEDS_PER_TASK, standing

    found = standing(lines, entry["sha256"])
    parts = entry["tasks"] if entry.get("suite") else [entry["protocol"]]
    seeds = found.fewest_seeds(parts)
    if entry.get("suite"):
        per_task = DEFAULT_MIN_SEEDS_PER_TASK if min_seeds_per_task is None else min_seeds_per_task
        needed = min(per_task, entry["seeds"])
    else:
        needed = min(min_seeds, entry["seeds"])
    if found.failure is not None:
        status = f"failed re-run: {found.failure.get('reason')}"
    elif seeds == 0:
        status = "not re-run"
    elif seeds < needed:
        status = f"{seeds} of the {needed} seeds needed re-run"
    else:
        status = "verified"
    entry["verification"] = {"status": status, "seeds": seeds, "latest": found.latest}
    entry["verified"] = status == "verified"
    if entry["verified"] and found.latest is not None:
        declared = found.latest.get("declared") or {}
        entry["privileged"] = bool(declared.get("privileged", entry["privileged"]))
        # what the class declared when it re-ran (an outside system is not imported to read)
        for key in ("scripted_motion", "perception"):
            if key in declared:
                entry[key] = declared[key]
        entry["source"] = found.latest.get("source", entry["source"])
        entry["code_label"] = code_label(entry["source"])
    return entry


def _unverified_table(entries: Sequence[Mapping[str, Any]]) -> list[str]:
    if not entries:
        return []
    lines = [
        "Not verified (no passing re-run in the ledger; not ranked):",
        "",
        "| name | system | code | seeds | task competence: final [95% CI] | status |",
        "|---|---|---|---|---|---|",
    ]
    for e in sorted(entries, key=lambda e: (e["name"], e["system"])):
        final = format_agg(_task(e)["final"]) if e.get("summary") else f"IQM {_suite_iqm(e):.2f}"
        cells = [markdown_text(e["name"]), markdown_text(e["system"])]
        cells += [escape_cell(e["code_label"]), str(e["seeds"]), escape_cell(final)]
        cells.append(markdown_text(e["verification"]["status"]))  # may quote the file
        lines.append("| " + " | ".join(cells) + " |")
    return [*lines, ""]


def _suite_iqm(entry: Mapping[str, Any]) -> float:
    return float(entry["final"]["task_competence"]["IQM"].point)


def build(
    submissions_dir: Path,
    out_md: Path,
    official_dir: Path | None = None,
    rerun: int = 0,
    out_html: Path | None = None,
    min_seeds: int | None = None,
    progress: Callable[[str], None] | None = None,
    min_seeds_per_task: int | None = None,
) -> Build:
    """Verify every ``*.json`` and ``*.json.gz`` in ``submissions_dir`` (re-running ``rerun``
    seeds of each when asked, into the ledger beside them), read the verification ledger,
    and write the Markdown (and, with ``out_html``, the HTML page of
    :mod:`hgrail_bench.leaderboard_page`).

    One table per official protocol of the verified entries (:func:`apply_ledger`), learners
    ranked by the mean final task competence over seeds (ties: AUC, then name) and privileged
    systems listed apart, the unverified entries listed apart, unranked; then one per official
    suite that has entries (:mod:`hgrail_bench.leaderboard_suites`, ranked by the IQM over
    tasks and seeds), every number recomputed by :func:`verify`. A file that fails its checks
    is listed with its reason and does not stop the others.

    :param submissions_dir: the folder of submission files.
    :param out_md: the Markdown file to write (``leaderboard/README.md``).
    :param official_dir: where ``exp1.yaml``/``exp2.yaml`` are (default: the repo's configs/).
    :param rerun: seeds of each submission to re-run (:func:`verify`).
    :param out_html: the HTML page to write (``leaderboard/index.html``), or ``None``.
    :param min_seeds: seeds re-run that rank an entry of a protocol (default
        :data:`~hgrail_bench.ledger.DEFAULT_MIN_SEEDS`).
    :param min_seeds_per_task: seeds of every task re-run that rank a suite entry (default
        :data:`~hgrail_bench.ledger.DEFAULT_MIN_SEEDS_PER_TASK`).
    :param progress: told one line per file as it is checked.
    """
    from .ledger import DEFAULT_MIN_SEEDS, DEFAULT_MIN_SEEDS_PER_TASK, read_ledger

    if not submissions_dir.is_dir():
        raise UserError(f"{submissions_dir} is not a folder of submissions")
    ledger = ledger_path(submissions_dir)
    read_ledger(ledger)  # a corrupt ledger is refused before any re-run
    files = submission_files(submissions_dir)
    entries: list[dict[str, Any]] = []
    refused: list[tuple[str, str]] = []
    for number, path in enumerate(files, start=1):
        if progress is not None:
            progress(f"[{number}/{len(files)}] {path.name}")
        try:
            entries.append(verify(path, official_dir, rerun, ledger=ledger))
        except SubmissionError as error:
            refused.append((path.name, str(error).removeprefix(f"{path}: ")))
    lines_ = read_ledger(ledger)
    need = DEFAULT_MIN_SEEDS if min_seeds is None else min_seeds
    for entry in entries:
        apply_ledger(entry, lines_, need, min_seeds_per_task)
    verified = [e for e in entries if e["verified"]]
    official = official_configs(official_dir)
    lines = [
        "# hgrail-bench leaderboard",
        "",
        "Generated by `hgrail-bench leaderboard` from the files in `submissions/`: every number "
        "is recomputed from the submitted raw per-seed records (see `submissions/README.md` to "
        "submit). Mean over seeds with a 95% percentile-bootstrap confidence interval; IQM is "
        "the interquartile mean; competence is the fraction of the goals achieved on demand. "
        "Epochs to 90%: the first evaluation at 0.9 or above (first hit), the first from which "
        "it stays there until the end or the change (sustained), and where the mean curve over "
        "seeds crosses it (the paper's statistic); definitions in `docs/metrics.md`. "
        f"`verified`: the seeds a verifier re-ran (at least {need}; a suite, at least "
        f"{DEFAULT_MIN_SEEDS_PER_TASK if min_seeds_per_task is None else min_seeds_per_task} "
        "of every task; drawn by the verifier) "
        "with when and on what CPU, from `submissions/ledger.jsonl` (written by `hgrail-bench "
        "verify FILE --rerun K`; the replication rule is in `docs/trust.md`). "
        f'{RANKING_RULE} "never": no seed reached the level (or the mean curve never '
        "crossed it); by goal depth: the mean final competence over the goals of each depth "
        "(the length of the longest precondition chain) in the graph in force. The same "
        "tables with the learning curves: `index.html` beside this file.",
        "",
    ]
    for name in OFFICIAL:
        lines += _protocol_table(
            name, official.get(name), [e for e in verified if e["protocol"] == name]
        )
        lines += _unverified_table(
            [e for e in entries if e["protocol"] == name and not e["verified"]]
        )
    suites = official_suites(official_dir) if any(e.get("suite") for e in entries) else {}
    if suites:
        from .leaderboard_suites import suite_section

        for name, suite in suites.items():
            mine = [e for e in verified if e.get("suite") == name]
            lines += suite_section(suite, mine) if mine else [f"## {name}", ""]
            lines += _unverified_table(
                [e for e in entries if e.get("suite") == name and not e["verified"]]
            )
    if refused:
        lines += ["## Refused submissions", "", "| file | reason |", "|---|---|"]
        lines += [f"| {markdown_text(f)} | {markdown_text(why)} |" for f, why in refused]
        lines.append("")
    text = "\n".join(lines)
    atomic_write_text(out_md, text)
    if out_html is not None:
        from .leaderboard_page import write_page

        write_page(verified, official, out_html, suites, entries, refused)
    return Build(text, entries, refused)
