"""``bench``: the speed of a backend, of the learners, of SB3 in the protocol, of TorchRL."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from ..envs.backends import BACKENDS, transfer_backend, twin_backend
from ..errors import UserError
from ..harness.storage import atomic_write_json
from .common import Subcommands, check_gl, positive


def _refuse_misplaced_options(args: argparse.Namespace) -> None:
    """A bench's own option given to another bench: one line."""
    robot = transfer_backend()  # the robot, whose bench also measures the twin's fidelity
    other_bench = (
        args.runs or args.learners or args.torchrl or args.sb3 or args.isolation or args.scale
    )
    if args.plot is not None and not args.scale:
        raise UserError("--plot is an option of bench --scale")
    if args.release_steps is not None and (other_bench or args.backend != robot):
        raise UserError(f"--release-steps is an option of the robot bench (--backend {robot})")
    if args.fit_twin is not None and not args.camera:
        raise UserError(f"--fit-twin is an option of the camera bench (--backend {robot} --camera)")


def _bench_scale(args: argparse.Namespace) -> tuple[dict[str, Any], list[str]]:
    from ..analysis.bench_scale import bench_scale, write_cost_figure

    result = bench_scale(epochs=args.epochs)
    if args.plot is not None:
        write_cost_figure(result, args.plot)
    return result, [_scale_line(name, timed) for name, timed in result["systems"].items()]


