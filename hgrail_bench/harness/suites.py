"""Suites: named families of tasks, each task a normal config, run together as one directory.

A suite file (YAML, ``configs/suites/<name>.yaml``) holds::

    purpose: one line saying what the family measures
    defaults: {...}          # raw config data under every task (seeds, protocol, systems)
    tasks:                   # task name -> its config data over the defaults, or
      chain_2: {world: ...}  #   {config: path}, a config file (relative to the suite file)
    random_graphs:           # optional: tasks from the seeded generator (envs/graphs.py)
      split: development     #   development (tuning) or test (reporting only)
      depths: [1, 2, 3]
      per_depth: 2
    generated_worlds:        # optional: generated worlds of graph families (envs/families.py)
      split: test            #   development (tuning) or test (reporting only)
      sizes: [8, 10, 12]     #   buttons
      depths: [2, 4, 6, 8]
      per_family: 2          #   tasks per (size, depth)
      fan_in: 3              #   at most this many preconditions a button
      changes: 3             #   changes of the world over the run: graph, move, graph, ...
      decoys: 1              #   buttons a world that are nobody's precondition (default 0)

A suite's run directory holds ``suite.json`` (the suite's name, purpose and each task's
config hash, checked on resume) and ``tasks/<task>/``, each a normal run directory, so
``report``, ``trace`` and ``compare`` work on every task.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from ..envs.families import FamilyTask, family_tasks
from ..envs.graphs import SPLITS, split_graphs
from ..errors import UserError
from .config import ConfigError, RunConfig, apply_override, parse_config
from .run_dir import RunDir, is_subset
from .shipped import shipped_configs
from .storage import atomic_write_json, load_json, make_output_dir, safe_filename
from .validation import _deep_merge

SUITE_KEYS = {"purpose", "defaults", "tasks", "random_graphs", "generated_worlds"}
RANDOM_KEYS = {"split", "depths", "per_depth"}
GENERATED_KEYS = {"split", "sizes", "depths", "per_family", "fan_in", "changes", "decoys"}
SHORT_SPLIT = {"development": "dev", "test": "test"}  # in task names
# configs/suites/ of the checkout this module runs from (the strict editable install links
# back to it); a suite name is looked up in ./configs/suites/ first.
SHIPPED_SUITES = shipped_configs() / "suites"


@dataclass(frozen=True)
class Suite:
    """A loaded suite: its tasks' configs, validated.

    :param name: the suite's name (its file's stem).
    :param purpose: what the family measures, in one line.
    :param tasks: task name -> its validated config, in the file's order.
    """

    name: str
    purpose: str
    tasks: dict[str, RunConfig]


def find_suite(name_or_file: str) -> Path:
    """A suite file: a path to one, or the name of a suite in ``configs/suites/``."""
    path = Path(name_or_file)
    if path.suffix in (".yaml", ".yml") or path.exists():
        if not path.is_file():
            raise UserError(f"--suite: no suite file {path}")
        return path
    for folder in (Path("configs") / "suites", SHIPPED_SUITES):
        if (folder / f"{name_or_file}.yaml").is_file():
            return folder / f"{name_or_file}.yaml"
    known = sorted(p.stem for p in SHIPPED_SUITES.glob("*.yaml"))
    raise UserError(f"--suite: unknown suite {name_or_file!r} (known: {', '.join(known)})")


def _read_mapping(path: Path, what: str) -> dict[str, Any]:
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as error:
        raise UserError(f"cannot read {what} {path}: {error.strerror}") from None
    except yaml.YAMLError:
        raise UserError(f"{path} is not valid YAML") from None
    if not isinstance(data, dict):
        raise UserError(f"{path} must hold a mapping at the top level")
    return data


def _random_tasks(spec: Any, where: str) -> dict[str, dict[str, Any]]:
    """Task data of the generator's graphs: ``rand_<dev|test>_d<depth>_<k>``."""
    if not isinstance(spec, dict) or set(spec) - RANDOM_KEYS:
        raise UserError(f"{where}: expected a mapping of {', '.join(sorted(RANDOM_KEYS))}")
    split = spec.get("split")
    if split not in SPLITS:
        raise UserError(f"{where}.split: expected one of {', '.join(SPLITS)}, got {split!r}")
    depths, per_depth = spec.get("depths", [1, 2, 3, 4]), spec.get("per_depth", 2)
    if not isinstance(per_depth, int) or per_depth <= 0:
        raise UserError(f"{where}.per_depth: expected a positive integer, got {per_depth!r}")
    if not isinstance(depths, list) or not all(isinstance(d, int) and d > 0 for d in depths):
        raise UserError(f"{where}.depths: expected a list of positive integers, got {depths!r}")
    tasks: dict[str, dict[str, Any]] = {}
    for depth in depths:
        try:
            graphs = split_graphs(split, depth, per_depth)
        except ValueError as error:
            raise UserError(f"{where}.depths: {error}") from None
        for k, graph in enumerate(graphs):
            schedule = [{"from_epoch": 0, "graph": graph.to_mapping()}]
            tasks[f"rand_{SHORT_SPLIT[split]}_d{depth}_{k}"] = {"world": {"schedule": schedule}}
    return tasks


