"""The ``results:audit`` block: ``hgrail-bench audit FILES --json``'s file, the motor-remap
audit of each entry.
"""

from __future__ import annotations

from pathlib import Path

from ..audit import audit_table
from .parse import Block, json_file


def audit_block(block: Block, root: Path) -> list[str]:
    """The table of a ``results:audit`` block: ``hgrail-bench audit --json``'s file
    (``file=``), one row per audited entry (:func:`~hgrail_bench.leaderboard.audit.audit_table`)."""
    return audit_table(json_file(block, root)["entries"])
