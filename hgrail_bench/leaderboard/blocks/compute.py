"""The ``results:compute`` block: what each entry costs, from the verifiers' own re-runs.

A signed ledger line of a passed re-run carries its cost (``compute``: wall and CPU seconds,
the seeds it re-ran) and the verifier's CPU; the entry's seed count is the number of seeds
its records carry. So the figures are measured by the maintainers on their machines, not
reported by the submitter, and an entry no verifier has re-run since the costs were recorded
says so rather than guess. A row belongs to a file of the folder by its content (the SHA-256
the line signs), never by its name: a file renamed keeps its figures, and a file replaced
under a verified file's name does not borrow them.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..ledger import file_digest, trusted_lines
from ..submissions import markdown_text, submission_files
from .parse import Block, repo_path, table_header


def _cpu_name(cpu: Mapping[str, Any]) -> str:
    simd = cpu.get("simd") or []
    widest = "AVX-512" if "avx512f" in simd else "AVX2" if "avx2" in simd else "SSE"
    return f"{cpu.get('family', '?')} ({widest})"


def _seeds_in(line: Mapping[str, Any]) -> int:
    records = line.get("records") or {}
    return sum(len(seeds) for seeds in records.values() if isinstance(seeds, Mapping))


def compute_block(block: Block, root: Path) -> list[str]:
    """The table of a ``results:compute`` block: the submissions folder's (``dir=``) files
    with a signed, passed re-run line of their very content (its SHA-256) that carries its
    cost, one row per file (its newest such line): the seeds it holds, the seeds the
    verifier re-ran, CPU and wall seconds per seed, the CPU-hours of every seed at that rate,
    and the verifier's CPU; then how many verified files have no timed line yet."""
    folder = repo_path(block, root, block.args.get("dir", "leaderboard/submissions"))
    lines = [ln for ln in trusted_lines(folder) if ln.get("passed") is True]
    newest: dict[str, Mapping[str, Any]] = {}  # by the SHA-256 the line signs
    for line in lines:
        if isinstance(line.get("compute"), Mapping) and line["compute"].get("seeds"):
            newest[str(line["sha256"])] = line  # the ledger is in time order
    passed = {str(line["sha256"]) for line in lines}
    digests = {path.name: file_digest(path) for path in submission_files(folder)}
    verified = sorted(name for name, digest in digests.items() if digest in passed)
    out = table_header(
        [
            "entry",
            "system",
            "seeds",
            "re-run",
            "CPU s per seed",
            "wall s per seed",
            "CPU-hours, every seed",
            "verifier's CPU",
            "when",
        ]
    )
    timed = [name for name in verified if digests[name] in newest]
    for name in timed:
        found = newest[digests[name]]
        cost, seeds = found["compute"], _seeds_in(found)
        per_cpu, per_wall = cost["cpu_s"] / cost["seeds"], cost["wall_s"] / cost["seeds"]
        counted = cost.get("agent_cpu_counted", True)  # a sandboxed agent's CPU is not
        row = [
            markdown_text(str(found.get("name"))),
            markdown_text(str(found.get("system"))),
            str(seeds),
            str(cost["seeds"]),
            f"{per_cpu:.0f}" if counted else "not counted (sandboxed)",
            f"{per_wall:.0f}",
            f"{per_cpu * seeds / 3600:.2f}" if counted else "-",
            markdown_text(_cpu_name(found.get("cpu") or {})),
            markdown_text(str(found.get("when", ""))[:10]),
        ]
        out.append("| " + " | ".join(row) + " |")
    untimed = len(verified) - len(timed)
    count = f"{len(timed)} of {len(verified)} verified files timed"
    out += ["", f"{count}; {untimed} not re-run since."]
    return out
