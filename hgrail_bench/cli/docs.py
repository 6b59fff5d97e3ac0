"""``docs``: regenerate the results tables of README.md and docs/ from the records."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .common import Subcommands


def cmd_docs(args: argparse.Namespace) -> None:
    from ..leaderboard.results_docs import regenerate

    written = regenerate(
        Path(args.root),
        Path(args.submissions),
        check=args.check,
        cached=args.cached,
        progress=lambda line: print(line, file=sys.stderr, flush=True),
    )
    if args.check:
        print("every results table matches the records")
    else:
        print(f"wrote {', '.join(written)}" if written else "every results table was up to date")


def add_docs(sub: Subcommands) -> None:
    p = sub.add_parser(
        "docs",
        help="regenerate the results tables of README.md and docs/ from the submissions",
        description="Re-score every submission from its raw records into "
        "docs/results/figures.json and rewrite every <!-- results:... --> block of README.md "
        "and docs/*.md (hgrail_bench/leaderboard/results_docs.py describes the blocks).",
    )
    p.add_argument(
        "--submissions",
        default="leaderboard/submissions",
        help="folder of submissions (default: %(default)s)",
    )
    p.add_argument("--root", default=".", help="the repository root (default: %(default)s)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument(
        "--cached",
        action="store_true",
        help="rewrite the tables from docs/results/figures.json, without re-scoring (refused "
        "when a submission changed since)",
    )
    mode.add_argument(
        "--check",
        action="store_true",
        help="write nothing; fail when a submission changed since figures.json or a table "
        "differs from what it regenerates to",
    )
    p.set_defaults(func=cmd_docs)
