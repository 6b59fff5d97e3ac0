"""Helpers for tests that sign ledger lines (a module of its own: ``conftest`` is not a
unique module name when the examples' tests are collected too)."""

from __future__ import annotations

from pathlib import Path


def trust_test_verifier(submissions_dir: Path) -> None:
    """List the test key in the ``verifiers.json`` of the leaderboard of ``submissions_dir``
    (beside it), so that lines signed in a test count there."""
    from hgrail_bench.leaderboard.signing import add_verifier, entry_of, load_private_key

    key = load_private_key()
    assert key is not None
    add_verifier(submissions_dir.parent / "verifiers.json", entry_of(key.public_key(), "test"))
