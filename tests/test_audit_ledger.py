"""The motor-remap audit's verdict in the ledger: ``hgrail-bench audit`` checks a submission
as ``verify`` does and signs its verdict into a line of its own (a module apart from
``test_audit.py``, whose agents a sandbox imports without the tests' helpers)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from test_leaderboard import real_submission  # noqa: F401
from verifier_support import trust_test_verifier

from hgrail_bench.cli.main import main
from hgrail_bench.leaderboard import ledger
from hgrail_bench.leaderboard import schema as leaderboard_schema


def test_the_audit_command_signs_its_verdict_into_the_ledger(
    real_submission: tuple[Path, Path],  # noqa: F811
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """``audit FILE`` checks the file as ``verify`` does, re-runs drawn seeds under drawn
    remaps and appends a signed line of its own: it counts (``ledger.audit_verdict``) and is
    no re-run (``ledger.standing`` skips it); ``--rescore`` judges the stored audit again."""
    path, official_dir = real_submission
    monkeypatch.setattr(leaderboard_schema, "DEFAULT_OFFICIAL_DIR", official_dir)
    trust_test_verifier(path.parent)
    out = tmp_path / "audit.json"
    assert main(["audit", str(path), "--count", "2", "--json", str(out), "--table"]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert sum(": seed " in line for line in printed) == 2
    assert printed[-1].startswith("| real / hgrail |")
    stored = json.loads(out.read_text())["entries"][path.name]
    lines = ledger.trusted_lines(path.parent)
    (line,) = lines
    assert line["seed_choice"] == "drawn" and line[ledger.AUDIT_KEY] == stored
    assert ledger.audit_verdict(lines, ledger.file_digest(path)) == stored
    assert ledger.standing(lines, ledger.file_digest(path)).passed == []  # not a re-run
    assert main(["audit", str(path), "--rescore", "--json", str(out)]) == 0
    verdict = "passes" if stored["passed"] else "fails"
    assert capsys.readouterr().out.splitlines() == [f"{path.name}: {verdict}: {stored['reason']}"]
    assert main(["audit", str(path), "--rescore"]) == 2  # nothing stored to judge
