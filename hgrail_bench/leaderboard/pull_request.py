"""The maintainers' verification of a pull request (``hgrail-bench verify-pr BASE HEAD``): the
CI of a pull request runs it with the base's code, never the pull request's.

It reads what the pull request changes between the two commits with git (the files of HEAD
are read as data with ``git cat-file``: nothing of the pull request is checked out or run
outside the sandbox), refuses a pull request that does anything but add submission files
(the ledger, the verifiers' keys, the official configs and suites, a submission already
there, the CI's own code are the maintainers'), re-runs **every seed** of each submission it
adds (a suite: every task and seed), audits it under motor remaps, and appends the signed
lines to the ledger itself. ``docs/trust.md`` gives the maintainers' flow.
"""

from __future__ import annotations

import re
import subprocess
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import UserError
from .audit import AUDIT_SEEDS
from .ledger import LEDGER_NAME
from .schema import OFFICIAL, OFFICIAL_SUITES, SubmissionError
from .signing import VERIFIERS_NAME, load_private_key
from .submissions import verify

#: where the submissions live in the repository
SUBMISSIONS = "leaderboard/submissions"
#: the most bytes of one added submission read from git (its decompressed size is capped
#: again when it is read)
MAX_BLOB_BYTES = 64 << 20
KEY_HINT = (
    "set $HGRAIL_BENCH_VERIFIER_KEY (the CI's secret) or make one with "
    "`hgrail-bench verifier keygen` and list it in leaderboard/verifiers.json"
)
#: ``--rerun`` of every seed
EVERY_SEED = 10**9


def protected_paths() -> set[str]:
    """What only the maintainers write: the ledger, the verifiers' keys, and the official
    configs and suites the entries are scored under (named in a refusal's reason; a pull
    request may change nothing but add submissions anyway, :func:`refusals`)."""
    official = {f"configs/{name}" for name in (*OFFICIAL.values(), *OFFICIAL_SUITES.values())}
    return {f"{SUBMISSIONS}/{LEDGER_NAME}", f"leaderboard/{VERIFIERS_NAME}", *official}


#: the name of a submission a pull request may add (no case or character tricks: a name is
#: compared case-folded with the tree's, so no file system can take it for another)
SUBMISSION_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,150}\.json(\.gz)?")


@dataclass(frozen=True)
class Change:
    """One path a pull request changes: git's status letter (``A``, ``M``, ``D``, ``T``;
    renames and copies are split into a delete and an add) and its mode in HEAD."""

    status: str
    path: str
    mode: str


@dataclass
class Review:
    """What :func:`verify_pr` found: the refusals (any refuses the pull request), and the
    submissions it added, each with its result."""

    refused: list[str] = field(default_factory=list)
    verified: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return not self.refused and not self.failed and bool(self.verified)


def _git(repo: Path, *args: str) -> bytes:
    try:
        done = subprocess.run(["git", "-C", str(repo), *args], capture_output=True, check=True)
    except FileNotFoundError:
        raise UserError("git is not installed: verify-pr reads the pull request with git") from None
    except subprocess.CalledProcessError as error:
        first = (error.stderr.decode(errors="replace").strip().splitlines() or [""])[0]
        raise UserError(f"git {' '.join(args[:2])} failed in {repo}: {first}") from None
    return done.stdout


def changes(repo: Path, base: str, head: str) -> list[Change]:
    """The paths HEAD changes against its merge base with BASE (what the pull request adds)."""
    out = _git(repo, "diff", "--raw", "-z", "--no-renames", f"{base}...{head}").split(b"\0")
    found = []
    for meta, path in zip(out[0::2], out[1::2], strict=False):
        fields = meta.decode().split()
        if len(fields) < 5:
            continue
        found.append(Change(fields[4][0], path.decode(errors="replace"), fields[1]))
    return found


