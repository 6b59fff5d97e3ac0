"""The blocks of the benches' JSON (``hgrail-bench bench ... --json``'s files, ``file=``):
``results:kinematic-bench`` and ``results:robot-bench`` (speed, median and range of the
runs), ``results:fidelity`` (the twin against the robot), ``results:learners``,
``results:scale-bench`` and ``results:runs`` (the timed benchmark runs).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import UserError
from ..submissions import markdown_text
from .parse import Block, json_file, table_header


def _runs(data: Any) -> list[dict[str, Any]]:
    """A bench JSON's runs: a list of runs, or one run."""
    return data if isinstance(data, list) else [data]


def _median_range(values: Sequence[float], digits: int = 0, unit: str = "") -> str:
    """``152 (129-168)``: the median of the runs and their range (the value alone for one run,
    or when every run gave the same, to the digits shown)."""
    text = [f"{v:,.{digits}f}" for v in (float(np.median(values)), min(values), max(values))]
    if len(values) == 1 or text[1] == text[2]:
        return f"{text[0]}{unit}"
    return f"{text[0]}{unit} ({text[1]}-{text[2]})"


def robot_bench_block(block: Block, root: Path) -> list[str]:
    """The table of a ``results:robot-bench`` block: ``hgrail-bench bench --backend robosuite
    --json``'s runs (``file=``, a list of runs or one), the median of the runs (range)."""
    runs = _runs(json_file(block, root))

    def figure(key: str, digits: int = 0, scale: float = 1.0, unit: str = "") -> str:
        return _median_range([r[key] * scale for r in runs], digits, unit)

    def tracking(side: str) -> str:
        mean, worst = f"{side}_tracking_error_m", f"{side}_tracking_error_max_m"
        values = [figure(mean, 2, 100), figure(worst, 1, 100)]
        points = [v.partition(" ")[0] for v in values]
        ranges = [v.partition(" ")[2].strip("()") for v in values]
        text = f"{points[0]} / {points[1]} cm"
        return (
            text
            if not any(ranges)
            else f"{text} ({ranges[0] or points[0]} / {ranges[1] or points[1]})"
        )

    steps = runs[0]["control"]["control_freq"]
    substeps = round(1 / steps / runs[0]["timestep"])
    first = f"{len(runs)} runs: median (range)" if len(runs) > 1 else "one run"
    lines = table_header([first, "ours", "stock robosuite, same settings"])
    lines += [
        f"| control steps/s ({steps:g} Hz: {substeps} substeps each) | {figure('ours_steps_per_s')}"
        f" | {figure('stock_steps_per_s', 1)} |",
        f"| ratio | {figure('ratio', 1, unit='x')} | |",
        f"| tracking error, mean / max | {tracking('ours')} | {tracking('stock')} |",
        "| raw MuJoCo stepping of our scene, no controller (the ceiling) | "
        f"{figure('raw_mujoco_steps_per_s', unit=' steps/s')} | |",
    ]
    return lines


