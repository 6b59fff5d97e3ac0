"""The verification ledger: which submissions a verifier re-ran, which seeds, when, on what
CPU and code, and with what result (``ledger.jsonl`` beside the submissions, one JSON object
a line). ``hgrail-bench verify --rerun`` appends to it; ``hgrail-bench leaderboard`` ranks an
entry only when the ledger holds a passing re-run of that very file (its SHA-256), so a
build need not re-run every entry, and an edited file no longer matches its line.

The ledger is the verifier's own record: it is trusted as much as whoever wrote it, and
anyone can rebuild theirs with ``verify --rerun``.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from ..errors import UserError
from ..harness import untrusted
from .ledger_shape import line_problem

LEDGER_NAME = "ledger.jsonl"
#: seeds that must have re-run for an entry of a protocol to be ranked
DEFAULT_MIN_SEEDS = 2
#: seeds of every task that must have re-run for a suite entry to be ranked (a suite of ten
#: tasks: ten runs, one in each task, so that no task can be fabricated unseen)
DEFAULT_MIN_SEEDS_PER_TASK = 1


def ledger_path(submissions_dir: Path) -> Path:
    return submissions_dir / LEDGER_NAME


def file_digest(path: Path) -> str:
    """The SHA-256 of the submission file's bytes (as stored: gzipped or not)."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def now() -> str:
    return datetime.now(timezone.utc).replace(microsecond=0).isoformat()


def read_ledger(path: Path) -> list[dict[str, Any]]:
    """Every line of the ledger at ``path`` (none when it does not exist); a line that is not
    a JSON object with a ``sha256`` is a one-line UserError naming the line."""
    if not os.path.lexists(path):  # a dangling link is refused below, not taken for none
        return []
    try:  # bounded: never a link, a FIFO or a device, never past its cap
        data = untrusted.read_bounded(path, untrusted.MAX_LEDGER_BYTES)
    except untrusted.UntrustedFileError as error:
        raise UserError(str(error)) from None
    lines = []
    for number, text in enumerate(data.splitlines(), start=1):
        if not text.strip():
            continue
        try:
            line = untrusted.loads(text, f"{path}:{number}")
        except untrusted.UntrustedFileError as error:
            raise UserError(f"{path}:{number}: not a JSON line ({error.reason})") from None
        if not isinstance(line, dict) or not isinstance(line.get("sha256"), str):
            raise UserError(f"{path}:{number}: not a ledger line (no 'sha256')")
        if (why := line_problem(line)) is not None:  # what a build reads, of the types it reads
            raise UserError(f"{path}:{number}: not a ledger line ({why})")
        lines.append(line)
    return lines


def append(path: Path, line: Mapping[str, Any]) -> None:
    """Add one line to the ledger: one write in append mode under an exclusive lock, so that
    verifiers re-running entries side by side never lose each other's lines."""
    text = json.dumps(line, sort_keys=True) + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+b") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        handle.seek(0, os.SEEK_END)
        if handle.tell():  # a last line without its newline (a crash mid-write) ends here
            handle.seek(-1, os.SEEK_END)
            if handle.read(1) != b"\n":
                text = "\n" + text
        handle.write(text.encode())
        handle.flush()
        os.fsync(handle.fileno())


@dataclass
class Standing:
    """What the ledger says of one file: the seeds that re-ran (by protocol or task), the
    lines that passed, and the first failure, if any (a failed re-run is conclusive)."""

    seeds: dict[str, set[int]] = field(default_factory=dict)
    passed: list[dict[str, Any]] = field(default_factory=list)
    failure: dict[str, Any] | None = None

    def fewest_seeds(self, parts: Sequence[str]) -> int:
        """The fewest seeds re-run over ``parts`` (the protocol, or every task of a suite)."""
        return min((len(self.seeds.get(part, ())) for part in parts), default=0)

    @property
    def latest(self) -> dict[str, Any] | None:
        return self.passed[-1] if self.passed else None


def standing(lines: Sequence[Mapping[str, Any]], digest: str) -> Standing:
    """The ledger's verdict on the file whose SHA-256 is ``digest``."""
    found = Standing()
    for line in lines:
        if line.get("sha256") != digest:
            continue
        if not line.get("passed"):
            found.failure = found.failure or dict(line)
            continue
        found.passed.append(dict(line))
        for part, seeds in (line.get("seeds") or {}).items():
            found.seeds.setdefault(str(part), set()).update(int(s) for s in seeds)
    return found
