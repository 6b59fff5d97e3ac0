"""The ``hgrail-bench`` command line: run, report, compare, trace, tuning, evaluate, bench, render,
submit, leaderboard, verify, systems, check-agent.

Bad input prints one line naming what is wrong and exits 2; nothing computed is lost.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .envs.backends import BACKENDS, backend
from .errors import UserError

# Each command imports the modules it needs when it runs (imports inside the cmd_ functions):
# starting the command line imports no torch, SB3 or matplotlib (tests/test_startup.py).


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _non_negative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value >= 0:  # NaN included
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text}")
    return value


def _console():  # -> rich.console.Console
    from rich.console import Console

    # The tables need about 170 columns (three "epochs to 90%" statistics, drop and recovery);
    # narrower terminals (and pipes, read as 80) would wrap cells.
    return Console(width=max(Console().width, 170))


def _config_overrides(args: argparse.Namespace) -> list[str]:
    overrides = list(args.set or [])
    if getattr(args, "seeds", None) is not None:
        overrides.append(f"seeds={args.seeds}")
    if getattr(args, "epochs", None) is not None:
        overrides.append(f"protocol.epochs={args.epochs}")
    if getattr(args, "backend", None) is not None:
        overrides.append(f"backend={args.backend}")
    return overrides


def _load(args: argparse.Namespace):  # -> RunConfig
    from .harness.config import load_config
    from .harness.shipped import resolve_config

    args.config = str(resolve_config(args.config))  # a name (quickstart) or a path
    config = load_config(args.config, _config_overrides(args))
    if getattr(args, "systems", None):
        wanted = [name.strip() for name in args.systems.split(",") if name.strip()]
        unknown = [name for name in wanted if name not in config.systems]
        if unknown:
            raise UserError(
                f"--systems: {', '.join(unknown)} not in the config "
                f"(it has: {', '.join(config.systems)}){_where_systems_are(unknown, args.config)}"
            )
        config.systems = {name: config.systems[name] for name in wanted}
    return config


def _where_systems_are(names: Sequence[str], config_path: str) -> str:
    """A hint for systems missing from a config: the configs beside it that hold them all (those
    whose numbers would be comparable, by the leaderboard's test, first), or how to add one."""
    from .analysis.report import protocol_part
    from .harness.config import load_config

    given = protocol_part(load_config(config_path), False)
    holders, twins = [], []
    for path in sorted(Path(config_path).parent.glob("*.yaml")):
        try:
            other = load_config(path)
        except UserError:
            continue
        if all(name in other.systems for name in names):
            holders.append(str(path))
            if protocol_part(other, False) == given:
                twins.append(str(path))

    def held_by(paths: list[str]) -> str:
        return f"; {', '.join(paths)} {'has' if len(paths) == 1 else 'have'} them"

    if twins:
        return held_by(twins)
    added = f"; a registered system is added with its defaults by --set 'systems.{names[0]}={{}}'"
    return (held_by(holders) if holders else "") + added


def _check_gl(backends: Sequence[str]) -> None:
    """Before a robot run starts: the GL library that MUJOCO_GL names must load (mujoco
    loads it in every worker)."""
    if any(backend(name).needs_gl for name in backends):
        from .envs.gl_check import check_user_gl

        check_user_gl()


def cmd_run(args: argparse.Namespace) -> None:
    if args.suite or not args.config:
        return _run_suite(args)
    config = _load(args)  # before the heavy imports: a bad config fails at once
    _check_gl([config.backend])
    from .analysis.report import report
    from .harness.runner import budget_warning, run

    if warning := budget_warning([config], args.workers):
        print(warning, file=sys.stderr)

    out = Path(args.out) if args.out else Path("runs") / config.name
    run(
        config,
        out,
        workers=args.workers,
        use_ray=args.ray,
        show_progress=not args.quiet,
        isolated=args.isolated,
    )
    report(out, _console())
    print(f"run directory: {out}")


def _run_suite(args: argparse.Namespace) -> None:
    if not args.suite or args.config:
        raise UserError(
            "give a config or --suite NAME_OR_FILE, not both"
            if args.suite
            else "give a config, or --suite NAME_OR_FILE"
        )
    from .analysis.suite_report import report_suite
    from .harness.runner import budget_warning, run
    from .harness.suites import load_suite, run_suite, select_systems

    suite = load_suite(args.suite, _config_overrides(args))  # every task checked before any runs
    _check_gl([config.backend for config in suite.tasks.values()])
    if args.systems:  # before the budget warning, which counts the systems that will run
        select_systems(suite, [name.strip() for name in args.systems.split(",") if name.strip()])
    if warning := budget_warning(list(suite.tasks.values()), args.workers):
        print(warning, file=sys.stderr)
    out = Path(args.out) if args.out else Path("runs") / suite.name
    run_suite(
        suite,
        out,
        lambda config, task_dir: run(
            config,
            task_dir,
            workers=args.workers,
            use_ray=args.ray,
            show_progress=not args.quiet,
            isolated=args.isolated,
        ),
    )
    report_suite(out, _console())
    print(f"suite directory: {out} (one run directory per task under {out / 'tasks'})")


def cmd_report(args: argparse.Namespace) -> None:
    from .analysis.report import print_per_seed, report
    from .analysis.suite_report import is_suite_dir, report_suite
    from .leaderboard.references import is_submission_file, read_submitted

    path = Path(args.dir)
    if is_submission_file(path):
        if not args.per_seed:
            raise UserError(
                f"{path} is a submission: report reads one with --per-seed (its tables are "
                "the leaderboard's)"
            )
        found = read_submitted(path)
        print_per_seed(found.config, {found.label: found.records}, _console(), args.markdown)
    elif is_suite_dir(path):
        if args.markdown or args.per_seed:
            raise UserError(f"{path} is a suite directory: --markdown and --per-seed read a run")
        report_suite(path, _console())
    elif args.per_seed:
        from .analysis.report import per_seed

        per_seed(path, _console(), args.markdown)
    else:
        report(path, _console(), args.markdown)


def cmd_compare(args: argparse.Namespace) -> None:
    from .analysis.report import compare
    from .analysis.suite_report import compare_suites, is_suite_dir

    paths = [Path(d) for d in args.dirs]
    if args.references or any(p.name.endswith((".json", ".json.gz")) for p in paths):
        return _compare_with_submissions(paths, args)
    suites = [is_suite_dir(d) for d in paths]
    if any(suites) and not all(suites):
        raise UserError("compare takes run directories or suite directories, not a mix")
    (compare_suites if all(suites) else compare)(paths, _console())


def _compare_with_submissions(paths: list[Path], args: argparse.Namespace) -> None:
    """Run directories beside submission files and/or an official protocol's references."""
    from .analysis.report import compare
    from .leaderboard.references import is_submission_file, reference_files, submitted

    files = [p for p in paths if is_submission_file(p)]
    dirs = [p for p in paths if p not in files]
    if not dirs:
        raise UserError("compare needs at least one run directory (it sets the protocol)")
    if args.references:
        folder = Path(args.submissions) if args.submissions else None
        files += [f for f in reference_files(args.references, folder) if f not in files]
    compare(dirs, _console(), submitted(files))


def cmd_trace(args: argparse.Namespace) -> None:
    from .analysis.trace import trace_run

    trace, path = trace_run(Path(args.dir), args.system, args.seed, args.window, args.out)
    seeds = f"seed {trace.seeds[0]}" if len(trace.seeds) == 1 else f"n={len(trace.seeds)} seeds"
    panels = " and ".join(trace.shares)
    print(
        f"wrote {path}: {args.system}, share of trials by {panels} per {trace.window} epochs, "
        f"{seeds}"
    )


def cmd_tuning(args: argparse.Namespace) -> None:
    from .analysis.tuning import choose, read_settings, tuning_json, tuning_table

    settings = read_settings(Path(args.dir), show_progress=True)
    chosen = choose(settings, args.margin)
    if args.json:
        print(json.dumps(tuning_json(settings, chosen), indent=1))
    else:
        _console().print(tuning_table(settings, chosen))


def cmd_evaluate(args: argparse.Namespace) -> None:
    from .analysis.report import print_retention
    from .harness.evaluate import evaluate_run, retention_table

    systems = [n.strip() for n in args.systems.split(",") if n.strip()] if args.systems else None
    from .harness.runner import RunDir

    _check_gl([args.backend or RunDir(Path(args.dir)).load_config().backend])
    results = evaluate_run(
        Path(args.dir), args.backend, systems, workers=args.workers or 1, show_progress=True
    )
    print_retention(retention_table(results), _console())


def cmd_bench(args: argparse.Namespace) -> None:
    from .harness.progress import Progress

    if args.learners:
        from .analysis.bench_learners import bench_learners

        result = bench_learners(epochs=args.epochs)
        lines = [
            f"{name}: training {timed['numpy_us_per_step']} us/step NumPy, "
            f"{timed['compiled_us_per_step']} compiled (x{timed['ratio']}); evaluation "
            f"{timed['eval']['numpy_us_per_step']} and {timed['eval']['compiled_us_per_step']} "
            f"(x{timed['eval']['ratio']}); "
            f"whole training step x{timed['whole_train_step']['ratio']}"
            for name, timed in result["systems"].items()
        ]
        reference = result["reference"]
        lines.append(
            f"reference, same run: CartPole-v1 {reference['cartpole_v1_steps_per_s']:,} steps/s, "
            f"NumPy kernel {reference['numpy_kernel_calls_per_s']:,} calls/s"
        )
    elif args.torchrl:
        result = _bench_torchrl(args.batch)
        lines = [
            f"{name}: {result[name]['env']}: {result[name]['collected_steps_per_s']:,} "
            "collected steps/s"
            for name in ("native", "wrapped", "wrapped_serial")
        ]
        lines.append(
            f"ratio native/ParallelEnv {result['ratio']:,}, native/SerialEnv "
            f"{result['ratio_serial']:,} (target: native at least 1,000,000 steps/s)"
        )
    elif args.sb3:
        from .analysis.bench_sb3 import bench_sb3

        result = bench_sb3(epochs=args.epochs, progress=Progress("bench --sb3", 4, "timings"))
        lines = [
            f"flat_sac in the protocol: {result['protocol_flat_sac']['steps_per_s']:,} world "
            f"steps/s; SB3 SAC.learn(): {result['sb3_learn']['steps_per_s']:,} steps/s; "
            f"ratio {result['ratio']}",
            *(
                f"{name} (whole protocol): {timed['steps_per_s']:,} steps/s, 20-seed exp1 on 2 "
                f"workers at most {timed['exp1_20_seeds_2_workers_hours_at_most']} h"
                for name, timed in result["systems"].items()
            ),
        ]
    elif args.backend == "kinematic":
        from .analysis.bench import KINEMATIC_TIMINGS, bench_kinematic

        result = bench_kinematic(
            batch=args.batch,
            gym_steps=args.gym_steps,
            progress=Progress("bench", KINEMATIC_TIMINGS, "timings"),
        )
        lines = [
            f"gymnasium env (batch 1): {result['gym_env_steps_per_s']:,} steps/s (target 30,000)",
            f"batched world (batch {result['batch']}): {result['batched_steps_per_s']:,} "
            "steps/s (target 2,000,000)",
        ]
    else:
        _check_gl(["robosuite"])
        from .analysis.bench_robot import bench_robosuite

        result = bench_robosuite(
            steps=args.steps, progress=Progress("bench --backend robosuite", 4, "timings")
        )
        lines = [f"{key}: {value}" for key, value in result.items()]
    print(json.dumps(result, indent=1) if args.json else "\n".join(lines))


def _bench_torchrl(batch: int) -> dict[str, Any]:
    from importlib.util import find_spec

    from .harness.progress import Progress

    if find_spec("torchrl") is None or find_spec("tensordict") is None:
        raise UserError(
            "--torchrl: torchrl is not installed (pip install -c constraints.txt -e '.[torchrl]')"
        )
    from .analysis.bench_torchrl import TORCHRL_TIMINGS, bench_torchrl

    progress = Progress("bench --torchrl", TORCHRL_TIMINGS, "timings")
    return bench_torchrl(batch=batch, progress=progress)


def cmd_render(args: argparse.Namespace) -> None:
    from .harness.video import check_video_path

    if problem := check_video_path(args.out):
        raise UserError(f"--out: {problem}")
    config = _load(args)
    _check_gl([config.backend])
    from .harness.render import render_epoch

    if args.system not in config.systems:
        raise UserError(
            f"--system: {args.system!r} not in the config ({', '.join(config.systems)})"
        )
    try:
        path = render_epoch(
            config,
            args.system,
            Path(args.out),
            train_epochs=args.train,
            fps=args.fps,
            size=args.size,
        )
    except RuntimeError as error:
        baxter = sys.modules.get("hgrail_bench.envs.baxter")  # loaded if it raised this
        if baxter is None or not isinstance(error, baxter.RenderingUnavailable):
            raise
        raise UserError(str(error)) from None
    print(f"wrote {path}")


def cmd_submit(args: argparse.Namespace) -> None:
    from .leaderboard.submissions import submit

    out = Path(args.out) if args.out else None
    path = submit(Path(args.dir), args.system, out, args.name or args.system)
    print(f"wrote {path}")


def cmd_docs(args: argparse.Namespace) -> None:
    from .leaderboard.results_docs import regenerate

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


def cmd_leaderboard(args: argparse.Namespace) -> None:
    from .leaderboard.submissions import build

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
        for name, why in result.refused:
            print(f"refused {name}: {why}", file=sys.stderr)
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
    from .leaderboard.submissions import verify

    ledger = Path(args.ledger) if args.ledger else None
    result = verify(
        Path(args.submission), rerun=_rerun_count(args.rerun), seeds=args.seeds, ledger=ledger
    )
    reran = sum(len(seeds) for seeds in result["rerun"].values())
    replicated = (
        f"; {reran} seeds re-run ({_seeds_text(result['rerun'])}): outcomes identical, "
        "diagnostics within tolerance; written to the ledger"
        if reran
        else "; not re-run (unverified: --rerun K re-runs K seeds)"
    )
    if result.get("suite"):
        iqm = result["final"]["task_competence"]["IQM"]
        print(
            f"{args.submission}: ok: {result['name']} / {result['system']} on suite "
            f"{result['suite']}, {len(result['tasks'])} tasks x {result['seeds']} seeds, IQM "
            f"final task competence {iqm.point:.2f} [{iqm.lo:.2f}, {iqm.hi:.2f}]" + replicated
        )
        return
    task = result["summary"]["task_competence"]["final"]
    print(
        f"{args.submission}: ok: {result['name']} / {result['system']} on {result['protocol']}, "
        f"{result['seeds']} seeds, final task competence {task['mean']:.2f}"
        + replicated
        + (" (legacy: no versions or commit)" if result["legacy"] else "")
    )


def _seeds_text(seeds: dict[str, list[int]]) -> str:
    if len(seeds) == 1:
        return "seeds " + ", ".join(str(s) for s in next(iter(seeds.values())))
    return "; ".join(f"{part}: {', '.join(str(s) for s in found)}" for part, found in seeds.items())


def cmd_systems(args: argparse.Namespace) -> None:
    from rich.table import Table

    from .harness.systems import ENTRY_POINT_GROUP, available_systems

    table = Table("system", "class", "from", "distribution")
    for source in available_systems():
        table.add_row(
            source.name, source.target, source.origin, f"{source.distribution} {source.version}"
        )
    _console().print(table)
    print(
        f"Any other agent class: type: 'package.module:Class' in a config; packages register "
        f"names in the entry-point group {ENTRY_POINT_GROUP!r} (see docs/byo_agent.md)."
    )


def cmd_check_agent(args: argparse.Namespace) -> None:
    from .harness.config import apply_override
    from .leaderboard.agent_checker import check_agent, track_report

    params: dict[str, Any] = {}
    for assignment in args.set or []:
        apply_override(params, assignment)
    for passed in check_agent(args.type, params):
        print(f"ok  {passed}")
    print(f"{args.type}: keeps every contract of the protocol")
    for line in track_report(args.type, params):  # its leaderboard track (tracks.py)
        print(line)


def _config_arguments(
    parser: argparse.ArgumentParser, run_sizes: bool = True, config_optional: bool = False
) -> None:
    """The config and its overrides; ``run_sizes``: also --seeds, --epochs and --systems (a
    render records one epoch of one system, so they mean nothing there); ``config_optional``:
    run takes a config or a suite."""
    if config_optional:
        parser.add_argument(
            "config", nargs="?", help="YAML config, or a shipped one's name (quickstart, exp1...)"
        )
    else:
        parser.add_argument(
            "config", help="YAML config, or a shipped one's name (quickstart, exp1...)"
        )
    parser.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a field, e.g. protocol.trial_steps=35 (repeatable)",
    )
    if run_sizes:
        parser.add_argument("--seeds", type=_positive, help="number of seeds")
        parser.add_argument("--epochs", type=_positive, help="training epochs")
        parser.add_argument("--systems", help="comma-separated subset of the config's systems")
    parser.add_argument("--backend", choices=list(BACKENDS), help="override the config's backend")


