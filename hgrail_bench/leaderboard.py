"""Leaderboard submissions: raw per-seed records plus the resolved config, verified and scored
here (every number recomputed from the raw records, never taken from the submission).

A submission is one JSON file::

    {"format": 2, "name": "...", "system": "...", "config": {resolved config},
     "config_hash": "...", "protocol": "exp1" | "exp2", "versions": {package: version},
     "git_commit": "..." | null, "runs": [per-seed raw records, ...],
     "code": {"distribution", "version", "commit"}}

``code`` says what code produced the records (recorded when the run started); an entry whose
code is not installed where the table is built is marked "not replicated".

``versions`` and ``git_commit`` come from the run's ``manifest.json``: what a re-run needs to
reproduce it. Format 1 (the same without them) is accepted as *legacy* and marked so.
``submit`` builds one from a run directory, ``verify`` checks and scores one (and re-runs
some of its seeds when asked), ``build`` turns a folder of them into the Markdown tables of
``leaderboard/README.md``.
"""

from __future__ import annotations

import gzip
import json
import math
import zlib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pydantic import ValidationError

from .config import RunConfig, load_config, parse_config
from .errors import UserError
from .metrics import DROP_WINDOW, eval_curve, summarize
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
from .storage import atomic_write_bytes, atomic_write_text, load_json, safe_filename

if TYPE_CHECKING:
    from .suites import Suite

FORMAT = 2
LEGACY_FORMATS = (1,)  # before submissions carried versions and commit
OFFICIAL = {
    "exp1": "exp1.yaml",  # the paper's experiment 1: stationary graph
    "exp2": "exp2.yaml",  # experiment 2: the graph changes half-way
}
# Suites reported on the leaderboard, each scored across its tasks (hgrail_bench.leaderboard_
# suites). Not random-dev: the development split is for tuning, and a leaderboard on it would
# turn it into a test set.
OFFICIAL_SUITES = {
    "random-test": "suites/random-test.yaml",  # held-out random graphs, depths 1 to 5
}
# The repository's configs/ (beside the package in a checkout or an editable install).
DEFAULT_OFFICIAL_DIR = Path(__file__).resolve().parents[1] / "configs"
DEFAULT_SUBMISSIONS_DIR = Path(__file__).resolve().parents[1] / "leaderboard" / "submissions"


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
        "runs": finished,
        "code": run_code(run_dir, config, system),
    }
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


def code_label(code: Mapping[str, Any] | None, system_type: str) -> str:
    """How the table shows an entry's code: ``built-in``, or ``distribution version @ commit``
    followed by "(not replicated)" when that distribution and version are not installed."""
    from .agents.registry import SYSTEMS
    from .systems import installed_version

    if code is None:  # submitted before code identities were recorded
        return "built-in" if system_type in SYSTEMS else "unknown (not replicated)"
    if code.get("distribution") == "hgrail-bench":
        return "built-in"
    if code.get("distribution") is None:
        return "unknown (not replicated)"
    label = f"{code['distribution']} {code.get('version')}"
    if code.get("commit"):
        label += f" @ {str(code['commit'])[:7]}"
    if installed_version(code["distribution"]) != code.get("version"):
        label += " (not replicated)"
    return label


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


def _check_train(train: Any, epochs: int, trials: int, steps: int, goals: int) -> str | None:
    if not isinstance(train, dict):
        return "train is not a mapping"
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
        for key in ("task", "skill"):
            if not _is_outcome_list(e.get(key), goals):
                return f"evals at epoch {e['epoch']}: {key} is not {goals} outcomes of 0/1"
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
    if data.get("format") not in (FORMAT, *LEGACY_FORMATS):
        raise SubmissionError(path, f"format is {data.get('format')!r}, expected {FORMAT}")
    for key in ("name", "system"):
        if not isinstance(data.get(key), str):
            raise SubmissionError(path, f"{key!r} is missing or not a str")
    if "suite" not in data:  # a suite's tasks are read by verify_suite
        check_fields(path, data, legacy=data["format"] in LEGACY_FORMATS)
    return data


def check_fields(path: Path, data: Mapping[str, Any], legacy: bool, where: str = "") -> None:
    """The fields of one config's results: ``config``, ``config_hash``, ``runs`` and (unless
    ``legacy``) ``versions`` and ``git_commit``, of the right types."""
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


