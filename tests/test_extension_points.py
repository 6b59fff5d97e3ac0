"""Extending the benchmark is one entry per extension (``docs/development.md``, "Extending:
one place each"): a toy backend added to ``BACKENDS`` and a toy metric added to ``METRICS``,
each as one entry in the source of a temporary copy of the package, as a contributor would
add them, reach every place that reads them: the config's ``backend:``, every verb's
``--backend`` (``bench`` then says it has no timing tool for it), the Gymnasium
registration, a run on the backend with its calibration in the manifest, the metric in the
run's summary, the run report and the leaderboard's columns. The protocol's K and T are
defined once too."""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest

from hgrail_bench.envs import backends, task
from hgrail_bench.harness import metrics
from hgrail_bench.harness.config import ProtocolConfig

ROOT = Path(__file__).resolve().parents[1]

TOY_BACKEND = """"toy": Backend(
        make=lambda task, batch_size, **kwargs: KinematicWorld(task, batch_size),
        batched=True,
        calibration="toy-1",
        calibration_before_names="toy-0",
        gym_id="ToyButtons-v0",
        steps_per_s=1e6,
    )"""
TOY_METRIC = """Metric(
        "last", "last", 2, ": last evaluation", compute=lambda curve: float(curve.values[-1])
    )"""

#: run in the copy: what the rest of the suite makes of the two entries, as JSON
PROBE = """
import contextlib, io, json, sys
from pathlib import Path

import gymnasium as gym
import yaml

import hgrail_bench
from hgrail_bench.cli.main import build_parser, main
from hgrail_bench.harness.config import parse_config
from hgrail_bench.leaderboard.tables import table_columns

out = Path(sys.argv[1])
found = {"package": hgrail_bench.__file__}
parser = build_parser()
found["choices"] = [
    parser.parse_args([*verb, "--backend", "toy"]).backend
    for verb in (["run", "quickstart"], ["evaluate", "somewhere"], ["bench"])
]
found["bench"] = main(["bench", "--backend", "toy"])
env = gym.make("hgrail_bench/ToyButtons-v0")
env.reset(seed=0)
env.step(env.action_space.sample())
found["gym"] = [env.spec.kwargs, env.spec.max_episode_steps]
protocol = {"epochs": 2, "eval_every": 1, "trials_per_epoch": 2, "trial_steps": 5}
config = {"name": "toy", "backend": "toy", "seeds": 2, "protocol": protocol,
          "systems": {"random": {}, "oracle": {}}}
found["config"] = parse_config(config).backend
(out / "toy.yaml").write_text(yaml.safe_dump(config))
run = out / "run"
found["run"] = main(["run", str(out / "toy.yaml"), "--out", str(run), "--quiet", "--workers", "1"])
found["calibration"] = json.loads((run / "manifest.json").read_text())["calibration"]
summary = json.loads((run / "summary.json").read_text())["systems"]
found["summary"] = {name: s["task_competence"].get("last") for name, s in summary.items()}
found["records"] = {
    name: [json.loads(f.read_text())["evals"][-1]["task"] for f in sorted(run.glob(seeds))]
    for name in summary
    for seeds in [f"raw/{name}/seed_*.json"]
}
report = io.StringIO()
with contextlib.redirect_stdout(report):
    main(["report", str(run), "--markdown"])
found["report"] = report.getvalue()
found["leaderboard"] = [header for header, _ in table_columns(change=False, depths=[])]
print(json.dumps(found))
"""


def _add_entry(path: Path, name: str, entry: str) -> None:
    """``entry`` as the last item of the literal that module ``path`` assigns to ``name``: the
    one edit a contributor makes."""
    source = path.read_text()
    literal = next(
        node.value
        for node in ast.parse(source).body
        if isinstance(node, ast.AnnAssign)
        and isinstance(node.target, ast.Name)
        and node.target.id == name
    )
    assert isinstance(literal, ast.Dict | ast.Tuple) and literal.end_lineno is not None
    lines = source.splitlines(keepends=True)
    closing = lines[literal.end_lineno - 1]
    assert closing.strip() in ("}", ")"), f"{path}: {name} does not end on its own line"
    lines.insert(literal.end_lineno - 1, f"    {entry},\n")
    path.write_text("".join(lines))


def _copy_package(into: Path) -> None:
    """The package's source (its folders and the links between them), without caches."""
    for name in ("hgrail_bench", "envs", "agents"):
        if (ROOT / name).is_dir() and not (ROOT / name).is_symlink():
            shutil.copytree(
                ROOT / name,
                into / name,
                symlinks=True,
                ignore=shutil.ignore_patterns("__pycache__"),
            )


def _source(copy: Path, module: str) -> Path:
    """Where the copy holds ``module`` (``hgrail_bench.envs.backends``)."""
    return copy.joinpath(*module.split(".")).with_suffix(".py")


def test_a_backend_and_a_metric_are_one_entry_each(tmp_path: Path) -> None:
    copy = tmp_path / "src"
    _copy_package(copy)
    _add_entry(_source(copy, backends.__name__), "BACKENDS", TOY_BACKEND)
    _add_entry(_source(copy, metrics.__name__), "METRICS", TOY_METRIC)
    environment = {**os.environ, "PYTHONPATH": str(copy), "HGRAIL_KERNELS": "numpy"}
    done = subprocess.run(
        [sys.executable, "-c", PROBE, str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
        env=environment,
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr
    found = json.loads(done.stdout.splitlines()[-1])
    assert Path(found["package"]).is_relative_to(copy)  # the copy ran, not the checkout
    # the backend: every --backend, the Gymnasium registration, the config, a run
    assert found["choices"] == ["toy", "toy", "toy"]
    assert found["bench"] == 2 and "there is no bench of this backend" in done.stderr
    assert found["gym"] == [{"backend": "toy"}, task.EPOCH_STEPS]
    assert found["config"] == "toy" and found["run"] == 0
    assert found["calibration"] == "toy-1"
    # the metric: each seed's last evaluation, aggregated over seeds like any other metric
    for name, last in found["summary"].items():
        per_seed = [sum(outcomes) / len(outcomes) for outcomes in found["records"][name]]
        assert last is not None and last["per_seed"] == per_seed
        assert last["mean"] == pytest.approx(sum(per_seed) / len(per_seed))
    assert "| last |" in found["report"]
    assert "task competence: last evaluation" in found["leaderboard"]


def test_the_protocol_s_epoch_is_defined_once() -> None:
    protocol = ProtocolConfig()
    assert (protocol.trials_per_epoch, protocol.trial_steps) == (
        task.TRIALS_PER_EPOCH,
        task.TRIAL_STEPS,
    )
    assert task.EPOCH_STEPS == task.TRIALS_PER_EPOCH * task.TRIAL_STEPS
    for spec in backends.BACKENDS.values():
        assert gym.spec(f"hgrail_bench/{spec.gym_id}").max_episode_steps == task.EPOCH_STEPS
    assert gym.spec("hgrail_bench/ButtonOptions-v0").max_episode_steps == task.TRIALS_PER_EPOCH