def _positive_ints(spec: dict[str, Any], key: str, default: list[int], where: str) -> list[int]:
    values = spec.get(key, default)
    if (
        not isinstance(values, list)
        or not values
        or not all(type(v) is int and v > 0 for v in values)
    ):
        raise UserError(f"{where}.{key}: expected a list of positive integers, got {values!r}")
    return values


def _count(spec: dict[str, Any], key: str, default: int, low: int, where: str) -> int:
    value = spec.get(key, default)
    if type(value) is not int or value < low:
        raise UserError(f"{where}.{key}: expected an integer from {low}, got {value!r}")
    return value


def _family_task_data(task: FamilyTask) -> dict[str, Any]:
    """A generated task as config data: its layout, its schedule of graphs and moves, and its
    decoys."""
    entries: dict[int, dict[str, Any]] = {}
    for epoch, graph in task.graphs:
        entries.setdefault(epoch, {"from_epoch": epoch})["graph"] = graph.to_mapping()
    for epoch, moved in task.moves:
        entries.setdefault(epoch, {"from_epoch": epoch})["buttons"] = {
            name: list(position) for name, position in moved.items()
        }
    layout = {"buttons": len(task.buttons), "seed": task.layout_seed}
    world: dict[str, Any] = {"layout": layout, "schedule": [entries[e] for e in sorted(entries)]}
    if task.decoys:  # left out without decoys: the config (and its hash) it always was
        world["decoys"] = list(task.decoys)
    return {"world": world}


def _generated_tasks(
    spec: Any, defaults: Mapping[str, Any], where: str
) -> dict[str, dict[str, Any]]:
    """Task data of generated worlds: ``gen_<dev|test>_n<size>_d<depth>_<k>``."""
    if not isinstance(spec, dict) or set(spec) - GENERATED_KEYS:
        raise UserError(f"{where}: expected a mapping of {', '.join(sorted(GENERATED_KEYS))}")
    split = spec.get("split")
    if split not in SPLITS:
        raise UserError(f"{where}.split: expected one of {', '.join(SPLITS)}, got {split!r}")
    sizes = _positive_ints(spec, "sizes", [8], where)
    depths = _positive_ints(spec, "depths", [3], where)
    per_family = _count(spec, "per_family", 2, 1, where)
    fan_in = _count(spec, "fan_in", 3, 1, where)
    changes = _count(spec, "changes", 0, 0, where)
    decoys = _count(spec, "decoys", 0, 0, where)
    protocol = defaults.get("protocol") if isinstance(defaults, dict) else None
    epochs = protocol.get("epochs", 500) if isinstance(protocol, dict) else 500
    tasks: dict[str, dict[str, Any]] = {}
    for size in sizes:
        for depth in depths:
            if depth + decoys >= size:  # a chain of depth d needs d + 1 buttons, no decoy
                continue
            try:
                found = family_tasks(
                    split, size, depth, per_family, fan_in, changes, epochs, decoys
                )
            except ValueError as error:
                raise UserError(f"{where}: {error}") from None
            for k, task in enumerate(found):
                name = f"gen_{SHORT_SPLIT[split]}_n{size}_d{depth}_{k}"
                tasks[name] = _family_task_data(task)
    return tasks


def _task_data(
    name: str, spec: Any, defaults: Mapping[str, Any], folder: Path, where: str
) -> dict[str, Any]:
    """One task's raw config: a referenced config file, or its data over the defaults."""
    if not isinstance(spec, dict):
        raise UserError(f"{where}: expected a mapping (config data, or {{config: path}})")
    if "config" in spec:
        if set(spec) != {"config"}:
            raise UserError(f"{where}: a task naming a config file takes nothing else")
        path = folder / str(spec["config"])
        data = _read_mapping(path, "config")
        data.setdefault("name", path.stem)  # as load_config names it: the same hash
        return data
    return {"name": name, **_deep_merge(copy.deepcopy(dict(defaults)), spec)}


