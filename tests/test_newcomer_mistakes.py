"""What a newcomer gets wrong (issue 44), one small test each: every mistake ends in one line
on stderr and exit code 2, never a traceback or a silently wrong number, and whatever was
finished before it is kept."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

from hgrail_bench.agents import registry
from hgrail_bench.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
SUBMISSIONS = ROOT / "leaderboard" / "submissions"


def one_line_error(capsys: pytest.CaptureFixture[str], code: int) -> str:
    """The single stderr line of a refused command (asserting exit code 2 and no traceback)."""
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    return lines[0]


# -- the plain install (no torchrl extra) ---------------------------------------------------


def test_declarations_table_is_the_classes() -> None:
    """The registry's static declarations (read where an extra is missing) are the classes'."""
    for name in registry.TARGETS:
        if registry.missing_extra(name):
            continue  # cannot be imported here; its entry is checked where the extra is
        cls = registry.load(name)
        found = registry.declaration(name)
        assert found.scripted_motion == bool(cls.scripted_motion), name
        assert found.perception == cls.perception, name
        assert found.privileged == tuple(cls.privileged), name
    assert set(registry.DECLARATIONS) == set(registry.TARGETS)


def test_leaderboard_without_the_torchrl_extra(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The README's install has no tensordict: hgrail_torchrl's reference is listed with its
    numbers (from its records) and the missing extra named, not a ModuleNotFoundError."""
    for module in ("tensordict", "torchrl"):
        monkeypatch.setitem(sys.modules, module, None)  # what an absent module imports as
    folder = tmp_path / "submissions"
    folder.mkdir()
    shutil.copy(SUBMISSIONS / "reference-exp1_hgrail_torchrl.json.gz", folder)
    out = tmp_path / "README.md"
    assert main(["leaderboard", "--submissions", str(folder), "--out", str(out)]) == 0
    row = next(line for line in out.read_text().splitlines() if "hgrail\\_torchrl" in line)
    assert "needs the torchrl extra" in row and "0.89 [0.86, 0.92]" in row, row
    capsys.readouterr()