def cmd_bench(args: argparse.Namespace) -> None:
    from ..harness.progress import Progress

    _refuse_misplaced_options(args)
    robot = transfer_backend()
    if args.runs:
        from ..leaderboard.blocks.benches import matches_text

        result = _bench_runs(args)
        lines = [
            f"{name}: {timed['wall_s']:,.1f} s wall, {timed['cpu_s']:,.1f} s CPU "
            f"(goal {timed['goal_s']:,.0f} s): {timed['command']}; against the reference entries: "
            + matches_text([timed.get("matches", {})])
            for name, timed in result["runs"].items()
        ]
    elif args.isolation:
        from ..analysis.bench_isolation import bench_isolation

        result = bench_isolation(epochs=args.epochs, seeds=args.seeds)
        lines = [
            f"{name}: {timed['skipped']}" if "skipped" in timed else _isolation_line(name, timed)
            for name, timed in result["systems"].items()
        ]
        lines.append(f"goal: a sandboxed seed at most x{result['goal']['ratio_at_most']}")
    elif args.scale:
        result, lines = _bench_scale(args)
    elif args.learners:
        from ..analysis.bench_learners import bench_learners

        result = bench_learners(epochs=args.epochs)
        lines = [
            f"{name}: training {timed['numpy_us_per_step']} us/step NumPy, "
            f"{timed['compiled_us_per_step']} compiled (x{timed['ratio']}); evaluation "
            f"{timed['eval']['numpy_us_per_step']} and {timed['eval']['compiled_us_per_step']} "
            f"(x{timed['eval']['ratio']})"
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
        step = result["gradient_step"]
        lines.append(
            f"hgrail_torchrl gradient step: {step['alone']['ms_per_seed']} ms alone, "
            f"{step['batched']['ms_per_seed']} ms a seed in a batch of "
            f"{step['batched']['seeds']} (x{step['ratio_per_seed']})"
        )
    elif args.sb3:
        from ..analysis.bench_sb3 import bench_sb3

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
    elif BACKENDS[args.backend].twin:
        from ..analysis.bench import KINEMATIC_TIMINGS, bench_kinematic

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
    elif args.backend != robot:
        raise UserError(
            f"bench --backend {args.backend}: there is no bench of this backend (the twin's and "
            f"the robot's are, --backend {twin_backend()} and --backend {robot})"
        )
    elif args.camera:
        if args.release_steps is not None:
            raise UserError(f"--camera is an option of the robot bench (--backend {robot})")
        check_gl([robot])
        from ..analysis.bench_camera import bench_camera

        command = f"hgrail-bench bench --backend {robot} --camera --steps {args.steps}"
        fit = (
            None if args.fit_twin is None else {"command": f"{command} --fit-twin {args.fit_twin}"}
        )
        result = bench_camera(
            speed_steps=args.steps,
            progress=Progress("bench --camera", 2, "timings"),
            fit_twin=fit,
        )
        if args.fit_twin is not None:
            atomic_write_json(args.fit_twin, result["twin_model"]["model"])
        lines = _camera_lines(result)
    else:
        check_gl([robot])
        from ..analysis.bench_robot import bench_robosuite

        result = bench_robosuite(
            steps=args.steps,
            progress=Progress(f"bench --backend {robot}", 4, "timings"),
            release_steps=args.release_steps,
        )
        lines = [f"{key}: {value}" for key, value in result.items()]
    print(json.dumps(result, indent=1) if args.json else "\n".join(lines))


def _scale_line(name: str, timed: dict[str, Any]) -> str:
    costs = ", ".join(
        f"{where} {row['ms_per_epoch']:,.1f}" for where, row in timed["worlds"].items()
    )
    verdict = "meets" if timed["meets_goal"] else "misses"
    return (
        f"{name}: ms per epoch by world ({costs}); grows as n^{timed['exponent']} "
        f"({verdict} the goal n^{timed['goal_exponent_at_most']:g})"
    )


def _camera_lines(result: dict[str, Any]) -> list[str]:
    error, speed = result["distance_error"], result["speed"]
    lines = [
        f"camera distances against the simulator's: mean {100 * error['mean_m']:.2f} cm, p95 "
        f"{100 * error['p95_m']:.2f} cm over {error['count']:,} detections (goal under 1 cm: "
        f"{result['goal_error_under_1cm']})",
        *(
            f"  true distance {label}: mean {100 * bin_['mean_m']:.2f} cm, p95 "
            f"{100 * bin_['p95_m']:.2f} cm ({bin_['count']:,})"
            for label, bin_ in error["by_distance"].items()
            if bin_["count"]
        ),
        *(
            f"missed {name}: {100 * miss['share']:.1f}% of steps"
            + (
                f" (occluded {100 * miss['occluded']:.1f}%, out of view "
                f"{100 * miss['out_of_view']:.1f}%)"
                if "occluded" in miss
                else ""
            )
            for name, miss in result["missed"].items()
        ),
        f"robot control steps/s: camera off {speed['steps_per_s_camera_off']:,}, on "
        f"{speed['steps_per_s_camera_on']:,} (x{speed['ratio']}; goal at least x0.5: "
        f"{speed['goal_camera_at_least_half']}); renderer {speed['render_frames_per_s']} "
        f"frames/s, pipeline {speed['pipeline_ms_per_frame']} ms a frame",
    ]
    fidelity = result["twin_model"]["fidelity"]
    twin, robot = fidelity["twin"], fidelity["robot"]
    lines += [
        "the twin's camera model against the robot's camera (same sequences): distance error "
        f"mean {100 * twin['distance_error']['mean_m']:.2f} cm (robot "
        f"{100 * robot['distance_error']['mean_m']:.2f}), p95 "
        f"{100 * twin['distance_error']['p95_m']:.2f} cm (robot "
        f"{100 * robot['distance_error']['p95_m']:.2f}); largest gap between the error "
        f"distributions {fidelity['error_ks']}",
        "  missed, twin (robot): "
        + ", ".join(
            f"{name} {100 * miss['share']:.1f}% ({100 * robot['missed'][name]['share']:.1f}%)"
            for name, miss in twin["missed"].items()
        ),
        f"  misses agree at {100 * fidelity['miss_agreement']:.1f}% of button-steps; the twin "
        f"misses {100 * fidelity['robot_misses_caught']:.1f}% of the robot's misses",
    ]
    return lines


def _isolation_line(name: str, timed: dict[str, Any]) -> str:
    went, alone = timed["where_batched_time_went"], timed["alone"]
    return (
        f"{name} ({timed['type']}): {timed['seeds']} seeds {timed['in_process_s']} s in this "
        f"process, {timed['batched_s']} s batched in one sandbox (x{timed['ratio']} a seed, "
        f"x{timed['ratio_without_start']} without the start); there: start "
        f"{went['sandbox_start_s']} s, the child's agents {went['child_agents_s']} s, pipe "
        f"{went['pipe_and_wakeups_s']} s ({went['exchanges']:,} messages of "
        f"{went['calls_per_exchange']} calls, {went['us_per_exchange_in_pipe']} us each), this "
        f"process {went['parent_outside_pipe_s']} s; seed 0 alone sandboxed "
        f"{alone['sandboxed_s']} s (x{alone['ratio']}); records identical: "
        f"{timed['records_identical'] and alone['records_identical']}"
    )


def _bench_runs(args: argparse.Namespace) -> dict[str, Any]:
    import tempfile

    from ..analysis.bench_runs import bench_runs, timed_runs
    from ..leaderboard.submissions import compare_with_references

    names = timed_runs(args.runs)

    def say(command: str) -> None:
        print(f"bench --runs: timing `{command}`", file=sys.stderr, flush=True)

    if args.runs_dir is not None:
        return bench_runs(names, args.workers, args.runs_dir, compare_with_references, say)
    with tempfile.TemporaryDirectory(prefix="hgrail-bench-runs-") as root:
        return bench_runs(names, args.workers, Path(root), compare_with_references, say)


def _bench_torchrl(batch: int) -> dict[str, Any]:
    from importlib.util import find_spec

    from ..harness.progress import Progress

    if find_spec("torchrl") is None or find_spec("tensordict") is None:
        raise UserError(
            "--torchrl: torchrl is not installed (pip install -c constraints.txt -e '.[torchrl]')"
        )
    from ..analysis.bench_torchrl import TORCHRL_TIMINGS, bench_torchrl

    progress = Progress("bench --torchrl", TORCHRL_TIMINGS, "timings")
    return bench_torchrl(batch=batch, progress=progress)


def add_bench(sub: Subcommands) -> None:
    p = sub.add_parser("bench", help="speed of a backend")
    p.add_argument(
        "--backend",
        choices=list(BACKENDS),
        default=twin_backend(),
        help="which backend to time (default: %(default)s)",
    )
    p.add_argument("--batch", type=positive, default=4096, help="batch of the batched world")
    p.add_argument("--steps", type=positive, default=300, help="control steps (robosuite)")
    p.add_argument(
        "--release-steps",
        type=positive,
        help="robosuite: a candidate press rule, a cap pressed again only after this many "
        "control steps out of contact (default: the official calibration's)",
    )
    p.add_argument(
        "--gym-steps", type=positive, default=100_000, help="steps through the Gymnasium env"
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
        "--isolation",
        action="store_true",
        help="seeds of an outside agent in this process beside the same seeds batched in one "
        "sandbox (run --isolated, verify --rerun): a scripted agent and examples/novelty_agent",
    )
    p.add_argument(
        "--scale",
        action="store_true",
        help="the cost of an epoch of the world and of each built-in learner on generated "
        "worlds of 6 to 12 buttons, beside the paper's six-button world",
    )
    p.add_argument(
        "--plot", type=Path, metavar="PNG", help="--scale: also draw the costs against n here"
    )
    p.add_argument(
        "--epochs",
        type=positive,
        default=20,
        help="protocol epochs timed by --sb3 and --isolation, by --learners per system "
        "and path, and by --scale per system and world",
    )
    p.add_argument(
        "--seeds",
        type=positive,
        default=10,
        help="--isolation: seeds timed in this process and batched in one sandbox (default: 10)",
    )
    p.add_argument(
        "--runs",
        metavar="NAMES",
        help="time whole benchmark runs as a user runs them (comma-separated: exp1, exp2, "
        "random-test), each checked against the reference entries",
    )
    p.add_argument(
        "--workers", type=positive, default=2, help="--runs: worker processes (default: 2)"
    )
    p.add_argument(
        "--runs-dir",
        type=Path,
        help="--runs: keep the run directories here (default: a temporary folder, removed)",
    )
    p.add_argument(
        "--camera",
        action="store_true",
        help="with --backend robosuite: the ceiling camera's distances against the "
        "simulator's, its misses, and the robot's speed with the camera on and off",
    )
    p.add_argument(
        "--fit-twin",
        type=Path,
        metavar="PATH",
        help="with --camera: fit the twin's camera model (world.perception: camera_model) to "
        "this run's detections and write it to PATH (the committed one: "
        "envs/camera_model.json)",
    )
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_bench)
