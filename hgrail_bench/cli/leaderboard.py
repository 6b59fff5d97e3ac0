"""The leaderboard's verbs: ``submit`` (package a run's raw records), ``leaderboard``
(verify every submission and regenerate the tables and the page), ``verify`` (one
submission, re-running seeds into the ledger when asked) and ``audit`` (the motor-remap audit
of submissions)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import UserError
from ..harness.untrusted import one_line
from .common import Subcommands, positive


def cmd_submit(args: argparse.Namespace) -> None:
    from ..leaderboard.submissions import submit

    out = Path(args.out) if args.out else None
    path = submit(Path(args.dir), args.system, out, args.name or args.system)
    try:  # the command to type next, from here
        path = path.resolve().relative_to(Path.cwd().resolve())
    except ValueError:
        pass
    print(f"wrote {path}")
    print(  # the next step: without a verifier's signed re-run, nothing ranks
        f"next: hgrail-bench verify {path} --rerun 2 (re-runs 2 seeds here: do they replicate?);"
        " it is ranked once a listed verifier's signed re-run is in the ledger (docs/trust.md)"
    )


def cmd_leaderboard(args: argparse.Namespace) -> None:
    from ..leaderboard.submissions import build

    out = Path(args.out)
    html = None if args.no_html else (Path(args.html) if args.html else out.parent / "index.html")
    result = build(
        Path(args.submissions),
        out,
        rerun=_rerun_count(args.rerun),
        out_html=html,
        min_seeds=args.min_seeds,
        min_seeds_per_task=args.min_seeds_per_task,
        progress=lambda line: print(line, file=sys.stderr, flush=True),
    )
    ranked = sum(e["verified"] for e in result.entries)
    print(
        f"wrote {out}"
        + (f" and {html}" if html is not None else "")
        + f": {ranked} of {len(result.entries)} entries verified and ranked"
    )
    if result.refused:
        for name, why in result.refused:  # a file's name can hold a terminal's escapes
            print(f"refused {one_line(name)}: {one_line(why)}", file=sys.stderr)
        raise UserError(f"{len(result.refused)} submissions refused (listed in {out})")


def _rerun_count(value: str | None) -> int:
    """``--rerun K`` or ``--rerun all`` (every seed)."""
    if value is None:
        return 0
    if value == "all":
        return 10**9
    return int(value)


def _rerun_arg(text: str) -> str:
    if text == "all" or (text.isdigit() and int(text) > 0):
        return text
    raise argparse.ArgumentTypeError(f"{text!r} is not a positive number or 'all'")


def _seed_list(text: str) -> list[int]:
    try:
        seeds = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a comma-separated list of seeds"
        ) from None
    if not seeds or min(seeds) < 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of seeds")
    return seeds


def cmd_verify(args: argparse.Namespace) -> None:
    from ..leaderboard.submissions import verify

    ledger = Path(args.ledger) if args.ledger else None
    result = verify(
        Path(args.submission),
        rerun=_rerun_count(args.rerun),
        seeds=args.seeds,
        ledger=ledger,
        seed_budget_s=args.seed_budget,
    )
    reran = sum(len(seeds) for seeds in result["rerun"].values())
    replicated = (
        f"; {reran} seeds re-run ({_seeds_text(result['rerun'])}): outcomes identical, "
        f"diagnostics within tolerance; written to the ledger, {_line_standing(args.seeds)}"
        if reran
        else "; not re-run (unverified: --rerun K re-runs K seeds)"
    )
    entry = one_line(f"{result['name']} / {result['system']}")  # no terminal escapes
    if result.get("suite"):
        iqm = result["final"]["task_competence"]["IQM"]
        print(
            f"{args.submission}: ok: {entry} on suite "
            f"{result['suite']}, {len(result['tasks'])} tasks x {result['seeds']} seeds, IQM "
            f"final task competence {iqm.point:.2f} [{iqm.lo:.2f}, {iqm.hi:.2f}]" + replicated
        )
        return
    task = result["summary"]["task_competence"]["final"]
    print(
        f"{args.submission}: ok: {entry} on {result['protocol']}, "
        f"{result['seeds']} seeds, final task competence {task['mean']:.2f}"
        + replicated
        + (" (legacy: no versions or commit)" if result["legacy"] else "")
    )


def _line_standing(chosen: list[int] | None) -> str:
    """What the line just written counts for on the leaderboard."""
    from ..leaderboard.signing import load_private_key

    if load_private_key() is None:
        return "unsigned (no verifier key here): it ranks nothing, a check for yourself"
    if chosen:
        return "signed; the seeds were chosen (--seeds), so it ranks nothing"
    return "signed (the page counts it once `hgrail-bench leaderboard` regenerates it)"


def cmd_verify_pr(args: argparse.Namespace) -> None:
    from ..leaderboard.pull_request import verify_pr

    review = verify_pr(
        Path(args.repo),
        args.base,
        args.head,
        ledger=Path(args.ledger) if args.ledger else None,
        progress=lambda line: print(line, file=sys.stderr, flush=True),
        seed_budget_s=args.seed_budget,
    )
    for line in review.refused:
        print(f"refused: {line}")
    for name in review.verified:
        print(f"verified: {name} (every seed re-run; signed line written)")
    for line in review.failed:
        print(f"failed: {line}")
    if not review.passed:
        problems = len(review.refused) + len(review.failed)
        raise UserError(f"pull request not accepted: {problems} problems (listed above)")


def cmd_keygen(args: argparse.Namespace) -> None:
    import json

    from ..leaderboard.signing import add_verifier, generate_key, key_file

    path = Path(args.key) if args.key else key_file()
    entry = generate_key(path, args.name)
    print(f"wrote the private key to {path} (never commit it)")
    if args.add:
        add_verifier(Path(args.add), entry)
        print(f"listed its public key in {args.add}")
    else:
        print("list this entry in leaderboard/verifiers.json:", json.dumps(entry))


def cmd_resign(args: argparse.Namespace) -> None:
    from ..leaderboard.ledger import resign_unsigned
    from ..leaderboard.signing import load_private_key

    key = load_private_key()
    if key is None:
        raise UserError("no verifier key here (hgrail-bench verifier keygen makes one)")
    count = resign_unsigned(Path(args.ledger), key)
    print(f"{args.ledger}: {count} unsigned lines signed (seed choice 'unrecorded')")


def cmd_ledger_add(args: argparse.Namespace) -> None:
    from ..leaderboard.ledger import add_signed_lines

    submissions = Path(args.submissions)
    count = add_signed_lines(submissions, Path(args.lines))
    print(f"appended {count} signed lines to the ledger of {submissions}")


def cmd_audit(args: argparse.Namespace) -> None:
    import json

    from ..leaderboard.audit import audit_table
    from ..leaderboard.submissions import rescore_audit, verify

    out = Path(args.json) if args.json else None
    results: dict[str, dict] = {}
    if out is not None and out.exists():  # several commands fill one file, entry by entry
        results = json.loads(out.read_text())["entries"]
    if args.rescore and out is None:
        raise UserError("--rescore judges the audits stored in --json FILE: give it")
    for name in args.submissions:
        path = Path(name)
        if args.rescore:
            if path.name not in results:
                raise UserError(f"{out} holds no audit of {path.name} to rescore")
            found = rescore_audit(path, results[path.name]).as_json()
        else:  # checked as verify checks it, the verdict signed into the ledger
            ledger = Path(args.ledger) if args.ledger else None
            say = lambda s: print(s, flush=True)  # noqa: E731
            entry = verify(
                path,
                audit=args.count,
                audit_seeds=args.seeds,
                ledger=ledger,
                progress=say,
                seed_budget_s=args.seed_budget,
                audit_relabel=args.relabel,
            )
            found = entry["motor_audit"]
        print(f"{path.name}: {'passes' if found['passed'] else 'fails'}: {found['reason']}")
        results[path.name] = found
        if out is not None:  # after each entry: a long command keeps what it measured
            out.parent.mkdir(parents=True, exist_ok=True)
            document = {"audit": "motor remap", "entries": results}
            out.write_text(json.dumps(document, indent=1, sort_keys=True) + "\n")
    if args.table:
        print("\n".join(audit_table(results)))


def _seeds_text(seeds: dict[str, list[int]]) -> str:
    if len(seeds) == 1:
        return "seeds " + ", ".join(str(s) for s in next(iter(seeds.values())))
    return "; ".join(f"{part}: {', '.join(str(s) for s in found)}" for part, found in seeds.items())


def add_submit(sub: Subcommands) -> None:
    p = sub.add_parser("submit", help="package a system's raw results for the leaderboard")
    p.add_argument("dir", help="run directory, or suite directory of an official suite")
    p.add_argument("--system", required=True, help="which of the run's systems to submit")
    p.add_argument("--name", help="entry name (default: the system)")
    p.add_argument("--out", help="submission file (default leaderboard/submissions/...)")
    p.set_defaults(func=cmd_submit)


def add_leaderboard(sub: Subcommands) -> None:
    p = sub.add_parser("leaderboard", help="verify submissions and regenerate the table")
    p.add_argument(
        "--submissions",
        default="leaderboard/submissions",
        help="folder of *.json and *.json.gz submissions (default: %(default)s)",
    )
    p.add_argument(
        "--out", default="leaderboard/README.md", help="Markdown to write (default: %(default)s)"
    )
    p.add_argument(
        "--html",
        default=None,
        help="self-contained HTML page to write (default: index.html beside --out)",
    )
    p.add_argument("--no-html", action="store_true", help="write the Markdown only")
    p.add_argument(
        "--rerun",
        type=_rerun_arg,
        default=None,
        metavar="K",
        help="re-run K seeds of each submission (of each task, for a suite), or 'all', into "
        "the ledger beside the submissions",
    )
    p.add_argument(
        "--min-seeds",
        type=positive,
        default=None,
        metavar="K",
        help="seeds the ledger must show re-run for an entry to be ranked (default: 2)",
    )
    p.add_argument(
        "--min-seeds-per-task",
        type=positive,
        default=None,
        metavar="K",
        help="seeds of every task re-run that rank a suite entry (default: 1)",
    )
    p.set_defaults(func=cmd_leaderboard)


def _add_seed_budget(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--seed-budget",
        type=positive,
        default=None,
        metavar="S",
        help="wall seconds a built-in seed's re-run may take before it fails (default: its "
        "protocol's training steps at 0.025 s a step on the twin, 0.125 s on the robot, at "
        "least 600; docs/trust.md)",
    )


def add_verify(sub: Subcommands) -> None:
    p = sub.add_parser(
        "verify",
        help="check one submission; with --rerun, re-run seeds of it into the ledger",
    )
    p.add_argument("submission", help="the submission file (.json or .json.gz)")
    p.add_argument(
        "--rerun",
        type=_rerun_arg,
        default=None,
        metavar="K",
        help="re-run K of its seeds (of each task, for a suite), drawn by the verifier, or 'all'",
    )
    p.add_argument(
        "--seeds", type=_seed_list, default=None, metavar="I,J", help="re-run these seeds"
    )
    p.add_argument(
        "--ledger", default=None, help="the ledger to write (default: ledger.jsonl beside the file)"
    )
    _add_seed_budget(p)
    p.set_defaults(func=cmd_verify)


def add_verify_pr(sub: Subcommands) -> None:
    p = sub.add_parser(
        "verify-pr",
        help="the maintainers' CI: refuse a pull request that edits what only they write, "
        "re-run every seed of each submission it adds, and sign the ledger lines",
    )
    p.add_argument("base", help="the commit the pull request is based on (its code runs)")
    p.add_argument("head", help="the pull request's commit (read as data, never run)")
    p.add_argument("--repo", default=".", help="the git repository (default: %(default)s)")
    p.add_argument(
        "--ledger", default=None, help="the ledger to append to (default: the repository's)"
    )
    _add_seed_budget(p)
    p.set_defaults(func=cmd_verify_pr)


def add_verifier_commands(sub: Subcommands) -> None:
    p = sub.add_parser("verifier", help="a verifier's key: make one, or sign old ledger lines")
    verbs = p.add_subparsers(dest="verb", required=True, help="keygen, resign or add")
    keygen = verbs.add_parser("keygen", help="make this machine's key (outside any checkout)")
    keygen.add_argument("--name", required=True, help="who signs (e.g. project-ci)")
    keygen.add_argument("--key", default=None, help="where to write it (default: ~/.config/...)")
    keygen.add_argument("--add", default=None, metavar="VERIFIERS_JSON", help="list it there")
    keygen.set_defaults(func=cmd_keygen)
    resign = verbs.add_parser(
        "resign", help="sign a ledger's unsigned lines once (seed choice 'unrecorded')"
    )
    resign.add_argument("ledger", help="the ledger.jsonl")
    resign.set_defaults(func=cmd_resign)
    add = verbs.add_parser("add", help="append a CI run's signed lines to the ledger")
    add.add_argument("lines", help="the JSON lines the CI wrote (its artifact)")
    add.add_argument("--submissions", default="leaderboard/submissions", help="%(default)s")
    add.set_defaults(func=cmd_ledger_add)


def add_audit(sub: Subcommands) -> None:
    p = sub.add_parser(
        "audit",
        help="the motor-remap audit: re-run seeds of submissions under a hidden remap of the "
        "action axes and compare their final task competence with the submitted one",
    )
    p.add_argument("submissions", nargs="+", help="submission files (.json or .json.gz)")
    p.add_argument(
        "--count", type=positive, default=3, metavar="K", help="seeds to draw (default: 3)"
    )
    p.add_argument(
        "--seeds",
        type=_seed_list,
        default=None,
        metavar="I,J",
        help="audit these seeds (of a protocol entry; a suite's are drawn)",
    )
    p.add_argument(
        "--json",
        default=None,
        metavar="FILE",
        help="write the results there (entries already in it are kept, the audited replaced)",
    )
    p.add_argument(
        "--rescore",
        action="store_true",
        help="judge the audits of these files stored in --json again under today's rule, "
        "from their re-runs' finals, re-running nothing",
    )
    p.add_argument("--table", action="store_true", help="print the Markdown table of --json")
    p.add_argument(
        "--ledger", default=None, help="the ledger to write (default: ledger.jsonl beside the file)"
    )
    p.add_argument(
        "--relabel",
        action="store_true",
        help="relabel the graph too (a diagnostic of looked-up graphs: written to no ledger, "
        "an honest learner can fail it; docs/metrics.md)",
    )
    _add_seed_budget(p)
    p.set_defaults(func=cmd_audit)
