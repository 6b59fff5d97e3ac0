"""The verification ledger: which submissions a verifier re-ran, which seeds, when, on what
CPU and code, and with what result (``ledger.jsonl`` beside the submissions, one JSON object
a line). ``hgrail-bench verify --rerun`` appends to it; ``hgrail-bench leaderboard`` ranks an
entry only when the ledger holds a passing re-run of that very file (its SHA-256) in lines
signed by a listed verifier (:mod:`hgrail_bench.leaderboard.signing`): a hand-written,
edited or unsigned line counts for nothing.

Each line says how its seeds were picked (``seed_choice``): ``drawn`` by the verifier's own
randomness, ``all`` of them, or ``chosen`` by whoever ran ``verify --seeds`` (a submitter's
own check, which never counts towards a rank); ``unrecorded`` marks the lines written before
the field existed and re-signed once by the project (``docs/trust.md``). A line also holds
the SHA-256 of every seed's records (``records``), so that a failed re-run condemns those
records in any file that carries them, not only the file it re-ran.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from ..errors import UserError
from ..harness import untrusted
from ..harness.storage import atomic_write_text
from .ledger_shape import line_problem
from .signing import SIGNATURE, read_verifiers, sign, signed_lines, signer, verifiers_path

LEDGER_NAME = "ledger.jsonl"
#: seeds that must have re-run for an entry of a protocol to be ranked
DEFAULT_MIN_SEEDS = 2
#: seeds of every task that must have re-run for a suite entry to be ranked (a suite of ten
#: tasks: ten runs, one in each task, so that no task can be fabricated unseen)
DEFAULT_MIN_SEEDS_PER_TASK = 1
#: the ledger format this version writes (format 1: no ``seed_choice`` nor ``records``)
LINE_FORMAT = 2
#: how a line's seeds were picked, and which of those count towards a rank
SEED_CHOICES = ("drawn", "all", "chosen", "unrecorded")
COUNTED_CHOICES = frozenset({"drawn", "all", "unrecorded"})
#: the key of a line that records a motor-remap audit (``leaderboard/audit.py``), holding
#: its verdict; such a line is no re-run (:func:`standing` skips it, :func:`audit_verdict`
#: reads it)
AUDIT_KEY = "motor_audit"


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


def record_digest(record_bytes: bytes) -> str:
    """The SHA-256 of one seed's records as the runner stores them
    (:func:`hgrail_bench.leaderboard.replicate.raw_bytes`)."""
    return hashlib.sha256(record_bytes).hexdigest()


def trusted_lines(submissions_dir: Path, ledger: Path | None = None) -> list[dict[str, Any]]:
    """The ledger's lines that count: those signed by a verifier listed in the
    ``verifiers.json`` beside ``submissions_dir`` (each with the signer's name added).

    :param ledger: the ledger to read (default: ``ledger.jsonl`` in ``submissions_dir``).
    """
    lines = read_ledger(ledger if ledger is not None else ledger_path(submissions_dir))
    return signed_lines(lines, read_verifiers(verifiers_path(submissions_dir)))


@dataclass
class Standing:
    """What the ledger says of one file: the seeds that re-ran (by protocol or task) in lines
    that count, the lines that passed, and the first failure, if any (a failed re-run is
    conclusive: of the file, or of a seed's records that the file carries)."""

    seeds: dict[str, set[int]] = field(default_factory=dict)
    passed: list[dict[str, Any]] = field(default_factory=list)
    failure: dict[str, Any] | None = None

    def fewest_seeds(self, parts: Sequence[str]) -> int:
        """The fewest seeds re-run over ``parts`` (the protocol, or every task of a suite)."""
        return min((len(self.seeds.get(part, ())) for part in parts), default=0)

    @property
    def latest(self) -> dict[str, Any] | None:
        return self.passed[-1] if self.passed else None


def _failed_record(line: Mapping[str, Any]) -> str | None:
    failed = line.get("failed_seed")
    digest = failed.get("digest") if isinstance(failed, Mapping) else None
    return str(digest) if digest is not None else None  # none: only the file was at fault


def _record_digests(line: Mapping[str, Any]) -> set[str]:
    """The SHA-256s of the records a line names (``records``: part, then seed, to digest)."""
    by_part = line.get("records")
    if not isinstance(by_part, Mapping):
        return set()
    return {
        str(d) for seeds in by_part.values() if isinstance(seeds, Mapping) for d in seeds.values()
    }


def standing(
    lines: Sequence[Mapping[str, Any]], digest: str, records: Collection[str] = ()
) -> Standing:
    """The ledger's verdict on the file whose SHA-256 is ``digest`` and whose seeds' records
    have the SHA-256s ``records`` (:func:`record_digest`), from lines that count
    (:func:`trusted_lines`). Seeds of a ``chosen`` line do not count towards a rank; its
    failure, like any, does."""
    found = Standing()
    carried = set(records)
    for line in lines:
        if AUDIT_KEY in line:  # an audit's line: its verdict is audit_verdict's
            continue
        condemned = _failed_record(line)
        if not line.get("passed") and condemned is not None and condemned in carried:
            found.failure = found.failure or dict(line)
            continue
        if line.get("sha256") != digest:
            continue
        if not line.get("passed"):
            found.failure = found.failure or dict(line)
            continue
        found.passed.append(dict(line))
        if line.get("seed_choice", "unrecorded") not in COUNTED_CHOICES:
            continue
        for part, seeds in (line.get("seeds") or {}).items():
            found.seeds.setdefault(str(part), set()).update(int(s) for s in seeds)
    return found


def lines_about(
    lines: Sequence[Mapping[str, Any]], digest: str, records: Collection[str] = ()
) -> list[Mapping[str, Any]]:
    """The lines (re-runs and audits, passed or failed) on the file whose SHA-256 is
    ``digest`` or on any file carrying one of the records ``records``."""
    carried = set(records)
    return [
        line
        for line in lines
        if line.get("sha256") == digest or (carried and carried & _record_digests(line))
    ]


def audit_verdict(
    lines: Sequence[Mapping[str, Any]], digest: str, records: Collection[str] = ()
) -> dict[str, Any] | None:
    """The motor-remap verdict of lines that count (:func:`trusted_lines`) on the file whose
    SHA-256 is ``digest`` and whose seeds' records have the SHA-256s ``records``: an audit of
    that file or of any file carrying the same records (re-packing them draws no new remaps);
    its first failed audit, on whatever seeds (a failure is conclusive, as a failed re-run
    is), else its latest passed audit on seeds the verifier drew; ``None`` when it has none."""
    carried = set(records)
    # a relabelling audit is a diagnostic (an honest learner can fail it: docs/metrics.md),
    # never the track's verdict, whatever line carries one
    audits = [
        line
        for line in lines
        if AUDIT_KEY in line
        and isinstance(line[AUDIT_KEY], Mapping)
        and "relabels" not in line[AUDIT_KEY]
        and (line.get("sha256") == digest or carried & _record_digests(line))
    ]
    failed = [line[AUDIT_KEY] for line in audits if not line[AUDIT_KEY]["passed"]]
    passed = [
        line[AUDIT_KEY]
        for line in audits
        if line[AUDIT_KEY]["passed"] and line.get("seed_choice") in COUNTED_CHOICES
    ]
    return dict(failed[0]) if failed else (dict(passed[-1]) if passed else None)


def resign_unsigned(path: Path, key: Ed25519PrivateKey) -> int:
    """Sign every unsigned line of the ledger at ``path`` once (the migration to signed
    lines), marking its seed choice ``unrecorded`` where it has none; signed lines are kept
    as they are. The file is rewritten atomically.

    :return: how many lines were signed.
    """
    lines = read_ledger(path)
    count = 0
    out = []
    for line in lines:
        if SIGNATURE not in line:
            line = sign({**line, "seed_choice": line.get("seed_choice", "unrecorded")}, key)
            count += 1
        out.append(json.dumps(line, sort_keys=True) + "\n")
    atomic_write_text(path, "".join(out))
    return count


def add_signed_lines(submissions_dir: Path, lines_file: Path) -> int:
    """Append the lines of ``lines_file`` (what the maintainers' CI signed) to the ledger of
    ``submissions_dir``; a line not signed by a listed verifier refuses the whole file."""
    lines = read_ledger(lines_file)
    listed = read_verifiers(verifiers_path(submissions_dir))
    for number, line in enumerate(lines, start=1):
        if signer(line, listed) is None:
            raise UserError(f"{lines_file}:{number}: not signed by a listed verifier")
    for line in lines:
        append(ledger_path(submissions_dir), line)
    return len(lines)
