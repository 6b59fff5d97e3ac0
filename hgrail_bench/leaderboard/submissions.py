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
some of its seeds when asked, writing the verification ledger,
:mod:`hgrail_bench.leaderboard.ledger`), ``build`` turns a folder of them into the Markdown tables
of ``leaderboard/README.md``, ranking only entries that the ledger shows re-run.
"""

from __future__ import annotations

import json
import os
import resource
import sys
import time
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .. import kernels
from ..analysis.formatting import format_agg
from ..analysis.suite_report import is_suite_dir
from ..envs.backends import BACKENDS
from ..envs.calibration import backend_calibration, calibration_of
from ..errors import UserError
from ..harness import untrusted
from ..harness.config import RunConfig, parse_config
from ..harness.isolation import declarations_pinned, sandbox_declarations
from ..harness.machine import cpu_identity
from ..harness.metrics import eval_curve, summarize
from ..harness.run_dir import RunDir, git_commit, only_systems, package_versions
from ..harness.run_records import load_records, load_run_config
from ..harness.shipped import DEFAULT_SUBMISSIONS_DIR as DEFAULT_SUBMISSIONS_DIR
from ..harness.storage import atomic_write_text, load_json, safe_filename
from ..harness.systems import resolve_system
from ..records import ProtocolSubmission, SuiteSubmission
from ..records.submission import name_problem
from . import ledger as ledger_io
from . import signing
from .audit import AUDIT_SEEDS, AuditResult, motor_audit, rescore, suite_audit
from .budget import OverBudget, seed_budget
from .ledger import (
    DEFAULT_MIN_SEEDS,
    DEFAULT_MIN_SEEDS_PER_TASK,
    file_digest,
    ledger_path,
    standing,
    trusted_lines,
)
from .page import write_page
from .replicate import (
    DIAGNOSTIC_RTOL,
    TRANSFER_PREFIX,
    compare_records,
    draw_seeds,
    like,
    raw_bytes,
    replication_problem,
    rerun_seeds,
)
from .schema import DEFAULT_OFFICIAL_DIR as DEFAULT_OFFICIAL_DIR
from .schema import (
    FORMAT,
    LEGACY_FORMATS,
    OFFICIAL,
    PREVIOUS_FORMATS,
    SubmissionError,
    check_records,
    checked_config,
    checked_submission,
    code_label,
    is_privileged,
    mismatch,
    official_configs,
    official_suites,
    run_code,
    system_source,
    write_submission,
)
from .schema import OFFICIAL_SUITES as OFFICIAL_SUITES
from .suites import submit_suite, suite_section, verify_suite
from .tables import PROTOCOL_RANKINGS as PROTOCOL_RANKINGS
from .tables import (
    RANKING_RULE,
    _task,
    describe_protocol,
    escape_cell,
    markdown_contents,
    markdown_tables,
    markdown_text,
    protocol_depths,
    table_columns,
)
from .tracks import (
    declared,
    entry_fields,
    refuse_identical_seeds,
)
from .transfer import (
    block_from_run,
    check_block,
    fidelity_line,
    has_scores,
    official_calibration,
    robot_protocol,
    score,
    shows_robot,
    transfer_line,
)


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
    if is_suite_dir(run_dir):
        return submit_suite(run_dir, system, out, name, official_dir)
    config = load_run_config(run_dir)
    if system not in config.systems:
        known = ", ".join(config.systems)
        raise UserError(f"{run_dir} has no system {system!r} (it has: {known})")
    if (why := name_problem(name.strip())) is not None:  # the model's rule, before reading
        raise UserError(f"the submission name {why} (one line of printable text)")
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
    if not BACKENDS[config.backend].twin:  # a robot run's figures hold for its calibration only
        submission["calibration"] = calibration_of(manifest, config.backend)
    # the final agents evaluated on the robot (hgrail-bench evaluate --backend robosuite)
    seeds = [run["seed_index"] for run in finished]
    if (transfer := block_from_run(run_dir, config, system, seeds)) is not None:
        submission["transfer"] = transfer
    return write_submission(submission, out, f"{safe_filename(name)}_{safe_filename(system)}")


def submission_files(submissions_dir: Path) -> list[Path]:
    """The submissions of a folder: ``*.json`` and gzipped ``*.json.gz``."""
    return sorted([*submissions_dir.glob("*.json"), *submissions_dir.glob("*.json.gz")])


def _decompressed(path: Path) -> bytes:
    """The file's bytes, gunzipped for ``.gz``, at most
    :data:`~hgrail_bench.harness.untrusted.MAX_SUBMISSION_BYTES` of them; a link, anything but
    a regular file, or a larger or unreadable file is a one-line SubmissionError."""
    try:
        limit = untrusted.MAX_SUBMISSION_BYTES
        return untrusted.read_bounded(path, limit, gunzip=path.suffix == ".gz")
    except untrusted.UntrustedFileError as error:
        raise SubmissionError(path, error.reason) from None


def _read_submission(
    path: Path,
) -> tuple[dict[str, Any], ProtocolSubmission | SuiteSubmission]:
    """The submission's JSON and the same validated by its model (:mod:`hgrail_bench.records`:
    no unknown key anywhere, every value of its declared type)."""
    try:
        data = untrusted.loads(_decompressed(path), path)  # its depth bounded before parsing
    except untrusted.UntrustedFileError as error:
        raise SubmissionError(path, error.reason) from None
    if not isinstance(data, dict):
        raise SubmissionError(path, "not a JSON object")
    if data.get("format") not in (FORMAT, *PREVIOUS_FORMATS, *LEGACY_FORMATS):
        raise SubmissionError(path, f"format is {data.get('format')!r}, expected {FORMAT}")
    try:
        return data, checked_submission(path, data)
    except untrusted.FAILURES as error:  # what the model's validation did not turn into one line
        raise SubmissionError(path, untrusted.describe_failure(error)) from None


def verify(
    submission: Path,
    official_dir: Path | None = None,
    rerun: int = 0,
    seeds: Sequence[int] | None = None,
    ledger: Path | None = None,
    audit: int = 0,
    audit_seeds: Sequence[int] | None = None,
    progress: Callable[[str], None] | None = None,
    seed_budget_s: float | None = None,
    audit_relabel: bool = False,
) -> dict[str, Any]:
    """Check a submission and score it from its raw records; with ``rerun`` or ``seeds``,
    re-run seeds of it and write the result to the verification ledger; with ``audit`` or
    ``audit_seeds``, then run the motor-remap audit on that many drawn seeds (or those) and
    write its verdict there too (:func:`audit_entry`; ``audit_relabel``: with the graph
    relabelled as well, a diagnostic written nowhere).

    Checks: the format (format 1, without versions and commit, is accepted as legacy) and no
    unknown key in the file or its records; the config hashes to ``config_hash``; its
    backend, world and protocol equal the stated official protocol's, with its base seed, at
    least its number of seeds and exactly the config's; every seed's records have the
    protocol's shape (epochs, trials, evaluation epochs, one outcome per goal, competences
    that are the means of the outcomes), the submission's system, type and config hash,
    goals, outcomes and step counts in range and of the runner's types, finite scalars; no
    two seeds have the same outcomes. Then every metric is recomputed with
    :func:`hgrail_bench.harness.metrics.summarize` under the official metric settings; any number in
    the submission is ignored. Nothing the submission names is imported.

    With ``rerun`` (that many seeds, drawn by :func:`~hgrail_bench.leaderboard.replicate.draw_seeds`
    from the verifier's own randomness) or ``seeds`` (the verifier's choice), a built-in or
    installed system is run again at the recorded config (an outside one in its own
    process) and must reproduce the records under the replication rule of
    :mod:`hgrail_bench.leaderboard.replicate`; the result, passed or failed, is appended to
    ``ledger`` (default: ``ledger.jsonl`` beside the submission).

    :param submission: the JSON file.
    :param official_dir: where ``exp1.yaml``/``exp2.yaml`` are (default: the repo's configs/).
    :param rerun: how many seeds to re-run (0: none).
    :param seeds: which seeds to re-run (instead of a draw).
    :param ledger: the ledger to write re-runs to.
    :param seed_budget_s: the wall seconds a built-in seed's re-run (or audit) may take;
        ``None``: its protocol's budget (:mod:`~hgrail_bench.leaderboard.budget`). A seed
        that passes it fails the re-run.
    :return: ``{"file", "sha256", "name", "system", "type", "privileged", "legacy",
        "git_commit", "protocol", "config_hash", "source", "code_label", "seeds", "rerun",
        "summary", "curves"}``, where ``source`` is :func:`system_source`, ``rerun`` lists the
        seeds re-run, ``summary`` is the system's entry of :func:`summarize` and ``curves``
        holds the evaluation ``epochs`` and each seed's ``task_competence`` and
        ``skill_competence`` there (recomputed from the outcomes).
    :raises SubmissionError: (a :class:`UserError`) naming the file and the reason; a re-run
        that does not replicate is written to the ledger first.
    """
    path = Path(submission)
    data, parsed = _read_submission(path)
    if isinstance(parsed, SuiteSubmission):
        entry = verify_suite(path, data, parsed, official_dir)
    else:
        entry = _verify_protocol(path, data, parsed, official_dir)
    entry["sha256"] = file_digest(path)
    parts = data["tasks"] if "suite" in data else {data["protocol"]: data}
    entry["records"] = seed_digests(parts)
    if rerun or seeds or audit or audit_seeds:
        _refuse_another_distribution(path, entry, data)
    # the line signs one set of declarations: every sandbox of this verification must make
    # them (a class whose answers change could be told the graph under a learner's)
    with declarations_pinned():
        if rerun or seeds:
            out = ledger if ledger is not None else ledger_path(path.parent)
            entry["rerun"] = rerun_entry(path, entry, parts, rerun, seeds, out, seed_budget_s)
        if audit or audit_seeds:
            out = ledger if ledger is not None else ledger_path(path.parent)
            found = audit_entry(
                path, entry, parts, audit, audit_seeds, out, progress, seed_budget_s, audit_relabel
            )
            entry["motor_audit"] = found.as_json()
    return entry


def _refuse_another_distribution(
    path: Path, entry: Mapping[str, Any], data: Mapping[str, Any]
) -> None:
    """An entry point re-runs only from the distribution the submission names: another
    package that registers the same name must not answer for it (its failure would condemn
    the entry's records). No line is written: the verifier's installation is at fault."""
    source, code = entry["source"], data.get("code")
    named = code.get("distribution") if isinstance(code, Mapping) else None
    if source["origin"] != "entry point" or not named:
        return
    if _canonical(str(named)) != _canonical(str(source.get("distribution") or "")):
        raise SubmissionError(
            path,
            f"system type {entry['type']!r} is {source.get('distribution')} here, but the "
            f"submission ran {named}: install {named} to re-run it (nothing was written)",
        )


def _canonical(distribution: str) -> str:
    return distribution.lower().replace("_", "-").replace(".", "-")


def _refuse_unrunnable(path: Path, entry: Mapping[str, Any]) -> None:
    """A re-run or an audit runs only a built-in or an installed entry point."""
    source = entry["source"]
    if not source["rerunnable"]:
        raise SubmissionError(
            path,
            f"system type {entry['type']!r} cannot be re-run here ({source['origin']}): only "
            "built-in systems and installed entry points are run by a verifier",
        )


def _line_base(path: Path, entry: Mapping[str, Any]) -> dict[str, Any]:
    """What every ledger line says of its file and of the verifier that wrote it: the file,
    its SHA-256, name and system; when, on what CPU, kernels path and MKL branch, with which
    versions and commit, and what the verifier resolved the system to."""
    return {
        "format": ledger_io.LINE_FORMAT,
        "file": path.name,
        "sha256": entry["sha256"],
        "name": entry["name"],
        "system": entry["system"],
        "when": ledger_io.now(),
        "cpu": cpu_identity(),
        "kernels": kernels.active(),  # the learners' NumPy or compiled path re-ran it
        "mkl_cbwr": os.environ.get("MKL_CBWR"),  # torch's MKL branch (docs/trust.md)
        "versions": package_versions(),
        "commit": git_commit(),
        "source": entry["source"],
    }


def _audit_parts(
    path: Path, entry: Mapping[str, Any], parts: Mapping[str, Mapping[str, Any]]
) -> dict[str, tuple[RunConfig, Sequence[Mapping[str, Any]]]]:
    """Each part's re-run config (:func:`rerun_config`: nothing outside imported here) and
    its submitted records."""
    system = entry["system"]
    return {
        str(part): (rerun_config(path, results["config"], system), results["runs"])
        for part, results in parts.items()
    }


def _audit_params(
    tasks: Mapping[str, tuple[RunConfig, Sequence[Mapping[str, Any]]]], system: str
) -> dict[str, Any]:
    """The system's parameters in an audit's configs (every task's are the entry's)."""
    return next(iter(tasks.values()))[0].system_params(system)


def audit_entry(
    path: Path,
    entry: Mapping[str, Any],
    parts: Mapping[str, Mapping[str, Any]],
    count: int,
    seeds: Sequence[int] | None,
    ledger: Path,
    progress: Callable[[str], None] | None = None,
    seed_budget_s: float | None = None,
    relabel: bool = False,
) -> AuditResult:
    """The motor-remap audit of a checked submission (``leaderboard/audit.py``): ``count``
    seeds drawn by the verifier (``seeds``: those, which then rank nothing) re-run under
    hidden remaps, an outside system in its sandbox; the verdict is appended to ``ledger`` as
    a signed line of its own (``ledger.AUDIT_KEY``), whatever it is. With ``relabel`` the
    graph is relabelled too, a diagnostic whose verdict is returned and written nowhere: an
    honest learner can fail it (``docs/metrics.md``), so it must not decide a track.

    :raises SubmissionError: when the system cannot be re-run here.
    """
    source = entry["source"]
    _refuse_unrunnable(path, entry)
    isolated = source["origin"] != "built-in"
    say = None if progress is None else (lambda line: progress(f"{path.name}: {line}"))
    tasks = _audit_parts(path, entry, parts)
    system, count = entry["system"], count or AUDIT_SEEDS
    try:  # a seed over its budget: no verdict, so no passed audit (the entry is not learnt)
        if entry.get("suite"):
            result = suite_audit(
                tasks,
                system,
                count,
                isolated,
                relabel=relabel,
                progress=say,
                seed_budget_s=seed_budget_s,
            )
        else:
            config, runs = next(iter(tasks.values()))
            result = motor_audit(
                config,
                system,
                runs,
                count,
                isolated,
                seeds=seeds,
                relabel=relabel,
                progress=say,
                seed_budget_s=seed_budget_s,
            )
    except OverBudget as over:
        raise SubmissionError(path, f"motor-remap audit: {over}") from None
    line = {
        **_line_base(path, entry),
        "declared": _declared(entry["type"], _audit_params(tasks, entry["system"])),
        "seed_choice": "chosen" if seeds else "drawn",
        "records": entry["records"],
        ledger_io.AUDIT_KEY: result.as_json(),
    }
    if not relabel:
        _finish_line(line, ledger)
    return result


def rescore_audit(path: Path, stored: Mapping[str, Any]) -> AuditResult:
    """A stored audit of the submission at ``path`` judged again under today's rule
    (:func:`~hgrail_bench.leaderboard.audit.rescore`), the file checked and read as
    :func:`verify` reads it."""
    data, _ = _read_submission(path)
    parts = data["tasks"] if "suite" in data else {data["protocol"]: data}
    entry = {"system": data["system"]}
    return rescore(stored, str(data["system"]), _audit_parts(path, entry, parts), "suite" in data)


def seed_digests(parts: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, str]]:
    """The SHA-256 of every seed's records, by part (the protocol, or each task of a suite)
    and seed index: what binds a ledger line, and a failure, to the records themselves."""
    return {
        str(part): {
            str(run["seed_index"]): ledger_io.record_digest(raw_bytes(run))
            for run in results["runs"]
        }
        for part, results in parts.items()
    }


def _all_digests(entry: Mapping[str, Any]) -> set[str]:
    return {digest for seeds in entry.get("records", {}).values() for digest in seeds.values()}


def _verify_protocol(
    path: Path, data: Mapping[str, Any], parsed: ProtocolSubmission, official_dir: Path | None
) -> dict[str, Any]:
    config = checked_config(path, parsed)
    official = official_configs(official_dir)
    protocol = parsed.protocol
    if protocol not in official:
        known = ", ".join(official) or "none found"
        raise SubmissionError(path, f"unknown protocol {protocol!r} (official: {known})")
    reference = official[protocol]
    system, runs = parsed.system, data["runs"]
    check_records(path, config, reference, protocol, system, parsed, runs)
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
        "seed_indices": [run["seed_index"] for run in runs],  # the summary's per-seed order
        "rerun": {},
        "summary": summarize(scoring, {system: runs})[system],
        **entry_fields(kind, runs),  # tracks: what decides the entry's track (tracks.py)
        "curves": {
            "epochs": [e.epoch for e in parsed.runs[0].evals],
            **{
                f"{key}_competence": [eval_curve(r, key) for r in runs] for key in ("task", "skill")
            },
        },
        **(transfer or {}),  # only an entry with a transfer score has the key
    }


def _calibration_problem(config: RunConfig, data: Mapping[str, Any]) -> str | None:
    """Why a robot entry's calibration (the robot's model and its settings) is not the one the
    official protocol is scored under, or ``None``; a twin entry names none."""
    if BACKENDS[config.backend].twin:
        return None if "calibration" not in data else "calibration: a twin entry names none"
    stated = data.get("calibration")
    official = backend_calibration(config.backend)
    if stated != official:
        return (
            f"trained under robot calibration {stated!r}, not the official {official!r}: its "
            "figures are not comparable (re-run it on this version)"
        )
    return None


def _declared(system_type: str, params: Mapping[str, Any]) -> dict[str, Any]:
    """What a system class declares: the registry's, for a built-in; for anything else what
    its class claims when asked in the sandbox (this process never imports it)."""
    if system_source(system_type)["origin"] == "built-in":
        found = declared(system_type)
        cls = resolve_system(system_type)
        return {
            "privileged": list(cls.privileged),
            "perception": found.perception,
            "scripted_motion": bool(found.scripted_motion),
        }
    claims = sandbox_declarations(system_type, params)
    return {
        "privileged": list(claims["privileged"]),
        "perception": claims["perception"],
        "scripted_motion": bool(claims["scripted_motion"]),
    }


def _seed_choice(count: int, seeds: Sequence[int] | None, parts: Mapping[str, Any]) -> str:
    """How a re-run's seeds are picked: ``chosen`` (``--seeds``), ``all``, or ``drawn``."""
    if seeds:
        return "chosen"
    fewest = min(len(results["runs"]) for results in parts.values())
    return "all" if count >= fewest else "drawn"


def _cpu_seconds() -> float:
    """CPU time of this process and of its finished children (a sandboxed agent's)."""
    own, children = (
        resource.getrusage(resource.RUSAGE_SELF),
        resource.getrusage(resource.RUSAGE_CHILDREN),
    )
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def _compute(
    wall_started: float, cpu_started: float, seeds: Mapping[str, Sequence[int]]
) -> dict[str, Any]:
    """What a re-run cost (the compute table's figures): wall and CPU seconds since the given
    starts, and the seeds it re-ran."""
    return {
        "wall_s": round(time.perf_counter() - wall_started, 1),
        "cpu_s": round(_cpu_seconds() - cpu_started, 1),
        "seeds": sum(len(reran) for reran in seeds.values()),
    }


def _finish_line(line: dict[str, Any], ledger: Path) -> None:
    """Sign ``line`` with this verifier's key (unsigned when it has none: such a line is a
    record of the check, and ranks nothing) and append it."""
    key = signing.load_private_key()
    ledger_io.append(ledger, signing.sign(line, key) if key is not None else line)


def rerun_entry(
    path: Path,
    entry: Mapping[str, Any],
    parts: Mapping[str, Mapping[str, Any]],
    count: int,
    seeds: Sequence[int] | None,
    ledger: Path,
    seed_budget_s: float | None = None,
) -> dict[str, list[int]]:
    """Re-run seeds of every part of a submission (the protocol's results, or each task of a
    suite: ``{part: results}``), write one ledger line, and return the seeds re-run by part.

    :raises SubmissionError: on the first seed that does not replicate (after writing the
        failure to the ledger), or when the system cannot be re-run here.
    """
    _refuse_unrunnable(path, entry)
    params = rerun_config(path, next(iter(parts.values()))["config"], entry["system"])
    line: dict[str, Any] = {
        **_line_base(path, entry),
        "declared": _declared(entry["type"], params.system_params(entry["system"])),
        "rule": {"outcomes": "identical", "diagnostics_rtol": DIAGNOSTIC_RTOL},
        "seed_choice": _seed_choice(count, seeds, parts),
        "records": entry["records"],
        "seeds": {},
        "passed": False,
        "reason": None,
    }
    if entry.get("transfer", {}).get("official"):  # its re-runs redo the robot evaluation too
        line["rule"]["transfer"] = "robot evaluation of the re-run agents, outcomes identical"
    within, largest = 0, 0.0
    # seeds listed re-run by a signed line only: a forged line marking fabricated seeds
    # "done" would steer the draw to the honest ones
    counted = ledger_io.trusted_lines(ledger.parent, ledger)  # the ledger's own keys
    before = ledger_io.standing(counted, entry["sha256"]).seeds
    wall_started, cpu_started = time.perf_counter(), _cpu_seconds()
    try:
        for part, results in parts.items():
            where = f"task {part}: " if entry.get("suite") else ""
            done = before.get(part, set())  # drawn last: a new re-run covers new seeds
            reran, w, big = replicate(
                path, results, entry["system"], count, seeds, where, done, str(part), seed_budget_s
            )
            line["seeds"][part] = reran
            within, largest = within + w, max(largest, big)
    except SeedFailure as failure:
        line["reason"] = str(failure.error)
        line["failed_seed"] = {
            "part": failure.part if entry.get("suite") else next(iter(parts)),
            "seed": failure.seed,
        }
        if failure.records_at_fault:  # else only this file is condemned (its sha256)
            line["failed_seed"]["digest"] = entry["records"][str(failure.part)][str(failure.seed)]
        _finish_line(line, ledger)
        raise failure.error from None
    line.update(passed=True, diagnostics_within_tolerance=within, largest_relative=largest)
    line["compute"] = _compute(wall_started, cpu_started, line["seeds"])
    # a sandboxed agent's CPU time never reaches this process's accounts: wall time only
    line["compute"]["agent_cpu_counted"] = entry["source"].get("origin") == "built-in"
    _finish_line(line, ledger)
    return line["seeds"]


class SeedFailure(Exception):
    """A seed that did not replicate (or whose agent crashed) in a re-run: its part, its
    index and the one-line error to raise once the failed line is written."""

    def __init__(
        self, part: str, seed: int, error: SubmissionError, records_at_fault: bool = True
    ) -> None:
        super().__init__(str(error))
        self.part, self.seed, self.error = part, seed, error
        #: whether the seed's records themselves failed (then every file that carries them is
        #: condemned); not when only what the file adds to them failed (its transfer block,
        #: which anyone may attach to another's records)
        self.records_at_fault = records_at_fault


def replicate(
    path: Path,
    data: Mapping[str, Any],
    system: str,
    count: int,
    seeds: Sequence[int] | None = None,
    where: str = "",
    done: Collection[int] = (),
    part: str = "",
    seed_budget_s: float | None = None,
) -> tuple[list[int], int, float]:
    """Re-run ``seeds`` (else ``count`` drawn ones) of the results ``data`` (``config``,
    ``config_hash``, ``runs``, ``versions``, ``git_commit``), an outside system in the sandbox.

    Only the verified system of the config is resolved: another system it lists (a
    passenger) is never imported nor run. A built-in is resolved here; an outside system is
    resolved, validated and run only in the sandbox's child.

    :param part: the protocol, or the suite's task, these results are (for a failure).
    :param seed_budget_s: a built-in seed's wall-clock budget (:func:`seed_budget`'s default
        when ``None``); a seed that passes it fails.
    :return: the indices re-run, how many diagnostics differed within the tolerance, and the
        largest relative difference among them.
    :raises SubmissionError: when the system cannot be run here (no line is written).
    :raises SeedFailure: at the first seed that does not replicate or whose agent crashes,
        naming the divergence and the versions or commit that differ here.
    """
    config = rerun_config(path, data["config"], system)
    runs = {run["seed_index"]: run for run in data["runs"]}
    if seeds:
        unknown = sorted(set(seeds) - set(runs))
        if unknown:
            raise SubmissionError(path, f"{where}has no seed {unknown[0]} to re-run")
        drawn = sorted(set(seeds))
    else:
        drawn = draw_seeds(data["runs"], count, done)
    isolated = system_source(config.system_type(system))["origin"] != "built-in"
    if isolated and (why := _sandbox_problem()) is not None:
        raise SubmissionError(path, f"{where}not re-run: {why}")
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
    # an outside system's seeds re-run together, in one sandbox (each its own records)
    if isolated and len(drawn) > 1:
        print(
            f"{path.name}: {where}re-running seeds {drawn} together in one sandbox",
            file=sys.stderr,
            flush=True,
        )
    together = rerun_seeds(config, system, drawn, data["config_hash"], isolated)
    budget = seed_budget(config, seed_budget_s)
    for number, index in enumerate(drawn, start=1):
        started = time.perf_counter()
        try:
            problem, comparison = replication_problem(
                config,
                data["config_hash"],
                system,
                runs[index],
                legacy,
                isolated,
                transfer.get(index),
                together.get(index),
                budget,
            )
        except OverBudget as over:
            # no verdict, no line: slowness is this machine's as much as the records', and an
            # honest entry re-run on a loaded machine must not be condemned; unverified, a
            # costly fabrication ranks nothing
            raise SubmissionError(path, f"{where}seed {index}: {over} (nothing written)") from None
        except UserError:
            raise  # the verifier's side (a missing extra, a refused config): no verdict
        except Exception as error:  # the agent's failure is the entry's: a failed line
            first = (str(error).splitlines() or [""])[0][:200]
            crash = f"seed {index}: the re-run crashed ({type(error).__name__}: {first})"
            failure = SubmissionError(path, where + crash)
            raise SeedFailure(part, index, failure, index not in transfer) from None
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
        in_records = not problem.where.startswith(TRANSFER_PREFIX)
        raise SeedFailure(part, index, SubmissionError(path, where + reason), in_records)
    return drawn, within, largest


def _sandbox_problem() -> str | None:
    from ..harness.sandbox import sandbox_problem  # late: only outside systems need one

    return sandbox_problem()


def rerun_config(path: Path, raw: Mapping[str, Any], system: str) -> RunConfig:
    """The config a re-run of ``system`` runs under: the submission's, holding that system
    alone (a passenger listed beside it is never resolved), validated with the registry for a
    built-in and read as recorded for an outside system (its class is the sandbox's to
    resolve: importing it here would run its code in the verifier's process)."""
    systems = raw.get("systems") if isinstance(raw, Mapping) else None
    if not isinstance(systems, Mapping) or system not in systems:
        raise SubmissionError(path, f"its config has no system {system!r}")
    alone = {**raw, "systems": {system: systems[system]}}
    kind = systems[system].get("type") if isinstance(systems[system], Mapping) else None
    built_in = isinstance(kind, str) and system_source(kind)["origin"] == "built-in"
    try:
        return parse_config(alone, resolve_systems=built_in)
    except UserError as error:
        raise SubmissionError(path, f"its config cannot be re-run: {error}") from None


def _experiment(config: RunConfig, system: str) -> str:
    """What a seed of ``system`` ran under: the hash of the config with that system alone,
    whatever its number of seeds."""
    return only_systems(config, [system]).model_copy(update={"seeds": 1}).config_hash()


def compare_with_references(
    references: str, run_dir: Path, submissions_dir: Path | None = None
) -> dict[str, Any]:
    """How a run directory's seeds compare with the reference entries, under the replication
    rule (``verify --rerun``'s): per system, the seeds compared, the first seeds whose
    outcomes differ (where), and the largest relative gap of a diagnostic.

    :param references: ``PROTOCOL`` (entries ``reference-PROTOCOL_SYSTEM``) or ``suite:NAME``
        (``reference-NAME_SYSTEM``, the run directory a suite's, one folder per task).
    """
    folder = DEFAULT_SUBMISSIONS_DIR if submissions_dir is None else submissions_dir
    suite = references.startswith("suite:")
    name = references.removeprefix("suite:")
    found: dict[str, Any] = {}
    systems = sorted(
        path.name
        for path in (run_dir.glob("tasks/*/raw/*") if suite else run_dir.glob("raw/*"))
        if path.is_dir()
    )
    for system in dict.fromkeys(systems):
        path = folder / f"reference-{name}_{system}.json.gz"
        if not path.is_file():
            continue
        data = untrusted.loads(_decompressed(path), path)
        parts = (
            [(task, entry, run_dir / "tasks" / task) for task, entry in data["tasks"].items()]
            if suite
            else [("", data, run_dir)]
        )
        compared, diverging, largest = 0, [], 0.0
        for task, entry, where in parts:
            # the same experiment as the entry's (its config as recorded hashes, with today's
            # defaults filled in, to the run's): compared as verify compares a re-run, with
            # the entry's own hash
            same = _experiment(parse_config(entry["config"]), system) == _experiment(
                load_run_config(where), system
            )
            for submitted in entry["runs"]:
                seed = int(submitted["seed_index"])
                raw = where / "raw" / system / f"seed_{seed:03d}.json"
                if not raw.is_file():
                    continue
                records = load_json(raw)  # bounded in size and depth
                if same:
                    records["config_hash"] = entry["config_hash"]
                records = like(records, submitted)
                comparison = compare_records(json.loads(raw_bytes(records)), submitted)
                compared += 1
                largest = max(largest, comparison.largest_relative)
                if comparison.divergence is not None:
                    label = f"{task} seed {seed}" if task else f"seed {seed}"
                    diverging.append(f"{label}: {comparison.divergence.describe()}")
        found[system] = {
            "entry": path.name,
            "seeds_compared": compared,
            "diverging": diverging[:5],
            "diverging_seeds": len(diverging),
            "largest_relative_diagnostic_gap": float(f"{largest:.2g}"),
        }
    return found


def _protocol_table(
    name: str,
    reference: RunConfig | None,
    entries: Sequence[dict],
    robot_section: str | None = None,
) -> list[str]:
    lines = [f"## {name}", ""]
    if reference is None:
        return [*lines, f"Official config `configs/{OFFICIAL[name]}` not found.", ""]
    lines += [describe_protocol(reference) + ".", ""]
    if not entries:
        return [*lines, "No submissions yet.", ""]
    if shows_robot(reference):
        picture = "![A reference agent's evaluation on the robot](../docs/img/baxter_oracle.png)"
        lines += [fidelity_line(), "", picture, ""]
    transfer = has_scores(entries)
    if transfer:
        anchor = f"[{robot_section}](#{robot_section})" if robot_section else None
        lines += [transfer_line(anchor), ""]
    change = bool(reference.task().schedule.change_epochs)
    columns = table_columns(change, protocol_depths(entries), transfer)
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
    for a suite; default :data:`~hgrail_bench.leaderboard.ledger.DEFAULT_MIN_SEEDS_PER_TASK`; all of
    them when it has fewer) and no failed one; a verified entry shows what the verifier
    resolved when it re-ran it (the code, and whether the system is privileged)."""
    found = standing(lines, entry["sha256"], _all_digests(entry))
    split = _split_declarations(lines, entry["sha256"], _all_digests(entry))
    if split is not None and found.failure is None:
        found.failure = {"sha256": entry["sha256"], "reason": split}
    parts = entry["tasks"] if entry.get("suite") else [entry["protocol"]]
    seeds = found.fewest_seeds(parts)
    if entry.get("suite"):
        per_task = DEFAULT_MIN_SEEDS_PER_TASK if min_seeds_per_task is None else min_seeds_per_task
        needed = min(per_task, entry["seeds"])
    else:
        needed = min(min_seeds, entry["seeds"])
    if found.failure is not None and found.failure.get("sha256") != entry["sha256"]:
        failed = found.failure.get("failed_seed") or {}
        status = (
            f"failed re-run: it carries the records of seed {failed.get('seed')} that failed "
            f"a re-run in {found.failure.get('file')} ({found.failure.get('reason')})"
        )
    elif found.failure is not None:
        status = f"failed re-run: {found.failure.get('reason')}"
    elif seeds == 0:
        status = "not verified: no line signed by a listed verifier"
    elif seeds < needed:
        status = f"{seeds} of the {needed} seeds needed re-run"
    else:
        status = "verified"
    entry["verification"] = {"status": status, "seeds": seeds, "latest": found.latest}
    entry["verified"] = status == "verified"
    builtin = entry["source"]["origin"] == "built-in"
    # an outside system's learnt skills need a passed motor-remap audit (tracks.py): its code
    # is no one's reviewed code, and scripting after epoch 0 passes every measured test
    entry["motor_audit"] = ledger_io.audit_verdict(lines, entry["sha256"], _all_digests(entry))
    entry["audit_required"] = not builtin
    if entry["verified"] and found.latest is not None and not builtin:
        # An outside class is never imported here: what it claimed in the sandbox when a
        # listed verifier re-ran it (a built-in's declarations and source are the registry's,
        # which no line overrides).
        claims = found.latest.get("declared") or {}
        entry["privileged"] = bool(claims.get("privileged", entry["privileged"]))
        for key in ("scripted_motion", "perception"):
            if key in claims:
                entry[key] = claims[key]
        entry["source"] = found.latest.get("source", entry["source"])
        entry["code_label"] = code_label(entry["source"])
    return entry


def _split_declarations(
    lines: Sequence[Mapping[str, Any]], digest: str, records: Collection[str]
) -> str | None:
    """Why the signed lines on a file (its re-runs and audits) disagree on what its system
    declared, or ``None``: each verification holds its own sandboxes to one answer
    (:func:`~hgrail_bench.harness.isolation.declarations_pinned`), and this holds the
    verifications to one another, so that a class cannot declare itself privileged to one
    verifier and a learner to the next."""
    seen = {
        json.dumps(line["declared"], sort_keys=True)
        for line in ledger_io.lines_about(lines, digest, records)
        if isinstance(line.get("declared"), Mapping)
    }
    if len(seen) > 1:
        return "its verifications signed different declarations of its system: " + " vs ".join(
            sorted(seen)
        )
    return None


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
        cells += [markdown_text(e["code_label"]), str(e["seeds"]), escape_cell(final)]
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
    :mod:`hgrail_bench.leaderboard.page`).

    One table per official protocol of the verified entries (:func:`apply_ledger`), learners
    ranked by the mean final task competence over seeds (ties: AUC, then name) and privileged
    systems listed apart, the unverified entries listed apart, unranked; then one per official
    suite that has entries (:mod:`hgrail_bench.leaderboard.suites`, ranked by the IQM over
    tasks and seeds), every number recomputed by :func:`verify`. A file that fails its checks
    is listed with its reason and does not stop the others.

    :param submissions_dir: the folder of submission files.
    :param out_md: the Markdown file to write (``leaderboard/README.md``).
    :param official_dir: where ``exp1.yaml``/``exp2.yaml`` are (default: the repo's configs/).
    :param rerun: seeds of each submission to re-run (:func:`verify`).
    :param out_html: the HTML page to write (``leaderboard/index.html``), or ``None``.
    :param min_seeds: seeds re-run that rank an entry of a protocol (default
        :data:`~hgrail_bench.leaderboard.ledger.DEFAULT_MIN_SEEDS`).
    :param min_seeds_per_task: seeds of every task re-run that rank a suite entry (default
        :data:`~hgrail_bench.leaderboard.ledger.DEFAULT_MIN_SEEDS_PER_TASK`).
    :param progress: told one line per file as it is checked.
    """
    if not submissions_dir.is_dir():
        raise UserError(f"{submissions_dir} is not a folder of submissions")
    ledger = ledger_path(submissions_dir)
    trusted_lines(submissions_dir)  # a corrupt ledger or key list is refused before any re-run
    files = submission_files(submissions_dir)
    entries: list[dict[str, Any]] = []
    refused: list[tuple[str, str]] = []
    for number, path in enumerate(files, start=1):
        if progress is not None:
            progress(f"[{number}/{len(files)}] {path.name}")
        try:
            entries.append(verify(path, official_dir, rerun, ledger=ledger))
        except untrusted.REFUSALS as error:  # this file refused, the others built
            why = untrusted.describe_failure(error).removeprefix(f"{path}: ")
            refused.append((path.name, why))
    lines_ = trusted_lines(submissions_dir)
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
        "with when and on what CPU, from the lines of `submissions/ledger.jsonl` signed by a "
        "verifier listed in `verifiers.json` (written by `hgrail-bench verify FILE --rerun K` "
        "and the maintainers' `hgrail-bench verify-pr`; seeds a submitter chose count for "
        "nothing; the replication rule is in `docs/trust.md`). "
        f'{RANKING_RULE} "never": no seed reached the level (or the mean curve never '
        "crossed it); by goal depth: the mean final competence over the goals of each depth "
        "(the length of the longest precondition chain) in the graph in force. The same "
        "tables with the learning curves: `index.html` beside this file.",
        "",
    ]
    intro_end = len(lines)
    robot = robot_protocol(official)
    for name in OFFICIAL:
        mine = [e for e in verified if e["protocol"] == name]
        lines += _protocol_table(name, official.get(name), mine, robot if name != robot else None)
        lines += _unverified_table(
            [e for e in entries if e["protocol"] == name and not e["verified"]]
        )
    suites = official_suites(official_dir) if any(e.get("suite") for e in entries) else {}
    if suites:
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
    lines[intro_end:intro_end] = markdown_contents(lines[intro_end:])
    text = "\n".join(lines)
    atomic_write_text(out_md, text)
    if out_html is not None:
        write_page(verified, official, out_html, suites, entries, refused)
    return Build(text, entries, refused)