def _task_specs(path: Path, data: Mapping[str, Any]) -> dict[str, Any]:
    """The suite's tasks: those it lists, then the generator's."""
    specs = data.get("tasks") or {}
    if not isinstance(specs, dict):
        raise UserError(f"{path}: tasks: expected a mapping of task name -> config")
    specs = dict(specs)
    generated: dict[str, dict[str, Any]] = {}
    if "random_graphs" in data:
        generated |= _random_tasks(data["random_graphs"], f"{path}: random_graphs")
    if "generated_worlds" in data:
        defaults = data.get("defaults") or {}
        where = f"{path}: generated_worlds"
        generated |= _generated_tasks(data["generated_worlds"], defaults, where)
    for name, spec in generated.items():
        if name in specs:
            raise UserError(f"{path}: task {name!r} is named twice")
        specs[name] = spec
    if not specs:
        raise UserError(f"{path}: no tasks")
    return specs


def load_suite(name_or_file: str, overrides: Sequence[str] = ()) -> Suite:
    """Read and validate a suite: every task's config is parsed (with ``overrides``, as
    ``--set`` on every task), so a bad task fails before anything runs."""
    path = find_suite(name_or_file)
    data = _read_mapping(path, "suite")
    if unknown := sorted(set(data) - SUITE_KEYS):
        raise UserError(
            f"{path}: unknown key {unknown[0]!r} (known: {', '.join(sorted(SUITE_KEYS))})"
        )
    purpose = data.get("purpose")
    if not isinstance(purpose, str) or not purpose.strip():
        raise UserError(f"{path}: purpose: say in one line what the suite measures")
    defaults = data.get("defaults") or {}
    if not isinstance(defaults, dict):
        raise UserError(f"{path}: defaults: expected a mapping of config fields")
    specs = _task_specs(path, data)
    tasks: dict[str, RunConfig] = {}
    for name, spec in specs.items():
        if safe_filename(str(name)) != str(name):
            raise UserError(f"{path}: task name {name!r}: use letters, digits, '_', '.', '-'")
        task = _task_data(str(name), spec, defaults, path.parent, f"{path}: tasks.{name}")
        try:
            for assignment in overrides:
                apply_override(task, assignment)
            tasks[str(name)] = parse_config(task)
        except ConfigError as error:
            raise UserError(f"{path}: tasks.{name}: {error}") from None
    return Suite(name=path.stem, purpose=purpose.strip(), tasks=tasks)


def _prepare(out: Path, suite: Suite) -> None:
    """Create the suite directory, or check that it holds this very suite (to resume)."""
    manifest = {
        "suite": suite.name,
        "purpose": suite.purpose,
        "tasks": {name: config.config_hash() for name, config in suite.tasks.items()},
    }
    path = out / "suite.json"
    if path.exists():
        held = load_json(path)
        if held != manifest and not _is_subset_run(out, suite, held):
            raise UserError(
                f"{out} holds another suite or other tasks ({path}): choose another --out "
                "or delete it"
            )
        return
    if out.exists() and any(out.iterdir()):
        raise UserError(f"{out} exists and is not a suite directory: choose another --out")
    make_output_dir(out)
    atomic_write_json(path, manifest)


def _is_subset_run(out: Path, suite: Suite, held: Mapping[str, Any]) -> bool:
    """Whether ``suite`` is the suite ``out`` holds with fewer systems (``--systems``): the
    same tasks, each task's config a subset of its run directory's (see ``run_dir.is_subset``)."""
    if held.get("suite") != suite.name or list(held.get("tasks", {})) != list(suite.tasks):
        return False
    for name, config in suite.tasks.items():
        if held["tasks"][name] == config.config_hash():
            continue
        task_dir = RunDir(out / "tasks" / name)
        if not task_dir.config_file.exists() or not is_subset(config, task_dir.load_config()):
            return False
    return True


RunTask = Callable[[RunConfig, Path], Mapping[str, Any]]


def run_suite(suite: Suite, out: Path, run_task: RunTask) -> dict[str, dict[str, Any]]:
    """Run (or resume) every task of ``suite`` under ``out/tasks/<task>/``.

    :param run_task: runs one config into one run directory and returns its summary
        (``runner.run`` with the command's workers and progress settings).
    :return: task name -> its summary (``summary.json``).
    """
    _prepare(out, suite)
    return {
        name: dict(run_task(config, out / "tasks" / name)) for name, config in suite.tasks.items()
    }


def select_systems(suite: Suite, wanted: Sequence[str]) -> None:
    """Keep only ``wanted`` systems in every task (``--systems``)."""
    for name, config in suite.tasks.items():
        if unknown := [s for s in wanted if s not in config.systems]:
            raise UserError(
                f"--systems: {', '.join(unknown)} not in task {name} "
                f"(it has: {', '.join(config.systems)})"
            )
        config.systems = {s: config.systems[s] for s in wanted}