def _version() -> str:
    """The installed distribution's version (what ``pip`` sees), else the package's own."""
    from importlib import metadata

    from . import __version__

    try:
        return metadata.version("hgrail-bench")
    except metadata.PackageNotFoundError:
        return __version__


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hgrail-bench",
        description="Benchmark of autonomous open-ended learning of interdependent tasks.",
    )
    parser.add_argument(
        "--version", action="version", version=f"%(prog)s {_version()}", help="print the version"
    )
    parser.add_argument(
        "--verbose", action="store_true", help="also robosuite's INFO log lines (hidden by default)"
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="run (or resume) a benchmark config or a suite")
    _config_arguments(p, config_optional=True)
    p.add_argument("--suite", help="a suite name (configs/suites/) or file: run every task")
    p.add_argument("--out", help="run directory (default runs/<config or suite name>)")
    p.add_argument("--workers", type=_positive, help="worker processes (default: CPU count)")
    p.add_argument("--ray", action="store_true", help="run the seeds on a Ray cluster")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--isolated",
        action="store_true",
        help="run each agent in its own process, where only its TaskView reaches it "
        "(slower; the same records)",
    )
    p.set_defaults(func=cmd_run)

    p = sub.add_parser(
        "report", help="summary tables and plots of a run directory or a suite directory"
    )
    p.add_argument(
        "dir",
        help="a run or suite directory (what `run` wrote); plots go to DIR/plots/, a suite's "
        "aggregates (rliable) to DIR/aggregate.json; or, with --per-seed, a protocol's "
        "submission file",
    )
    p.add_argument(
        "--markdown",
        action="store_true",
        help="print the tables as Markdown (for docs), without writing plots",
    )
    p.add_argument(
        "--per-seed",
        action="store_true",
        help="one table per system with each seed's numbers, from the raw records (of a run "
        "directory or a submission file)",
    )
    p.set_defaults(func=cmd_report)

    p = sub.add_parser(
        "compare",
        help="one table across run directories",
        description="One table across run directories. Only runs of one protocol compare: "
        "the backend, world (buttons, graphs, schedule), protocol and metric settings must "
        "equal the first directory's; seeds, base seed and systems may differ. Suite "
        "directories of the same tasks compare by their aggregates across tasks (rliable).",
    )
    p.add_argument(
        "dirs",
        nargs="+",
        metavar="DIR",
        help="run directories (the first sets the protocol), or leaderboard submission files "
        "(.json, .json.gz) to show beside them",
    )
    p.add_argument(
        "--references",
        metavar="PROTOCOL",
        help="also the leaderboard's reference submissions of this official protocol (exp1, "
        "exp2): nothing is re-run",
    )
    p.add_argument(
        "--submissions",
        help="folder of the reference submissions (default: the leaderboard's own)",
    )
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("trace", help="goal-selection frequencies over epochs, from raw records")
    p.add_argument("dir", help="run directory")
    p.add_argument("--system", required=True, help="a system of the run")
    p.add_argument("--seed", type=int, help="one seed index (default: mean over seeds)")
    p.add_argument("--window", type=_positive, help="epochs per window (default eval_every)")
    p.add_argument("--out", type=Path, help="PNG (default <dir>/plots/trace_<system>.png)")
    p.set_defaults(func=cmd_trace)

    p = sub.add_parser("tuning", help="which setting a tuning suite run chooses (docs/tuning.md)")
    p.add_argument("dir", help="suite run directory of a tuning suite (configs/tuning/)")
    p.add_argument(
        "--margin",
        type=_non_negative_float,
        default=0.02,
        help="lead over the defaults needed to replace them",
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_tuning)

    p = sub.add_parser(
        "evaluate", help="re-evaluate a run's final agents on a backend, without retraining"
    )
    p.add_argument("dir", help="run directory")
    p.add_argument("--backend", choices=list(BACKENDS), help="default: the run's own backend")
    p.add_argument("--systems", help="comma-separated subset of the run's systems")
    p.add_argument("--workers", type=_positive, help="worker processes (default 1)")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("bench", help="speed of a backend")
    p.add_argument(
        "--backend",
        choices=["kinematic", "robosuite"],
        default="kinematic",
        help="which backend to time (default: %(default)s)",
    )
    p.add_argument("--batch", type=_positive, default=4096, help="batch of the batched world")
    p.add_argument("--steps", type=_positive, default=300, help="control steps (robosuite)")
    p.add_argument(
        "--gym-steps", type=_positive, default=100_000, help="steps through the Gymnasium env"
    )
    p.add_argument(
        "--sb3",
        action="store_true",
        help="SB3 inside the protocol beside SB3's own learn() loop (same SAC), and the "
        "SB3-skill systems' speed",
    )
    p.add_argument(
        "--learners",
        action="store_true",
        help="the built-in kinematic learners, NumPy path beside the compiled one (µs per step)",
    )
    p.add_argument(
        "--torchrl",
        action="store_true",
        help="TorchRL's collector over the native batched env (--batch worlds) beside "
        "GymEnv + ParallelEnv and SerialEnv on the same task (needs the torchrl extra)",
    )
    p.add_argument(
        "--epochs",
        type=_positive,
        default=20,
        help="protocol epochs timed by --sb3, and by --learners per system and path",
    )
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("render", help="record a GIF or MP4 of one epoch")
    _config_arguments(p, run_sizes=False)
    p.add_argument("--system", required=True, help="which of the config's systems acts")
    p.add_argument("--out", required=True, help="output .gif, .mp4, or .png (last frame)")
    p.add_argument("--train", type=int, default=0, help="epochs to train before recording")
    p.add_argument("--fps", type=_positive, default=20, help="frames per second of a video")
    p.add_argument("--size", type=_positive, default=320, help="frame width and height (pixels)")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("submit", help="package a system's raw results for the leaderboard")
    p.add_argument("dir", help="run directory, or suite directory of an official suite")
    p.add_argument("--system", required=True, help="which of the run's systems to submit")
    p.add_argument("--name", help="entry name (default: the system)")
    p.add_argument("--out", help="submission file (default leaderboard/submissions/...)")
    p.set_defaults(func=cmd_submit)

    p = sub.add_parser("systems", help="the systems a config can name, and where each is from")
    p.set_defaults(func=cmd_systems)

    p = sub.add_parser("check-agent", help="check that a system keeps the protocol's contract")
    p.add_argument("type", help="a system name or an import path 'package.module:Class'")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="a system parameter")
    p.set_defaults(func=cmd_check_agent)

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
        type=_positive,
        default=None,
        metavar="K",
        help="seeds the ledger must show re-run for an entry to be ranked (default: 2)",
    )
    p.add_argument(
        "--min-seeds-per-task",
        type=_positive,
        default=None,
        metavar="K",
        help="seeds of every task re-run that rank a suite entry (default: 1)",
    )
    p.set_defaults(func=cmd_leaderboard)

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
    p.set_defaults(func=cmd_verify)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.verbose:  # read by the robosuite log filter, here and in worker processes
        from .envs.robosuite_quiet import VERBOSE_ENV

        os.environ[VERBOSE_ENV] = "1"
    try:
        args.func(args)
    except UserError as error:
        print(f"hgrail-bench {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as interrupt:  # a run's RunInterrupted says what is unfinished
        default = "interrupted: finished seeds are kept; rerun the same command to resume"
        print(str(interrupt) or default, file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
