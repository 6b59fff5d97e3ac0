"""The verbs about systems: ``systems`` (what a config can name, and where each is from)
and ``check-agent`` (does a system keep the protocol's contract)."""

from __future__ import annotations

import argparse
from typing import Any

from .common import Subcommands, console


def cmd_systems(args: argparse.Namespace) -> None:
    from rich.table import Table

    from ..harness.systems import ENTRY_POINT_GROUP, available_systems

    table = Table("system", "class", "from", "distribution")
    for source in available_systems():
        table.add_row(
            source.name, source.target, source.origin, f"{source.distribution} {source.version}"
        )
    console().print(table)
    print(
        f"Any other agent class: type: 'package.module:Class' in a config; packages register "
        f"names in the entry-point group {ENTRY_POINT_GROUP!r} (see docs/byo_agent.md)."
    )


def cmd_check_agent(args: argparse.Namespace) -> None:
    from ..harness.config import apply_override
    from ..leaderboard.agent_checker import check_agent, track_report

    params: dict[str, Any] = {}
    for assignment in args.set or []:
        apply_override(params, assignment)
    if args.isolated:  # the whole check in a sandbox: the agent's code never runs here
        from ..harness.sandbox import run_command

        sets = [item for assignment in args.set or [] for item in ("--set", assignment)]
        if code := run_command(args.type, ["check-agent", args.type, *sets]):
            raise SystemExit(code)  # the sandboxed command has said why, in one line
        return
    # each line as its contract holds (the checks take a minute; a failure shows after them)
    check_agent(args.type, params, on_ok=lambda passed: print(f"ok  {passed}", flush=True))
    print(f"{args.type}: keeps every contract of the protocol")
    for line in track_report(args.type, params):  # its leaderboard track (tracks.py)
        print(line)


def add_systems(sub: Subcommands) -> None:
    p = sub.add_parser("systems", help="the systems a config can name, and where each is from")
    p.set_defaults(func=cmd_systems)


def add_check_agent(sub: Subcommands) -> None:
    p = sub.add_parser("check-agent", help="check that a system keeps the protocol's contract")
    p.add_argument("type", help="a system name or an import path 'package.module:Class'")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="a system parameter")
    p.add_argument(
        "--isolated",
        action="store_true",
        help="run the whole check in the sandbox of isolated runs (an outside system's code "
        "never runs in this process)",
    )
    p.set_defaults(func=cmd_check_agent)
