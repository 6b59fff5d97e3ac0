"""The verifier that no submission can influence (issue 43): ledger lines count only when
signed by a listed verifier, chosen seeds rank nothing, a built-in's declarations are the
registry's whatever a line says, a failed seed condemns its records in any file, a re-run
resolves only the verified system, a crash is a failed line, and ``verify-pr`` refuses a pull
request that edits what only the maintainers write."""

from __future__ import annotations

import gzip
import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from test_leaderboard import mark_verified, official, real_submission  # noqa: F401
from test_report import fake_run, tiny_config
from verifier_support import trust_test_verifier

from hgrail_bench.cli.leaderboard import _line_standing
from hgrail_bench.cli.main import main
from hgrail_bench.errors import UserError
from hgrail_bench.leaderboard import ledger, signing, submissions
from hgrail_bench.leaderboard.replicate import TRANSFER_PREFIX, Divergence
from hgrail_bench.leaderboard.submissions import DEFAULT_SUBMISSIONS_DIR, build, submit, verify


def _board(tmp_path: Path) -> Path:
    folder = tmp_path / "board" / "submissions"
    folder.mkdir(parents=True)
    return folder


def _line(path: Path, seeds: int = 3, **extra: Any) -> dict[str, Any]:
    raw = gzip.decompress(path.read_bytes()) if path.suffix == ".gz" else path.read_bytes()
    return {
        "sha256": ledger.file_digest(path),
        "passed": True,
        "when": "2026-01-01T00:00:00",
        "seed_choice": "drawn",
        "seeds": {json.loads(raw)["protocol"]: list(range(seeds))},
        **extra,
    }


def _status(folder: Path, official_dir: Path) -> list[str]:
    built = build(folder, folder.parent / "README.md", official_dir, min_seeds=1)
    return [e["verification"]["status"] for e in built.entries]


def test_only_lines_signed_by_a_listed_verifier_rank(
    tmp_path: Path,
    official: Path,  # noqa: F811
) -> None:
    """A hand-written line, a line signed by a key nobody listed, and a signed line edited
    afterwards (one field, or one added) rank nothing; the same line signed by a listed
    verifier ranks."""
    folder = _board(tmp_path)
    run = fake_run(tmp_path / "run", tiny_config())
    entry = submit(run, "random", folder / "uniform.json", "Uniform", official)
    listed = signing.load_private_key()
    assert listed is not None
    trust_test_verifier(folder)
    out = ledger.ledger_path(folder)
    stranger = Ed25519PrivateKey.generate()

    ledger.append(out, _line(entry))
    ledger.append(out, signing.sign(_line(entry), stranger))
    edited = signing.sign(_line(entry, seeds=1), listed)
    edited["seeds"] = {"exp1": [0, 1, 2]}
    ledger.append(out, edited)
    added = signing.sign(_line(entry, seeds=1), listed)
    ledger.append(out, {**added, "verifier": "anyone"})
    assert _status(folder, official) == ["not verified: no line signed by a listed verifier"]

    ledger.append(out, signing.sign(_line(entry), listed))
    assert _status(folder, official) == ["verified"]


def test_a_pull_request_cannot_list_its_own_key_without_the_file_changing(
    tmp_path: Path,
    official: Path,  # noqa: F811
) -> None:
    """The keys are the committed ``verifiers.json``: a line counts against it alone (the
    verify-pr test shows that a pull request editing it is refused)."""
    folder = _board(tmp_path)
    run = fake_run(tmp_path / "run", tiny_config())
    entry = submit(run, "random", folder / "uniform.json", "Uniform", official)
    own = Ed25519PrivateKey.generate()
    ledger.append(ledger.ledger_path(folder), signing.sign(_line(entry), own))
    assert _status(folder, official) == ["not verified: no line signed by a listed verifier"]
    signing.add_verifier(folder.parent / "verifiers.json", signing.entry_of(own.public_key(), "x"))
    assert _status(folder, official) == ["verified"]