def refusals(found: Sequence[Change], existing: Sequence[str] = ()) -> list[str]:
    """Why the pull request may not land as it is, one line per path: a submission pull
    request only adds regular files ``leaderboard/submissions/NAME.json[.gz]``, whose names
    (case-folded) are no path already in the tree (``existing``) nor each other's. Anything
    else (the workflow, its script, the package's code, ``.gitattributes``, a README, the
    ledger, the keys, a config, an existing submission) is refused: what the base's CI runs
    and trusts is the maintainers' alone."""
    protected = protected_paths()
    taken = {path.casefold() for path in existing}
    why = []
    for change in found:
        path = change.path
        if path in protected or path.casefold() in {p.casefold() for p in protected}:
            why.append(f"{path}: only the maintainers' CI writes it (the pull request edits it)")
        elif change.status != "A":
            why.append(f"{path}: a pull request only adds submissions ({change.status})")
        elif not _is_submission(path):
            why.append(f"{path}: a pull request only adds {SUBMISSIONS}/NAME.json[.gz]")
        elif change.mode != "100644":
            why.append(f"{path}: not a regular file (git mode {change.mode})")
        elif path.casefold() in taken:
            why.append(f"{path}: its name, case aside, is already taken")
        taken.add(path.casefold())
    return why


def _is_submission(path: str) -> bool:
    name = path.removeprefix(f"{SUBMISSIONS}/")
    return path.startswith(f"{SUBMISSIONS}/") and SUBMISSION_NAME.fullmatch(name) is not None


def _merge_base(repo: Path, base: str, head: str) -> str:
    return _git(repo, "merge-base", base, head).decode().strip()


def tree_paths(repo: Path, commit: str) -> list[str]:
    """Every file path of ``commit``'s tree."""
    out = _git(repo, "ls-tree", "-r", "-z", "--name-only", commit).split(b"\0")
    return [path.decode(errors="replace") for path in out if path]


def _blob(repo: Path, head: str, path: str) -> bytes:
    size = int(_git(repo, "cat-file", "-s", f"{head}:{path}").decode().strip())
    if size > MAX_BLOB_BYTES:
        raise UserError(f"{path}: {size} bytes, over the {MAX_BLOB_BYTES} a submission may have")
    return _git(repo, "cat-file", "blob", f"{head}:{path}")


def verify_pr(
    repo: Path,
    base: str,
    head: str,
    ledger: Path | None = None,
    progress: Callable[[str], None] | None = None,
    seed_budget_s: float | None = None,
) -> Review:
    """Review the pull request ``base...head`` of ``repo``: refuse what it may not change,
    then re-run every seed of every submission it adds, and audit it under motor remaps
    (``leaderboard/audit.py``), into ``ledger`` (default: the
    repository's ``leaderboard/submissions/ledger.jsonl``), each line signed by this
    verifier's key (:func:`hgrail_bench.leaderboard.submissions.verify`), under the official
    configs of the base's ``configs/``; a built-in seed gets ``seed_budget_s`` wall seconds
    (its protocol's budget when ``None``: ``leaderboard/budget.py``).
    """
    review = Review()
    if load_private_key() is None:  # lines it cannot sign would rank nothing
        raise UserError(f"no verifier key here: {KEY_HINT}")
    found = changes(repo, base, head)
    review.refused = refusals(found, tree_paths(repo, _merge_base(repo, base, head)))
    added = [c.path for c in found if c.status == "A" and _is_submission(c.path)]
    if review.refused or not added:
        if not added and not review.refused:
            review.refused.append("the pull request adds no submission")
        return review
    out = ledger if ledger is not None else repo / SUBMISSIONS / LEDGER_NAME
    with tempfile.TemporaryDirectory(prefix="hgrail-pr-") as folder:
        for path in added:
            name = Path(path).name
            # the file is read as data, in a folder of its own beside no other submission
            local = Path(folder) / name
            local.write_bytes(_blob(repo, head, path))
            if progress is not None:
                progress(f"{name}: re-running every seed")
            try:
                # every seed re-run, then the motor-remap audit on drawn seeds (its verdict
                # signed too: an outside system ranks in learnt skills only after a pass)
                verify(
                    local,
                    repo / "configs",
                    rerun=EVERY_SEED,
                    ledger=out,
                    audit=AUDIT_SEEDS,
                    seed_budget_s=seed_budget_s,
                )
            except SubmissionError as error:
                review.failed.append(f"{name}: {str(error).removeprefix(f'{local}: ')}")
                continue
            review.verified.append(name)
    return review
