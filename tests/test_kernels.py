"""The compiled kernels (``agents/compiled.py``, ``envs/compiled.py``) against the NumPy
reference path: the same draws and outcomes, floats within a rounding tolerance for the
learners and bit for bit for the world's step and the learners' bookkeeping; the switch
(``hgrail_bench/kernels.py``)."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hgrail_bench import kernels as switch
from hgrail_bench.agents import kernels
from hgrail_bench.agents.base import perceived
from hgrail_bench.agents.hgrail import HGrail, HGrailParams
from hgrail_bench.agents.utility import UtilityParams, UtilitySkills
from hgrail_bench.agents.world_model import WorldModel, WorldModelParams
from hgrail_bench.envs.kinematic import KinematicWorld
from hgrail_bench.envs.task import ButtonTask, apply_presses
from hgrail_bench.envs.world import Perception
from hgrail_bench.errors import UserError
from hgrail_bench.harness.config import RunConfig, parse_config
from hgrail_bench.harness.protocol import UnitRun
from hgrail_bench.harness.runner import run
from hgrail_bench.harness.storage import read_json

#: the built-in systems whose skills run on the kernels
LEARNERS = ("hgrail", "mgrail", "mgrail_chain", "bandit_mdb")
#: the compiled path sums in its own fixed order where NumPy calls BLAS, and NumPy has its
#: own tanh: the floats agree to rounding, relatively (measured: below 1e-15 over 30 epochs)
RTOL = 1e-9


@pytest.fixture(autouse=True)
def _restore_kernels(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    monkeypatch.delenv(kernels.ENV_VAR, raising=False)
    chosen = kernels.active()
    yield
    kernels.use(chosen)


def _config(systems: tuple[str, ...] = LEARNERS) -> RunConfig:
    return parse_config(
        {
            "name": "kernels",
            "seeds": 2,
            "protocol": {"epochs": 4, "trials_per_epoch": 8, "trial_steps": 70, "eval_every": 2},
            "metrics": {"bootstrap": 200},
            "systems": {name: {} for name in systems},
        }
    )


def _records(config: RunConfig, system: str, path: str) -> dict[str, Any]:
    kernels.use(path)
    return UnitRun(config, system, 0).run()


def _floats_close(a: Any, b: Any) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_floats_close(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(_floats_close(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float):
        return bool(np.isclose(a, b, rtol=RTOL, atol=0.0, equal_nan=True))
    return a == b


@pytest.mark.parametrize("system", LEARNERS)
def test_compiled_path_agrees_with_numpy_on_a_short_seed(system: str) -> None:
    config = _config((system,))
    reference, compiled = _records(config, system, "numpy"), _records(config, system, "compiled")
    assert reference["train"] == compiled["train"]  # every goal, target, success, step count
    assert sum(map(sum, reference["train"]["success"])) > 0  # the skills learned something
    for ours, theirs in zip(reference["evals"], compiled["evals"], strict=True):
        for key in ("task", "skill", "task_subgoals", "task_lit_order"):
            assert ours[key] == theirs[key]
        assert _floats_close(ours["scalars"], theirs["scalars"])


def _trained(context: bool, seed: int = 3) -> tuple[UtilitySkills, WorldModel]:
    """Skills with traces and anti-traces, and a world model with transitions."""
    rng = np.random.default_rng(seed)
    n = 4
    model = WorldModel(n, 0.02, WorldModelParams(batch=16), rng)
    skills = UtilitySkills(n, context, UtilityParams(batch=8), rng)
    for _ in range(40):
        d = rng.uniform(0, 0.4, n)
        model.add(d, rng.uniform(-1, 1, 3), d + rng.normal(0, 0.01, n))
    for goal in range(n - 1):  # the last skill has no trace: it falls back
        lit = rng.random(n) < 0.5
        inputs = skills.features(rng.uniform(0, 0.4, (5, n)), lit)
        skills._store(goal, inputs, skills.trace_labels(5), positive=True)
        skills._store(goal, inputs[::-1], np.zeros(5), positive=False)
    return skills, model


def _train_and_act(path: str, context: bool) -> tuple[Any, ...]:
    kernels.use(path)
    skills, model = _trained(context)
    rng = np.random.default_rng(7)
    model.train(rng)
    for goal in range(3):
        skills.train(goal, rng)
    n = skills.n
    distances = rng.uniform(0, 0.4, (n, n))
    lit = rng.random((n, n)) < 0.5
    goals = np.arange(n)
    actions = [
        skills.act(goals[:1], distances[:1], lit[:1], model, True, rng),
        skills.act(goals, distances, lit, model, True, rng),
        skills.act(goals, distances, lit, model, False, rng),
    ]
    state = [*model.net.params, *model.net._m, *skills.nets.params, *skills.nets._v]
    return actions, state, skills.loss, model.loss, rng.random()


@pytest.mark.parametrize("context", [False, True])
def test_kernels_draw_alike_and_agree_to_rounding(context: bool) -> None:
    ref_actions, ref_state, ref_loss, ref_model_loss, ref_next = _train_and_act("numpy", context)
    actions, state, loss, model_loss, next_draw = _train_and_act("compiled", context)
    assert next_draw == ref_next  # the same number of draws from the generator
    for ours, theirs in zip(ref_actions, actions, strict=True):
        np.testing.assert_array_equal(ours, theirs)  # the same candidates chosen
    for ours, theirs in zip(ref_state, state, strict=True):
        np.testing.assert_allclose(theirs, ours, rtol=RTOL, atol=1e-15)
    np.testing.assert_allclose(loss, ref_loss, rtol=RTOL)
    assert model_loss == pytest.approx(ref_model_loss, rel=RTOL)


def test_compiled_tanh_is_within_3_ulp_of_numpys() -> None:
    from hgrail_bench.agents.compiled import tanh_array

    rng = np.random.default_rng(0)
    x = np.concatenate([rng.normal(0, scale, 20_000) for scale in (1e-3, 0.3, 1, 3, 30)])
    near_the_branches = np.linspace(-0.7, 0.7, 20_001)  # 0.625: one fraction to the other
    x = np.concatenate([x, near_the_branches, np.geomspace(1e-300, 25, 20_000)])
    ulps = np.abs(tanh_array(x) - np.tanh(x)) / np.spacing(np.abs(np.tanh(x)))
    assert ulps.max() <= 3
    special = np.array([0.0, -0.0, np.nan, np.inf, -np.inf, 1e-300, -1e-300, 20.0, 710.0])
    np.testing.assert_array_equal(tanh_array(special), np.tanh(special))
    assert list(np.signbit(tanh_array(special))) == list(np.signbit(np.tanh(special)))


def test_the_switch_reads_the_environment_and_refuses_unknown_paths(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    assert kernels.DEFAULT == "compiled"
    monkeypatch.setattr(switch, "_active", None)
    monkeypatch.setenv(kernels.ENV_VAR, "compiled")
    assert kernels.active() == "compiled"
    assert kernels.compiled() is not None
    kernels.use("numpy")
    assert kernels.compiled() is None
    import os

    assert os.environ[kernels.ENV_VAR] == "numpy"  # worker processes follow
    with pytest.raises(UserError, match="HGRAIL_KERNELS"):
        kernels.use("fortran")
    monkeypatch.setattr(switch, "_active", None)
    monkeypatch.setenv(kernels.ENV_VAR, "fast")
    with pytest.raises(UserError, match="numpy, compiled"):
        kernels.active()


def _world_steps(path: str, batch: int, seed: int, graph: str) -> list[np.ndarray]:
    """Every array a kinematic world produces over 600 steps of actions that clip, stall,
    head for the caps (presses, valid or not, and rests on them) and leave the workspace."""
    switch.use(path)
    task = ButtonTask.default(graph)
    world = KinematicWorld(task, batch)
    rng = np.random.default_rng(seed)
    out: list[np.ndarray] = []
    for step in range(600):
        kind = step % 4
        if kind == 0:
            actions = rng.uniform(-1.5, 1.5, (batch, 3))
        elif kind == 1:
            actions = np.round(rng.normal(0, 0.6, (batch, 3)), 1)
        elif kind == 2:  # towards a cap, sometimes past it
            goals = rng.integers(0, task.n, batch)
            towards = world._offsets[np.arange(batch), goals] / task.step_size
            actions = towards * rng.uniform(0.5, 1.2, (batch, 1))
        else:
            actions = rng.choice([-1.0, 1.0, 0.0, -0.0, 1e-300, 3.0], (batch, 3))
        if step % 150 == 149:
            world.reset()
        perception, activated = world.step(actions)
        out += [perception.wrist, perception.offsets, perception.distances, activated]
        out.append(perception.lit)
    return out


@pytest.mark.parametrize(("batch", "graph"), [(1, "G1"), (5, "G1"), (5, "G2"), (3, "independent")])
def test_compiled_world_step_is_bit_for_bit_numpys(batch: int, graph: str) -> None:
    reference = _world_steps("numpy", batch, 11, graph)
    compiled = _world_steps("compiled", batch, 11, graph)
    assert sum(int(a.sum()) for a in reference[3::5]) > 0  # buttons were achieved
    for ours, theirs in zip(reference, compiled, strict=True):
        assert ours.dtype == theirs.dtype
        assert ours.tobytes() == theirs.tobytes()


@pytest.mark.parametrize("graph", ["G1", "G2", "independent"])
def test_compiled_press_rule_is_apply_presses_on_every_state(graph: str) -> None:
    from hgrail_bench.envs.compiled import light

    preconditions = ButtonTask.default(graph).schedule.graph_at(0).preconditions
    n = len(preconditions)
    states = (np.arange(2**n)[:, None] >> np.arange(n)) & 1 == 1  # every lit state
    lit = np.repeat(states, 2**n, axis=0)  # x every press set
    pressed = np.tile(states, (2**n, 1))
    expected = apply_presses(lit, pressed, preconditions)
    activated = np.empty_like(lit)
    lit_after = lit.copy()
    light(pressed, lit_after, preconditions, activated)
    np.testing.assert_array_equal(activated, expected)
    np.testing.assert_array_equal(lit_after, lit | expected)
    assert expected.any()
    assert (pressed & ~expected).any() == preconditions.any()  # blocked presses where it can


def test_compiled_observe_is_bit_for_bit_numpys() -> None:
    inputs: dict[str, list[np.ndarray]] = {}
    for path in kernels.KERNELS:
        kernels.use(path)
        for context in (False, True):
            skills, model = _trained(context)
            system = HGrail.__new__(HGrail)  # only the fields _observe_skill reads
            system.world_model, system.skills, system._inputs = model, skills, []
            system.params = HGrailParams()
            rng = np.random.default_rng(5)
            for step in range(30):
                d = rng.uniform(0, 0.4, (1, skills.n))
                lit = rng.random((1, skills.n)) < 0.5
                seen = Perception(np.zeros((1, 3)), np.zeros((1, skills.n, 3)), d, lit)
                after = Perception(seen.wrist, seen.offsets, d + rng.normal(0, 0.01, d.shape), lit)
                system._observe_skill(step % skills.n, seen, rng.uniform(-1, 1, 3), after, lit[0])
            inputs.setdefault(path, []).extend(
                [*system._inputs, model.inputs, model.targets, skills.seen]
            )
            inputs[path].append(np.array([model.writes, model.size]))
            inputs[path] += [skills.seen_writes, skills.seen_size]
    for ours, theirs in zip(inputs["numpy"], inputs["compiled"], strict=True):
        assert ours.tobytes() == theirs.tobytes()


def test_hidden_fields_are_nan_and_read_only() -> None:
    world = KinematicWorld(ButtonTask.default(), 2)
    seen = perceived(world.perceive(), "paper")
    assert np.isnan(seen.wrist).all() and np.isnan(seen.offsets).all()
    assert seen.wrist.shape == (2, 3) and seen.offsets.shape == (2, 6, 3)
    with pytest.raises(ValueError, match="read-only"):
        seen.wrist[0, 0] = 1.0
    np.testing.assert_array_equal(seen.distances, world.perceive().distances)


@pytest.mark.slow  # two worker processes start (tests/test_runner.py, run with
# HGRAIL_KERNELS=compiled, covers the same)
def test_compiled_records_do_not_depend_on_the_worker_count(tmp_path: Path) -> None:
    kernels.use("compiled")  # and so the worker processes, through the environment
    config = _config(("bandit_mdb",)).model_copy(update={"seeds": 2})
    run(config, tmp_path / "one", workers=1, show_progress=False)
    run(config, tmp_path / "two", workers=2, show_progress=False)
    for system in ("bandit_mdb",):
        for k in range(2):
            name = Path("raw") / system / f"seed_{k:03d}.json"
            assert read_json(tmp_path / "one" / name) == read_json(tmp_path / "two" / name)


def test_bench_learners_prints_both_paths_their_ratio_and_the_references(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from hgrail_bench.cli.main import main

    kernels.use("numpy")
    assert main(["bench", "--learners", "--epochs", "1", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result["systems"]) == set(LEARNERS)
    for timed in result["systems"].values():
        for block in (timed, timed["eval"], timed["train_step_wall"]):
            assert block["numpy_us_per_step"] > 0 and block["compiled_us_per_step"] > 0
            # the ratio of the unrounded times, which the printed figures (to 0.1 us) bound
            numpy_us, compiled_us = block["numpy_us_per_step"], block["compiled_us_per_step"]
            low, high = (
                (numpy_us - 0.05) / (compiled_us + 0.05),
                (numpy_us + 0.05) / (compiled_us - 0.05),
            )
            assert low - 0.005 <= block["ratio"] <= high + 0.005
        assert timed["relative"]["compiled"]["train"]["in_cartpole_steps"] > 0
    assert result["reference"]["cartpole_v1_steps_per_s"] > 0
    assert kernels.active() == "numpy"  # the bench put the path back


def test_a_cached_kernel_is_recompiled_when_a_file_it_compiles_in_changes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import importlib

    dependency = tmp_path / "dependency.py"
    dependency.write_text("SCALE = 2.0\n")
    (tmp_path / "cached_kernel.py").write_text(
        "from numba import njit\n"
        "from dependency import SCALE\n\n\n"
        "@njit(cache=True)\n"
        "def scaled(x):\n"
        "    return x * SCALE\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    module = importlib.import_module("cached_kernel")
    assert module.scaled(1.0) == 2.0  # compiled, and its index written
    index = Path(module.scaled._cache._cache_file._index_path)
    sources = (module.__file__, dependency)
    switch.refresh_cache([module.scaled], sources)  # no digest yet: dropped once
    assert not index.exists()
    assert module.scaled(1) == 2.0  # another signature: the index is written again
    assert index.exists()
    switch.refresh_cache([module.scaled], sources)
    assert index.exists()  # the sources are as they were: the cache stays
    dependency.write_text("SCALE = 3.0\n")
    switch.refresh_cache([module.scaled], sources)
    assert not index.exists()  # stale: a new process compiles it anew


def test_the_learners_kernels_call_no_blas(
    blas_calls: Callable[[str, Sequence[str]], tuple[int, list[str]]],
) -> None:
    """The compiled path's products are loops in a fixed order, not BLAS, whose kernels (and
    so the last digits) OpenBLAS picks by CPU: what the metrics read is the same on any CPU."""
    setup = f"""
import tempfile
from pathlib import Path
from hgrail_bench.harness.config import parse_config
from hgrail_bench.harness.runner import run

protocol = {{"epochs": 2, "eval_every": 1, "trials_per_epoch": 2, "trial_steps": 10}}
systems = {{name: {{}} for name in {list(LEARNERS)!r}}}
config = parse_config({{"name": "probe", "seeds": 1, "protocol": protocol, "systems": systems}})
run(config, Path(tempfile.mkdtemp()) / "run", workers=1, show_progress=False)
"""
    modules = [
        "hgrail_bench.agents.compiled",
        "hgrail_bench.envs.compiled",
        "hgrail_bench.harness.compiled_trial",
    ]
    compiled, found = blas_calls(setup, modules)
    assert compiled >= 10, "the kernels were not used"
    assert found == []