def _check_distinct(path: Path, runs: Sequence[dict[str, Any]], where: str = "") -> None:
    """Refuse seeds whose records are the same apart from their index (one seed copied)."""
    seen: dict[str, int] = {}
    for run in runs:
        body = json.dumps({k: v for k, v in run.items() if k != "seed_index"}, sort_keys=True)
        if body in seen:
            raise SubmissionError(
                path, f"{where}seeds {seen[body]} and {run['seed_index']} have identical records"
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
    indices = [run.get("seed_index") if isinstance(run, dict) else None for run in runs]
    if {i for i in indices if _is_int(i, 0, len(runs))} != set(range(len(runs))):
        raise SubmissionError(path, f"{where}seed indices are not 0..{len(runs) - 1}, each once")
    for run, index in zip(runs, indices, strict=True):
        why = _check_run(run, system, config, config_hash)
        if why is not None:
            raise SubmissionError(path, f"{where}seed {index} {why}")
    _check_distinct(path, runs, where)


def verify(submission: Path, official_dir: Path | None = None, rerun: int = 0) -> dict[str, Any]:
    """Check a submission and score it from its raw records.

    Checks: the format (format 1, without versions and commit, is accepted as legacy); the
    config hashes to ``config_hash``; its backend, world and protocol equal the stated
    official protocol's, with its base seed and at least its number of seeds; every seed's
    records have the protocol's shape (epochs, trials, evaluation epochs, one outcome per
    goal), the submission's system, type and config hash, goals, outcomes and step counts in
    range and of the runner's types, finite scalars; no two seeds have the same records.
    Then every metric is recomputed with :func:`hgrail_bench.metrics.summarize` under the
    official metric settings; any number in the submission is ignored. With ``rerun``, that
    many seeds (:func:`~hgrail_bench.replicate.draw_seeds`) of a system registered here are
    run again at the recorded config and must give the submitted records byte for byte (a
    legacy submission: on the fields it records).

    :param submission: the JSON file.
    :param official_dir: where ``exp1.yaml``/``exp2.yaml`` are (default: the repo's configs/).
    :param rerun: how many seeds to re-run (0: none).
    :return: ``{"file", "name", "system", "type", "privileged", "legacy", "git_commit",
        "protocol", "config_hash", "code", "code_label", "seeds", "rerun", "summary", "curves"}``,
        where ``rerun`` lists the seeds re-run, ``summary`` is the system's entry of
        :func:`summarize` and ``curves`` holds the evaluation ``epochs`` and each seed's
        ``task_competence`` and ``skill_competence`` there (recomputed from the outcomes).
    :raises SubmissionError: (a :class:`UserError`) naming the file and the reason.
    """
    path = Path(submission)
    data = _read_submission(path)
    if "suite" in data:
        from .leaderboard_suites import verify_suite

        return verify_suite(path, data, official_dir, rerun)
    config = checked_config(path, data)
    official = official_configs(official_dir)
    protocol = data.get("protocol")
    if protocol not in official:
        known = ", ".join(official) or "none found"
        raise SubmissionError(path, f"unknown protocol {protocol!r} (official: {known})")
    reference = official[protocol]
    system, runs = data["system"], data["runs"]
    check_records(path, config, reference, protocol, system, runs, data["config_hash"])
    kind = config.system_type(system)
    legacy = data["format"] in LEGACY_FORMATS
    reran = replicate(path, data, system, rerun, legacy) if rerun else []
    # Score under the official metric settings, whatever the submitted config says.
    scoring = config.model_copy(update={"metrics": reference.metrics})
    return {
        "file": str(path),
        "name": data["name"],
        "system": system,
        "type": kind,
        "privileged": is_privileged(kind),
        "legacy": legacy,
        "git_commit": data.get("git_commit"),
        "protocol": protocol,
        "config_hash": data["config_hash"],
        "code": data.get("code"),
        "code_label": code_label(data.get("code"), config.system_type(system)),
        "seeds": len(runs),
        "rerun": reran,
        "summary": summarize(scoring, {system: runs})[system],
        "curves": {
            "epochs": [int(e["epoch"]) for e in runs[0]["evals"]],
            **{
                f"{key}_competence": [eval_curve(r, key) for r in runs] for key in ("task", "skill")
            },
        },
    }


def is_privileged(system_type: str) -> bool:
    """Whether the system declares privileged reads (an outside system that is not installed
    here counts as a learner)."""
    from .systems import resolve_system  # late: it imports torch and SB3

    try:
        return bool(resolve_system(system_type).privileged)
    except UserError:
        return False


def replicate(
    path: Path, data: Mapping[str, Any], system: str, count: int, legacy: bool, where: str = ""
) -> list[int]:
    """Re-run ``count`` drawn seeds of the results ``data`` (``config``, ``config_hash``,
    ``runs``, ``versions``, ``git_commit``); the indices re-run, or a SubmissionError (its
    reason prefixed by ``where``) on the first that differs, naming the versions or commit
    that differ from this checkout's."""
    from .replicate import draw_seeds, replication_problem
    from .runner import git_commit, package_versions
    from .systems import resolve_system

    config = parse_config(data["config"])  # the systems' parameters validated here
    try:
        resolve_system(config.system_type(system))
    except UserError:
        raise SubmissionError(
            path, f"{where}system type {config.system_type(system)!r} is not installed here"
        ) from None
    runs = {run["seed_index"]: run for run in data["runs"]}
    drawn = draw_seeds(data["runs"], count)
    for index in drawn:
        problem = replication_problem(config, data["config_hash"], system, runs[index], legacy)
        if problem is None:
            continue
        here = package_versions()
        differ = sorted(k for k, v in data.get("versions", {}).items() if here.get(k) != v)
        if differ:
            problem += f" (versions differ here: {', '.join(differ)})"
        elif data.get("git_commit") and data["git_commit"] != git_commit():
            problem += f" (it was run at commit {data['git_commit'][:12]})"
        raise SubmissionError(path, where + problem)
    return drawn


# -- the table --------------------------------------------------------------------------------


def escape_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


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


def _provenance(entry: Mapping[str, Any]) -> str:
    if entry["legacy"]:
        return "legacy (no versions, commit)"
    commit = entry.get("git_commit")
    return f"`{commit[:10]}`" if commit else "unknown commit"


#: how the learners are ranked, stated on the Markdown table and the HTML page
RANKING_RULE = (
    "Learners are ranked by the mean over seeds of the final task competence (ties: its AUC, "
    "then the name). Privileged systems (told the dependency graph, such as the oracle) are "
    "bounds, listed apart and not ranked."
)

Column = tuple[str, Callable[[Mapping[str, Any]], str]]


def _task(entry: Mapping[str, Any]) -> Mapping[str, Any]:
    return entry["summary"]["task_competence"]


def table_columns(change: bool, depths: Sequence[str]) -> list[Column]:
    """The leaderboard's columns, each header naming its metric: (header, cell of an entry).
    The Markdown table and the HTML page show the same."""
    columns: list[Column] = [
        ("name", lambda e: e["name"]),
        ("system", lambda e: e["system"]),
        ("code", lambda e: e["code_label"]),
        ("seeds", lambda e: str(e["seeds"])),
        ("task competence: final [95% CI]", lambda e: format_agg(_task(e)["final"])),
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
    columns += [
        ("task competence: AUC", lambda e: format_agg(_task(e)["auc"])),
        (
            "task competence, epochs to 90%: first hit (seeds reached)",
            lambda e: format_agg(_task(e)["epochs_to_90"], 0),
        ),
        (
            "task competence, epochs to 90%: sustained (seeds held)",
            lambda e: format_agg(_task(e)["epochs_to_90_sustained"], 0),
        ),
        (
            "task competence, epochs to 90%: mean curve",
            lambda e: format_agg(_task(e)["epochs_to_90_mean_curve"], 0),
        ),
        (
            "skill competence: final [95% CI]",
            lambda e: format_agg(e["summary"]["skill_competence"]["final"]),
        ),
    ]
    if change:
        columns += [
            (
                f"task competence: drop (within {DROP_WINDOW} epochs of the change)",
                lambda e: format_agg(_task(e).get("drop")),
            ),
            (
                "task competence: recovery epochs (seeds that fell)",
                lambda e: format_agg(_task(e).get("recovery_epochs"), 0),
            ),
        ]
    columns += [
        ("config hash", lambda e: f"`{e['config_hash']}`"),
        ("run at", _provenance),
    ]
    return columns


def ranked(entries: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """Entries in the order of :data:`RANKING_RULE`."""

    def key(entry: Mapping[str, Any]) -> tuple:
        task = _task(entry)
        return (-task["final"]["mean"], -task["auc"]["mean"], entry["name"])

    return sorted(entries, key=key)


def protocol_depths(entries: Sequence[Mapping[str, Any]]) -> list[str]:
    return depth_keys([e["summary"] for e in entries], "task_competence")


Order = Callable[[Sequence[Mapping[str, Any]]], list[Mapping[str, Any]]]


def _rows(
    entries: Sequence[Mapping[str, Any]], columns: Sequence[Column], ranked_: bool, order: Order
) -> list[str]:
    lines = []
    for rank, entry in enumerate(order(entries), start=1):
        row = [str(rank) if ranked_ else "-"] + [escape_cell(cell(entry)) for _, cell in columns]
        lines.append("| " + " | ".join(row) + " |")
    return lines


def markdown_tables(
    entries: Sequence[Mapping[str, Any]], columns: Sequence[Column], order: Order = ranked
) -> list[str]:
    """The learners' table, ranked in ``order``, then the privileged systems' apart."""
    header = ["rank"] + [title for title, _ in columns]
    table = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    learners = [e for e in entries if not e["privileged"]]
    privileged = [e for e in entries if e["privileged"]]
    lines = []
    if learners:
        lines += [*table, *_rows(learners, columns, True, order), ""]
    if privileged:
        lines += [
            "Privileged systems (told the dependency graph; bounds, not ranked with learners):",
            "",
            *table,
            *_rows(privileged, columns, False, order),
            "",
        ]
    return lines


def _protocol_table(name: str, reference: RunConfig | None, entries: Sequence[dict]) -> list[str]:
    lines = [f"## {name}", ""]
    if reference is None:
        return [*lines, f"Official config `configs/{OFFICIAL[name]}` not found.", ""]
    lines += [describe_protocol(reference) + ".", ""]
    if not entries:
        return [*lines, "No submissions yet.", ""]
    change = bool(reference.task().schedule.change_epochs)
    return lines + markdown_tables(entries, table_columns(change, protocol_depths(entries)))


def build(
    submissions_dir: Path,
    out_md: Path,
    official_dir: Path | None = None,
    rerun: int = 0,
    out_html: Path | None = None,
) -> str:
    """Verify every ``*.json`` and ``*.json.gz`` in ``submissions_dir``; write the Markdown
    (and, with ``out_html``, the HTML page of :mod:`hgrail_bench.leaderboard_page`).

    One table per official protocol, learners ranked by the mean final task competence over
    seeds (ties: AUC, then name) and privileged systems listed apart, then one per official
    suite that has entries (:mod:`hgrail_bench.leaderboard_suites`, ranked by the IQM over
    tasks and seeds), every number recomputed by :func:`verify`.

    :param submissions_dir: the folder of submission files.
    :param out_md: the Markdown file to write (``leaderboard/README.md``).
    :param official_dir: where ``exp1.yaml``/``exp2.yaml`` are (default: the repo's configs/).
    :param rerun: seeds of each submission to re-run (:func:`verify`).
    :param out_html: the HTML page to write (``leaderboard/index.html``), or ``None``.
    :return: the Markdown text written.
    :raises SubmissionError: on the first submission that fails verification.
    """
    if not submissions_dir.is_dir():
        raise UserError(f"{submissions_dir} is not a folder of submissions")
    entries = [verify(path, official_dir, rerun) for path in submission_files(submissions_dir)]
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
        "`run at`: the commit the submission was run at; legacy entries predate submissions "
        "carrying it. `hgrail-bench leaderboard --rerun K` re-runs K seeds of each. "
        f'{RANKING_RULE} "never": no seed reached the level (or the mean curve never '
        "crossed it); by goal depth: the mean final competence over the goals of each depth "
        "(the length of the longest precondition chain) in the graph in force. The same "
        "tables with the learning curves: `index.html` beside this file.",
        "",
    ]
    for name in OFFICIAL:
        mine = [e for e in entries if e["protocol"] == name]
        lines += _protocol_table(name, official.get(name), mine)
    suites = official_suites(official_dir) if any(e.get("suite") for e in entries) else {}
    if suites:
        from .leaderboard_suites import suite_section

        for name, suite in suites.items():
            mine = [e for e in entries if e.get("suite") == name]
            lines += suite_section(suite, mine) if mine else []
    text = "\n".join(lines)
    atomic_write_text(out_md, text)
    if out_html is not None:
        from .leaderboard_page import write_page

        write_page(entries, official, out_html, suites)
    return text