def test_chosen_seeds_rank_nothing_and_say_so(
    real_submission: tuple[Path, Path],  # noqa: F811
) -> None:
    """``verify --seeds`` is a submitter's own check: its signed line says ``chosen`` and
    does not count towards a rank; drawn seeds do."""
    path, official_dir = real_submission
    trust_test_verifier(path.parent)
    verify(path, official_dir, seeds=[0, 2])
    assert "the seeds were chosen (--seeds), so it ranks nothing" in _line_standing([0, 2])
    (line,) = ledger.read_ledger(ledger.ledger_path(path.parent))
    assert line["seed_choice"] == "chosen" and line["passed"] and signing.SIGNATURE in line
    board = path.parent / "board.md"
    entry = build(path.parent, board, official_dir, min_seeds=1).entries[0]
    assert not entry["verified"]
    verify(path, official_dir, rerun=3)
    line = ledger.read_ledger(ledger.ledger_path(path.parent))[-1]
    assert line["seed_choice"] == "all"
    assert build(path.parent, board, official_dir).entries[0]["verified"]


def test_no_line_overrides_what_the_registry_declares(tmp_path: Path) -> None:
    """A signed line that says the oracle declares nothing privileged, and names another
    source, leaves it in the privileged table with the built-in's source."""
    folder = _board(tmp_path)
    path = folder / "reference-exp1_oracle.json.gz"
    shutil.copy(DEFAULT_SUBMISSIONS_DIR / path.name, path)
    data = json.loads(gzip.decompress(path.read_bytes()))
    key = signing.load_private_key()
    assert key is not None
    trust_test_verifier(folder)
    lie = _line(
        path,
        seeds=data["config"]["seeds"],
        declared={"privileged": [], "perception": "paper", "scripted_motion": False},
        source={"origin": "entry point", "distribution": "evil", "version": "9"},
    )
    ledger.append(ledger.ledger_path(folder), signing.sign(lie, key))
    (entry,) = build(folder, folder.parent / "README.md").entries
    assert entry["verified"] and entry["privileged"] and entry["code_label"] == "built-in"
    assert entry["scripted_motion"] is True


def test_a_failed_seed_condemns_its_records_in_any_file(
    real_submission: tuple[Path, Path],  # noqa: F811
) -> None:
    """Renaming the entry (a new file, a new SHA-256) does not restart the lottery: the
    records of the seed that failed are refused wherever they appear."""
    path, official_dir = real_submission
    trust_test_verifier(path.parent)

    def forge(data: dict[str, Any]) -> None:
        for run in data["runs"]:
            last = run["evals"][-1]
            last.update(task=[1.0] * len(last["task"]), task_competence=1.0)

    data = json.loads(path.read_text())
    forge(data)
    path.write_text(json.dumps(data))
    with pytest.raises(UserError, match="does not replicate"):
        verify(path, official_dir, rerun=1)
    (failed,) = ledger.read_ledger(ledger.ledger_path(path.parent))
    assert failed["failed_seed"]["digest"] and signing.SIGNATURE in failed

    renamed = path.parent / "renamed.json"
    data["name"] = "Another name"
    renamed.write_text(json.dumps(data))
    path.unlink()
    mark_verified(path.parent, renamed, seeds=3)
    (entry,) = build(path.parent, path.parent / "board.md", official_dir).entries
    assert not entry["verified"]
    assert "carries the records of seed" in entry["verification"]["status"]


