"""The compute table: each re-run's cost is measured by the verifier and signed into its
ledger line; the ``results:compute`` block reads only signed, passed lines."""

from __future__ import annotations

import json
from pathlib import Path

from test_leaderboard import real_submission  # noqa: F401
from verifier_support import trust_test_verifier

from hgrail_bench.leaderboard import ledger
from hgrail_bench.leaderboard.blocks.parse import blocks
from hgrail_bench.leaderboard.results_docs import FILE_KINDS
from hgrail_bench.leaderboard.submissions import verify


def _table(root: Path, folder: Path) -> list[str]:
    page = root / "page.md"
    page.write_text(f"<!-- results:compute dir={folder.relative_to(root)} -->\n<!-- /results -->\n")
    (block,) = blocks(page, page.read_text())
    return FILE_KINDS["compute"](block, root)


def test_a_rerun_signs_its_cost_and_the_table_reads_it(
    real_submission: tuple[Path, Path],  # noqa: F811
    tmp_path: Path,
) -> None:
    path, official_dir = real_submission
    verify(path, official_dir, rerun=2)
    (line,) = ledger.read_ledger(ledger.ledger_path(path.parent))
    cost = line["compute"]
    assert cost["seeds"] == 2 and cost["cpu_s"] > 0 and cost["wall_s"] > 0
    assert "signature" in line  # the cost is part of what the verifier signs
    trust_test_verifier(path.parent)
    table = _table(tmp_path, path.parent)
    (row,) = [r for r in table if r.startswith("| Real |")]
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1:4] == ["hgrail", "3", "2"]  # 3 seeds held, 2 re-run
    assert table[-1] == "1 of 1 verified files timed; 0 not re-run since."


def test_an_unsigned_or_edited_cost_is_not_in_the_table(
    real_submission: tuple[Path, Path],  # noqa: F811
    tmp_path: Path,
) -> None:
    path, official_dir = real_submission
    verify(path, official_dir, rerun=1)
    trust_test_verifier(path.parent)
    ledger_file = ledger.ledger_path(path.parent)
    (line,) = ledger.read_ledger(ledger_file)
    line["compute"]["cpu_s"] = 0.001  # a cheaper-looking entry, after signing
    ledger_file.write_text(json.dumps(line) + "\n")
    table = _table(tmp_path, path.parent)
    assert not [r for r in table if r.startswith("| Real |")]
    assert table[-1] == "0 of 0 verified files timed; 0 not re-run since."


def test_a_sandboxed_agents_cpu_is_not_shown_as_measured(tmp_path: Path) -> None:
    """The verifier's accounts never see a sandboxed agent's CPU time: such a line's CPU
    cells say so rather than show the parent's share."""
    from hgrail_bench.leaderboard import signing

    folder = tmp_path / "board" / "submissions"
    folder.mkdir(parents=True)
    trust_test_verifier(folder)
    key = signing.load_private_key()
    assert key is not None
    (folder / "outside.json").write_text("{}")  # the table reads only its SHA-256
    line = {
        "file": "outside.json",
        "sha256": ledger.file_digest(folder / "outside.json"),
        "name": "Outside",
        "system": "mine",
        "passed": True,
        "records": {"exp1": {"0": "d", "1": "e"}},
        "cpu": {"family": "AuthenticAMD family 25", "simd": ["avx2"]},
        "compute": {"wall_s": 20.0, "cpu_s": 1.0, "seeds": 2, "agent_cpu_counted": False},
    }
    ledger.append(ledger.ledger_path(folder), signing.sign(line, key))
    (row,) = [r for r in _table(tmp_path, folder) if r.startswith("| Outside |")]
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[4:7] == ["not counted (sandboxed)", "10", "-"]


def test_a_cost_that_is_not_a_finite_count_is_a_malformed_line() -> None:
    from hgrail_bench.leaderboard.ledger_shape import line_problem

    good = {"wall_s": 1.0, "cpu_s": 1.0, "seeds": 1}
    assert line_problem({"compute": good}) is None
    for bad in ({"seeds": 0}, {"cpu_s": float("inf")}, {"wall_s": -1.0}, {"seeds": 1.5}):
        assert line_problem({"compute": {**good, **bad}}) is not None


def test_a_row_follows_the_content_not_the_file_name(
    real_submission: tuple[Path, Path],  # noqa: F811
    tmp_path: Path,
) -> None:
    """The table keys a row by the SHA-256 its line signs: other content written under a
    timed file's name shows none of its figures (before, the row was the file name's), and
    the same content under another name keeps them."""
    path, official_dir = real_submission
    verify(path, official_dir, rerun=1)
    trust_test_verifier(path.parent)
    honest = path.read_bytes()
    other = json.loads(honest)
    other["name"] = "Impostor"  # any other bytes: e.g. fabricated records under the name
    path.write_text(json.dumps(other))
    table = _table(tmp_path, path.parent)
    assert not [r for r in table[2:] if r.startswith("|")]
    assert table[-1] == "0 of 0 verified files timed; 0 not re-run since."
    path.unlink()
    (path.parent / "renamed.json").write_bytes(honest)
    table = _table(tmp_path, path.parent)
    assert [r for r in table if r.startswith("| Real |")]
    assert table[-1] == "1 of 1 verified files timed; 0 not re-run since."