def kinematic_bench_block(block: Block, root: Path) -> list[str]:
    """The table of a ``results:kinematic-bench`` block: ``hgrail-bench bench --backend
    kinematic --json``'s runs (``file=``, a list of runs or one), the median of the runs
    (range) against the targets they record."""
    runs = _runs(json_file(block, root))
    batches = {r["batch"] for r in runs}
    if len(batches) > 1:
        raise UserError(f"{block.where()}: the runs of {block.args['file']} differ in --batch")
    first = f"{len(runs)} runs: median (range)" if len(runs) > 1 else "one run"
    lines = table_header([first, "steps/s", "target"])
    what = {
        "gym_env_steps_per_s": "through `gymnasium.make` (all wrappers, random actions, resets)",
        "batched_steps_per_s": f"a batch of {batches.pop()} worlds",
    }
    for key, text in what.items():
        target = runs[0]["targets"].get(key)
        cells = [
            text,
            _median_range([r[key] for r in runs]),
            "" if target is None else f"{target:,}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


#: the fidelity block's families of action sequences, as the table names them
FAMILIES = {
    "random": "random",
    "reach": "scripted reaches",
    "sweep": "low sweeps",
    "switch": "switching reaches",
    "directions": "presses from every direction",
    "idle": "presses, then idle",
    "corners": "workspace corners",
    "wide": "the four wider families",
}


def fidelity_block(block: Block, root: Path) -> list[str]:
    """The table of a ``results:fidelity`` block: the twin's fidelity to the robot in a
    bench JSON (``file=``; a list of runs must agree, as the fidelity block is deterministic),
    per family of action sequences and pooled."""
    runs = _runs(json_file(block, root))
    found = runs[0]["fidelity"]
    if any(r["fidelity"] != found for r in runs):
        raise UserError(f"{block.where()}: the runs of {block.args['file']} differ in fidelity")
    lines = table_header(
        [
            *(f"sequences ({found['steps']} steps each)", "wrist gap, mean", "wrist gap, max"),
            *("presses twin / robot", "press agreement"),
        ]
    )
    wide = [("wide", found["wide"])] if "wide" in found else []
    for key, family in [*found["families"].items(), *wide, ("all", found)]:
        name = FAMILIES.get(key, key)
        cells = [
            name,
            f"{family['wrist_gap_mean_m'] * 100:.2f} cm",
            f"{family['wrist_gap_max_m'] * 100:.1f} cm",
            f"{family['twin_presses']} / {family['robot_presses']}",
            f"{family['press_agreement']:.3f}",
        ]
        if key in ("wide", "all"):
            cells = [f"**{c}**" if i in (0, 1, 2, 4) else c for i, c in enumerate(cells)]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def learners_block(block: Block, root: Path) -> list[str]:
    """The table of a ``results:learners`` block: ``hgrail-bench bench --learners --json``
    (``file=``), the systems' step times in NumPy and compiled, per system."""
    data = json_file(block, root)
    lines = table_header(
        [
            *("system", "training step: NumPy / compiled µs", "ratio"),
            *("evaluation step: NumPy / compiled µs", "ratio"),
        ]
    )
    for system, s in data["systems"].items():
        e = s["eval"]
        cells = [
            markdown_text(system),
            f"{s['numpy_us_per_step']:.1f} / {s['compiled_us_per_step']:.1f}",
            f"{s['ratio']:.2f}",
            f"{e['numpy_us_per_step']:.1f} / {e['compiled_us_per_step']:.1f}",
            f"{e['ratio']:.2f}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def scale_bench_block(block: Block, root: Path) -> list[str]:
    """The table of a ``results:scale-bench`` block: ``hgrail-bench bench --scale --json``
    (``file=``), each system's cost of an epoch on the paper's world and at each size, its
    growth with the number of buttons and the goal."""
    data = json_file(block, root)
    sizes = [str(n) for n in data["sizes"]]
    lines = table_header(
        [
            "system",
            "paper's world ms/epoch",
            *(f"{n} buttons ms/epoch" for n in sizes),
            "growth",
            "goal",
            f"training ms/epoch, {sizes[0]} / {sizes[-1]} buttons",
            f"evaluation ms, {sizes[0]} / {sizes[-1]} buttons",
        ]
    )
    for system, s in data["systems"].items():
        verdict = "met" if s["meets_goal"] else "missed"
        cells = [
            markdown_text(system),
            f"{s['worlds']['paper']['ms_per_epoch']:,.1f}",
            *(f"{s['worlds'][n]['ms_per_epoch']:,.1f}" for n in sizes),
            f"n^{s['exponent']:.2f}",
            f"n^{s['goal_exponent_at_most']:g} ({verdict})",
            " / ".join(
                f"{s['worlds'][n]['train_ms_per_epoch']:,.1f}" for n in (sizes[0], sizes[-1])
            ),
            " / ".join(f"{s['worlds'][n]['eval_ms']:,.1f}" for n in (sizes[0], sizes[-1])),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def runs_block(block: Block, root: Path) -> list[str]:
    """The table of a ``results:runs`` block: ``hgrail-bench bench --runs ... --json``'s
    timed runs (``file=``, a list of benches or one), one row per benchmark: its command, the
    wall and CPU time (median and range over the benches that timed it), the CartPole-v1
    reference of those benches, what its records gave against the reference entries, and
    its goal."""
    benches = _runs(json_file(block, root))
    names = list(dict.fromkeys(name for bench in benches for name in bench["runs"]))
    lines = table_header(
        [
            *("benchmark", "command", "wall time", "CPU time (user + sys)"),
            *("CartPole-v1 steps/s, same bench", "records against the reference entries"),
            "goal",
        ]
    )
    for name in names:
        timed = [(b, b["runs"][name]) for b in benches if name in b["runs"]]
        if len({run["command"] for _, run in timed}) > 1:
            raise UserError(f"{block.where()}: the benches time {name} with different commands")
        cartpole = [
            rate
            for bench, _ in timed
            for rate in (
                bench["reference"]["before"]["cartpole_v1_steps_per_s"],
                bench["reference"]["after"]["cartpole_v1_steps_per_s"],
            )
        ]
        dates = sorted({bench["date"][:10] for bench, _ in timed})
        wall = _median_range([run["wall_s"] for _, run in timed], unit=" s")
        cells = [
            f"{markdown_text(timed[0][1]['what'])} ({len(timed)} timed, {', '.join(dates)})",
            f"`{timed[0][1]['command']}`",
            f"**{wall}**",
            _median_range([run["cpu_s"] for _, run in timed], unit=" s"),
            _median_range(cartpole),
            matches_text([run.get("matches", {}) for _, run in timed]),
            f"{timed[0][1]['goal_s']:,.0f} s",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def matches_text(found: Sequence[Mapping[str, Any]]) -> str:
    """What timed runs' records gave against the reference entries (``found``: each
    timing's comparison, by system)."""
    counts = [sum(m["seeds_compared"] for m in run.values()) for run in found]
    diverging = [sum(m["diverging_seeds"] for m in run.values()) for run in found]
    if not any(counts):
        return "not compared"
    gaps = [m["largest_relative_diagnostic_gap"] for run in found for m in run.values()]
    each = f", in each of the {len(found)} timings" if len(found) > 1 else ""
    if any(diverging):
        return ", ".join(
            f"{d} of {c} seeds differ in an outcome" for d, c in zip(diverging, counts, strict=True)
        )
    seeds = counts[0] if len(set(counts)) == 1 else sum(counts)
    # A gap of 0 is bit for bit: "within 0" would read as a tolerance.
    diagnostics = f"within {max(gaps):.2g}" if max(gaps) > 0 else "bit for bit"
    return f"all {seeds} seeds identical in every outcome{each} (diagnostics {diagnostics})"