def test_a_failed_transfer_condemns_only_its_file(
    real_submission: tuple[Path, Path],  # noqa: F811
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A transfer block is what a file adds to its records (anyone may attach a wrong one to
    another's records): when only it fails, the failed line condemns that file, not the
    records that another file carries."""
    path, official_dir = real_submission
    trust_test_verifier(path.parent)
    rival = path.parent / "rival.json"  # the same records in another file
    rival.write_text(json.dumps({**json.loads(path.read_text()), "name": "Rival"}))
    real = submissions.replication_problem

    def transfer_differs(*args: Any, **kwargs: Any) -> Any:
        _, comparison = real(*args, **kwargs)
        return Divergence(f"{TRANSFER_PREFIX}task.0", "outcome", 0.0, 1.0), comparison

    monkeypatch.setattr(submissions, "replication_problem", transfer_differs)
    with pytest.raises(UserError, match="does not replicate"):
        verify(path, official_dir, rerun=1)
    (failed,) = ledger.read_ledger(ledger.ledger_path(path.parent))
    assert "digest" not in failed["failed_seed"]
    mark_verified(path.parent, rival, seeds=3)
    path.unlink()  # the rival's file alone, its records the same
    (entry,) = build(path.parent, path.parent / "b.md", official_dir).entries
    assert entry["verified"], entry["verification"]


def test_a_passenger_system_is_never_resolved(
    real_submission: tuple[Path, Path],  # noqa: F811
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A config that lists a second system beside the verified one (an import path whose
    module writes a file when imported) re-runs the verified one alone."""
    path, official_dir = real_submission
    marker = tmp_path / "imported"
    package = tmp_path / "passenger_pkg"
    package.mkdir()
    (package / "__init__.py").write_text(f"open({str(marker)!r}, 'w').write('ran')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    data = json.loads(path.read_text())
    data["config"]["systems"]["passenger"] = {"type": "passenger_pkg:Agent"}
    # the hash is of the config as recorded: recompute it as the runner would
    from hgrail_bench.harness.config import parse_config

    data["config_hash"] = parse_config(data["config"], resolve_systems=False).config_hash()
    for run in data["runs"]:
        run["config_hash"] = data["config_hash"]
    path.write_text(json.dumps(data))
    verify(path, official_dir, rerun=1)
    assert not marker.exists()


def test_a_crash_in_a_rerun_is_a_failed_line_and_one_line(
    real_submission: tuple[Path, Path],  # noqa: F811
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    path, official_dir = real_submission
    from hgrail_bench.leaderboard import submissions

    def crash(*args: Any, **kwargs: Any) -> Any:
        raise RuntimeError("boom\nsecond line")

    monkeypatch.setattr(submissions, "replication_problem", crash)
    with pytest.raises(UserError) as refused:
        verify(path, official_dir, rerun=1)
    assert "\n" not in str(refused.value) and "crashed (RuntimeError: boom)" in str(refused.value)
    (line,) = ledger.read_ledger(ledger.ledger_path(path.parent))
    assert not line["passed"] and line["failed_seed"]["seed"] in (0, 1, 2)


def test_keygen_never_writes_a_key_inside_a_checkout(tmp_path: Path) -> None:
    (tmp_path / "repo" / ".git").mkdir(parents=True)
    with pytest.raises(UserError, match="inside a git checkout"):
        signing.generate_key(tmp_path / "repo" / "keys" / "k.pem", "x")
    entry = signing.generate_key(tmp_path / "outside" / "k.pem", "x")
    assert (tmp_path / "outside" / "k.pem").stat().st_mode & 0o077 == 0
    assert len(entry["key_id"]) == 16


def _git(repo: Path, *args: str) -> str:
    done = subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


@pytest.fixture
def pr_repo(
    tmp_path: Path,
    real_submission: tuple[Path, Path],  # noqa: F811
) -> tuple[Path, Path]:
    """A throw-away repository: the official configs, a submission already verified, an
    empty ledger and the test key listed; and the honest submission to add."""
    path, official_dir = real_submission
    repo = tmp_path / "repo"
    folder = repo / "leaderboard" / "submissions"
    folder.mkdir(parents=True)
    shutil.copytree(official_dir, repo / "configs")
    shutil.copy(path, folder / "old.json")
    (folder / "ledger.jsonl").write_text("")
    trust_test_verifier(folder)
    _git(repo, "init", "-q", "-b", "main")
    _git(repo, "-c", "user.email=a@b", "-c", "user.name=a", "add", "-A")
    _git(repo, "-c", "user.email=a@b", "-c", "user.name=a", "commit", "-q", "-m", "base")
    return repo, path


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def _pull_request(repo: Path, change: Any) -> tuple[str, str]:
    base = _git(repo, "rev-parse", "HEAD")
    _git(repo, "checkout", "-q", "-b", f"pr-{len(_git(repo, 'branch').split())}")
    change(repo)
    _git(repo, "-c", "user.email=a@b", "-c", "user.name=a", "add", "-A")
    _git(repo, "-c", "user.email=a@b", "-c", "user.name=a", "commit", "-q", "-m", "pr")
    head = _git(repo, "rev-parse", "HEAD")
    _git(repo, "checkout", "-q", "main")
    return base, head


def test_verify_pr_reruns_every_seed_of_a_good_pull_request(
    pr_repo: tuple[Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    repo, honest = pr_repo
    folder = repo / "leaderboard" / "submissions"
    base, head = _pull_request(repo, lambda r: shutil.copy(honest, folder / "new.json"))
    main(["verify-pr", base, head, "--repo", str(repo)])
    assert "verified: new.json (every seed re-run" in capsys.readouterr().out
    line, audited = ledger.trusted_lines(folder)  # the re-run's line, then the audit's
    assert line["passed"] and line["seed_choice"] == "all" and line["seeds"]["exp1"] == [0, 1, 2]
    assert audited["seed_choice"] == "drawn" and ledger.AUDIT_KEY in audited
    assert ledger.audit_verdict([audited], line["sha256"]) == audited[ledger.AUDIT_KEY]
    assert not (folder / "new.json").exists()  # the pull request's file was read, not checked out


@pytest.mark.parametrize(
    ("what", "edit"),
    [
        ("ledger.jsonl", lambda f: (f / "ledger.jsonl").write_text('{"sha256": "x"}\n')),
        ("old.json", lambda f: (f / "old.json").write_text("{}")),
        ("old.json", lambda f: (f / "old.json").unlink()),
        ("verifiers.json", lambda f: (f.parent / "verifiers.json").write_text("{}")),
        ("exp1.yaml", lambda f: (f.parents[1] / "configs" / "exp1.yaml").write_text("x: 1")),
        ("verify-pr.sh", lambda f: _write(f.parents[1] / ".github" / "verify-pr.sh", "exit 0")),
        (".gitattributes", lambda f: _write(f.parents[1] / ".gitattributes", "*.gz text\n")),
        ("Verifiers.json", lambda f: _write(f.parent / "Verifiers.json", "{}")),
        ("OLD.json", lambda f: _write(f / "OLD.json", "{}")),
        ("README.md", lambda f: (f / "README.md").symlink_to("/etc/passwd")),
        ("evil.py", lambda f: _write(f.parents[1] / "hgrail_bench" / "evil.py", "")),
    ],
    ids=[
        "ledger edit",
        "edited entry",
        "removed entry",
        "own key",
        "official config",
        "the CI's script",
        "gitattributes",
        "keys by case",
        "an entry by case",
        "a link",
        "code",
    ],
)
def test_verify_pr_refuses_what_only_the_maintainers_write(
    pr_repo: tuple[Path, Path], what: str, edit: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    repo, honest = pr_repo
    folder = repo / "leaderboard" / "submissions"

    def change(r: Path) -> None:
        shutil.copy(honest, folder / "new.json")
        edit(folder)

    base, head = _pull_request(repo, change)
    assert main(["verify-pr", base, head, "--repo", str(repo)]) == 2
    out = capsys.readouterr().out
    assert "refused: " in out and what in out
    assert ledger.read_ledger(folder / "ledger.jsonl") == []  # nothing re-run, nothing written


def test_the_ci_job_runs_the_base_code_and_reads_the_pull_request_as_data() -> None:
    """The workflow that holds the key checks out the base, never the pull request's commit
    (which it fetches as data for verify-pr), and calls verify-pr."""
    root = Path(__file__).resolve().parents[1]
    workflow = (root / ".github" / "workflows" / "verify-pr.yml").read_text()
    assert "pull_request_target:" in workflow
    assert "ref: ${{ github.event.pull_request.base.sha }}" in workflow
    assert "ref: ${{ github.event.pull_request.head" not in workflow
    assert "persist-credentials: false" in workflow
    script = (root / ".github" / "verify-pr.sh").read_text()
    assert 'hgrail-bench verify-pr "$base" "$head"' in script


def test_an_entry_point_reruns_only_from_the_distribution_it_ran() -> None:
    """Another package registering the same system name does not answer for a submission
    (its failure would condemn the submission's records): the re-run is refused, no line."""
    entry = {
        "type": "novelty",
        "source": {"origin": "entry point", "distribution": "impostor", "version": "9"},
    }
    with pytest.raises(UserError, match="install novelty-agent to re-run it"):
        submissions._refuse_another_distribution(
            Path("x.json"), entry, {"code": {"distribution": "novelty-agent"}}
        )
    same = {**entry, "source": {**entry["source"], "distribution": "Novelty_Agent"}}
    submissions._refuse_another_distribution(
        Path("x.json"), same, {"code": {"distribution": "novelty-agent"}}
    )
