"""Leaderboard submissions: raw per-seed records plus the resolved config, verified and scored
here (every number recomputed from the raw records, never taken from the submission).

A submission is one JSON file::

    {"format": 1, "name": "...", "system": "...", "config": {resolved config},
     "config_hash": "...", "protocol": "exp1" | "exp2", "runs": [per-seed raw records, ...]}

``submit`` builds one from a run directory, ``verify`` checks and scores one, ``build`` turns a
folder of them into the Markdown tables of ``leaderboard/README.md``.
"""

from __future__ import annotations

import gzip
import json
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from .config import RunConfig, load_config
from .errors import UserError
from .metrics import summarize
from .report import first_difference, format_agg, load_records, load_run_config, protocol_part
from .storage import atomic_write_bytes, atomic_write_text, safe_filename

FORMAT = 1
OFFICIAL = {
    "exp1": "exp1.yaml",  # the paper's experiment 1: stationary graph
    "exp2": "exp2.yaml",  # experiment 2: the graph changes half-way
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


def match_protocol(config: RunConfig, official: Mapping[str, RunConfig]) -> tuple[str | None, str]:
    """The official protocol that ``config`` runs (backend, world, protocol, enough seeds), or
    ``None`` and why not."""
    reasons = []
    for name, reference in official.items():
        where = first_difference(protocol_part(reference, False), protocol_part(config, False))
        if where is not None:
            reasons.append(f"differs from {name} at {where}")
        elif config.seeds < reference.seeds:
            reasons.append(f"{name} needs at least {reference.seeds} seeds, not {config.seeds}")
        else:
            return name, ""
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
    submission = {
        "format": FORMAT,
        "name": name.strip(),
        "system": system,
        "config": config.resolved(),
        "config_hash": config.config_hash(),
        "protocol": protocol,
        "runs": finished,
    }
    out = DEFAULT_SUBMISSIONS_DIR if out is None else out
    path = out / f"{safe_filename(name)}_{safe_filename(system)}.json.gz" if out.is_dir() else out
    text = json.dumps(submission, separators=(",", ":")) + "\n"
    # gzip (mtime 0, so the same results give the same bytes) keeps committed entries small
    data = gzip.compress(text.encode(), mtime=0) if path.suffix == ".gz" else text.encode()
    atomic_write_bytes(path, data)
    return path


def submission_files(submissions_dir: Path) -> list[Path]:
    """The submissions of a folder: ``*.json`` and gzipped ``*.json.gz``."""
    return sorted([*submissions_dir.glob("*.json"), *submissions_dir.glob("*.json.gz")])


# -- verification -----------------------------------------------------------------------------


def _expected_eval_epochs(config: RunConfig) -> list[int]:
    """The evaluation epochs of the protocol: 0, every eval_every epochs, and the end."""
    epochs, every = config.protocol.epochs, config.protocol.eval_every
    return [0] + [e for e in range(1, epochs + 1) if e % every == 0 or e == epochs]


def _is_outcome_list(value: Any, size: int) -> bool:
    return (
        isinstance(value, list)
        and len(value) == size
        and all(v in (0, 1) for v in value)  # bools and 0.0/1.0 included
    )


def _check_train(train: Any, epochs: int, trials: int, steps: int) -> str | None:
    if not isinstance(train, dict):
        return "train is not a mapping"
    for key in ("goal", "target", "success", "steps"):
        rows = train.get(key)
        if not isinstance(rows, list) or len(rows) != epochs:
            return f"train.{key} does not have {epochs} epochs"
        if any(not isinstance(row, list) or len(row) != trials for row in rows):
            return f"train.{key} does not have {trials} trials in every epoch"
    if any(not _is_outcome_list(row, trials) for row in train["success"]):
        return "train.success holds values other than 0/1"
    if any(not isinstance(t, int) or not 0 <= t <= steps for row in train["steps"] for t in row):
        return f"train.steps holds values outside 0..{steps}"
    return None


def _check_evals(evals: Any, expected: list[int], goals: int) -> str | None:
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
    return None


def _check_run(run: Any, system: str, config: RunConfig) -> str | None:
    """Why one seed's records do not have the protocol's shape, or ``None``."""
    if not isinstance(run, dict):
        return "is not a mapping"
    protocol = config.protocol
    if run.get("system") != system:
        return f"is of system {run.get('system')!r}, not {system!r}"
    if run.get("buttons") != list(config.world.buttons):
        return "buttons differ from the config's"
    if run.get("epochs_done") != protocol.epochs:
        return f"is unfinished ({run.get('epochs_done')} of {protocol.epochs} epochs)"
    why = _check_train(
        run.get("train"), protocol.epochs, protocol.trials_per_epoch, protocol.trial_steps
    )
    return why or _check_evals(
        run.get("evals"), _expected_eval_epochs(config), len(config.world.buttons)
    )


def _read_submission(path: Path) -> dict[str, Any]:
    try:
        raw = path.read_bytes()
        data = json.loads(gzip.decompress(raw) if path.suffix == ".gz" else raw)
    except FileNotFoundError:
        raise SubmissionError(path, "no such file") from None
    # zlib.error: a gzip header followed by a corrupt stream
    except (OSError, EOFError, zlib.error, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise SubmissionError(path, f"not readable JSON ({type(error).__name__})") from None
    if not isinstance(data, dict):
        raise SubmissionError(path, "not a JSON object")
    if data.get("format") != FORMAT:
        raise SubmissionError(path, f"format is {data.get('format')!r}, expected {FORMAT}")
    for key, kind in (("name", str), ("system", str), ("config", dict), ("config_hash", str)):
        if not isinstance(data.get(key), kind):
            raise SubmissionError(path, f"{key!r} is missing or not a {kind.__name__}")
    if not isinstance(data.get("runs"), list) or not data["runs"]:
        raise SubmissionError(path, "'runs' is missing or empty")
    return data


def _checked_config(path: Path, data: Mapping[str, Any]) -> RunConfig:
    try:
        config = RunConfig.model_validate(data["config"])
    except ValidationError as error:
        first = error.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise SubmissionError(path, f"config.{where}: {first['msg']}") from None
    # Only the resolved form (every default written out) pins down what was run.
    if config.resolved() != data["config"]:
        raise SubmissionError(path, "config is not a resolved config (defaults missing)")
    if config.config_hash() != data["config_hash"]:
        raise SubmissionError(
            path,
            f"config_hash {data['config_hash']} does not match the config "
            f"(which hashes to {config.config_hash()})",
        )
    return config


def verify(submission: Path, official_dir: Path | None = None) -> dict[str, Any]:
    """Check a submission and score it from its raw records.

    Checks: the format; the config hashes to ``config_hash``; its backend, world and protocol
    equal the stated official protocol's, with at least its number of seeds; every seed's
    records have the protocol's shape (epochs, trials, evaluation epochs, one outcome per goal).
    Then every metric is recomputed with :func:`hgrail_bench.metrics.summarize` under the
    official metric settings; any number in the submission is ignored.

    :param submission: the JSON file.
    :param official_dir: where ``exp1.yaml``/``exp2.yaml`` are (default: the repo's configs/).
    :return: ``{"file", "name", "system", "protocol", "config_hash", "seeds", "summary"}``
        where ``summary`` is the system's entry of :func:`summarize`.
    :raises SubmissionError: (a :class:`UserError`) naming the file and the reason.
    """
    path = Path(submission)
    data = _read_submission(path)
    config = _checked_config(path, data)
    official = official_configs(official_dir)
    protocol = data.get("protocol")
    if protocol not in official:
        known = ", ".join(official) or "none found"
        raise SubmissionError(path, f"unknown protocol {protocol!r} (official: {known})")
    reference = official[protocol]
    where = first_difference(protocol_part(reference, False), protocol_part(config, False))
    if where is not None:
        raise SubmissionError(path, f"config differs from the official {protocol} at {where}")
    system, runs = data["system"], data["runs"]
    if system not in config.systems:
        raise SubmissionError(path, f"system {system!r} is not in its config")
    if len(runs) < reference.seeds:
        raise SubmissionError(
            path, f"{len(runs)} seeds; the official {protocol} needs at least {reference.seeds}"
        )
    indices = [run.get("seed_index") if isinstance(run, dict) else None for run in runs]
    if {i for i in indices if isinstance(i, int)} != set(range(len(runs))):
        raise SubmissionError(path, f"seed indices are not 0..{len(runs) - 1}, each once")
    for run, index in zip(runs, indices, strict=True):
        why = _check_run(run, system, config)
        if why is not None:
            raise SubmissionError(path, f"seed {index} {why}")
    # Score under the official metric settings, whatever the submitted config says.
    scoring = config.model_copy(update={"metrics": reference.metrics})
    return {
        "file": str(path),
        "name": data["name"],
        "system": system,
        "protocol": protocol,
        "config_hash": data["config_hash"],
        "seeds": len(runs),
        "summary": summarize(scoring, {system: runs})[system],
    }


# -- the table --------------------------------------------------------------------------------


def _escape(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _describe(config: RunConfig) -> str:
    changes = config.task().schedule.change_epochs
    graphs = " → ".join(
        entry.graph if isinstance(entry.graph, str) else "custom" for entry in config.world.schedule
    )
    text = f"{config.protocol.epochs} epochs, graph {graphs}"
    if changes:
        text += f" (changes at epoch {', '.join(map(str, changes))})"
    return text + f", at least {config.seeds} seeds, {config.backend} backend"


def _protocol_table(name: str, reference: RunConfig | None, entries: Sequence[dict]) -> list[str]:
    lines = [f"## {name}", ""]
    if reference is None:
        return [*lines, f"Official config `configs/{OFFICIAL[name]}` not found.", ""]
    lines += [_describe(reference) + ".", ""]
    if not entries:
        return [*lines, "No submissions yet.", ""]
    change = bool(reference.task().schedule.change_epochs)
    header = ["rank", "name", "system", "seeds", "final task competence [95% CI]", "IQM"]
    header += ["AUC", "epochs to 90% (reached)", "final skill competence"]
    header += ["drop", "recovery epochs (recovered)"] if change else []
    header += ["config hash"]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]

    def key(entry: dict) -> tuple:
        task = entry["summary"]["task_competence"]
        return (-task["final"]["mean"], -task["auc"]["mean"], entry["name"])

    for rank, entry in enumerate(sorted(entries, key=key), start=1):
        summary = entry["summary"]
        task = summary["task_competence"]
        row = [str(rank), _escape(entry["name"]), _escape(entry["system"]), str(entry["seeds"])]
        row += [format_agg(task["final"]), f"{task['final']['iqm']:.2f}", format_agg(task["auc"])]
        row += [
            format_agg(task["epochs_to_90"], 0),
            format_agg(summary["skill_competence"]["final"]),
        ]
        if change:
            row += [format_agg(task.get("drop")), format_agg(task.get("recovery_epochs"), 0)]
        row += [f"`{entry['config_hash']}`"]
        lines.append("| " + " | ".join(row) + " |")
    return [*lines, ""]


def build(submissions_dir: Path, out_md: Path, official_dir: Path | None = None) -> str:
    """Verify every ``*.json`` and ``*.json.gz`` in ``submissions_dir``; write the Markdown.

    One table per official protocol, ranked by the mean final task competence over seeds (ties:
    AUC, then name), every number recomputed by :func:`verify`.

    :param submissions_dir: the folder of submission files.
    :param out_md: the Markdown file to write (``leaderboard/README.md``).
    :param official_dir: where ``exp1.yaml``/``exp2.yaml`` are (default: the repo's configs/).
    :return: the Markdown text written.
    :raises SubmissionError: on the first submission that fails verification.
    """
    if not submissions_dir.is_dir():
        raise UserError(f"{submissions_dir} is not a folder of submissions")
    entries = [verify(path, official_dir) for path in submission_files(submissions_dir)]
    official = official_configs(official_dir)
    lines = [
        "# hgrail-bench leaderboard",
        "",
        "Generated by `hgrail-bench leaderboard` from the files in `submissions/`: every number "
        "is recomputed from the submitted raw per-seed records (see `submissions/README.md` to "
        "submit). Mean over seeds with a 95% percentile-bootstrap confidence interval; IQM is "
        "the interquartile mean; competence is the fraction of the goals achieved on demand.",
        "",
    ]
    for name in OFFICIAL:
        mine = [e for e in entries if e["protocol"] == name]
        lines += _protocol_table(name, official.get(name), mine)
    text = "\n".join(lines)
    atomic_write_text(out_md, text)
    return text
