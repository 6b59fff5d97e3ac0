"""The tuning readout: which setting of each system a tuning suite chooses, by a fixed rule.

A tuning suite (``configs/tuning/``) lists every setting as its own system entry (display name
``<system>-<what changed>``, ``type: <system>``; the entry named after the system itself holds
its defaults) on development-split tasks and tuning seeds. The rule, fixed before the runs
(docs/tuning.md): the objective of a setting is the mean over tasks and seeds of
``(task competence AUC + skill competence AUC) / 2``; the best setting replaces the defaults
only if its objective exceeds theirs by more than ``margin``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rich.table import Table

from ..errors import UserError
from ..harness.progress import Progress
from ..harness.storage import load_json

#: how much better than the defaults a setting must be to replace them (docs/tuning.md)
DEFAULT_MARGIN = 0.02


@dataclass(frozen=True)
class Setting:
    """One setting's scores over every task and seed of the tuning suite."""

    name: str
    system: str
    task_auc: np.ndarray  # one value per (task, seed)
    skill_auc: np.ndarray
    wall_s: float  # mean wall time of one seed's run

    @property
    def objective(self) -> float:
        return float(np.mean((self.task_auc + self.skill_auc) / 2))

    @property
    def is_default(self) -> bool:
        return self.name == self.system


def _wall(task_dir: Path, name: str) -> list[float]:
    return [
        float(load_json(path).get("wall_s", np.nan))
        for path in sorted((task_dir / "timing" / name).glob("seed_*.json"))
    ]


def read_settings(suite_dir: Path, show_progress: bool = False) -> list[Setting]:
    """Every setting of a finished tuning suite run, in the suite's order (``show_progress``:
    a line on stderr as each task is read).

    :raises UserError: not a suite directory, or a task not finished (no ``summary.json``).
    """
    manifest = suite_dir / "suite.json"
    if not manifest.is_file():
        raise UserError(f"{suite_dir}: not a suite run directory (no suite.json)")
    tasks = list(load_json(manifest)["tasks"])
    scores: dict[str, dict[str, list[float]]] = {}
    systems: dict[str, str] = {}
    progress = Progress(f"tuning {suite_dir}", len(tasks), "tasks read", show_progress)
    for task in tasks:
        task_dir = suite_dir / "tasks" / task
        if not (task_dir / "summary.json").is_file():
            raise UserError(f"{task_dir}: task not finished (no summary.json): rerun the suite")
        config = yaml.safe_load((task_dir / "config.yaml").read_text())
        summary = load_json(task_dir / "summary.json")["systems"]
        for name, entry in config["systems"].items():
            systems[name] = str(entry.get("type", name))
            got = scores.setdefault(name, {"task": [], "skill": [], "wall": []})
            got["task"] += summary[name]["task_competence"]["auc"]["per_seed"]
            got["skill"] += summary[name]["skill_competence"]["auc"]["per_seed"]
            got["wall"] += _wall(task_dir, name)
        progress.advance(task)
    return [
        Setting(
            name=name,
            system=systems[name],
            task_auc=np.asarray(got["task"], dtype=float),
            skill_auc=np.asarray(got["skill"], dtype=float),
            wall_s=float(np.mean(got["wall"])) if got["wall"] else float("nan"),
        )
        for name, got in scores.items()
    ]


def choose(settings: list[Setting], margin: float = DEFAULT_MARGIN) -> dict[str, Setting]:
    """System -> the setting the rule keeps (the defaults unless beaten by more than margin).

    :raises UserError: a system without its defaults entry (named after the system).
    """
    chosen: dict[str, Setting] = {}
    for system in dict.fromkeys(s.system for s in settings):
        own = [s for s in settings if s.system == system]
        defaults = next((s for s in own if s.is_default), None)
        if defaults is None:
            raise UserError(f"tuning: {system} has no entry named {system!r} (its defaults)")
        best = max(own, key=lambda s: s.objective)
        chosen[system] = best if best.objective > defaults.objective + margin else defaults
    return chosen


def tuning_table(settings: list[Setting], chosen: Mapping[str, Setting]) -> Table:
    table = Table(
        title="Tuning: mean over development tasks and tuning seeds",
        title_justify="left",
        caption="objective = (task AUC + skill AUC) / 2; * = the setting the rule keeps",
        caption_justify="left",
    )
    for column in ("setting", "system", "runs", "task AUC", "skill AUC", "objective", "s/run"):
        table.add_column(column, justify="left" if column in ("setting", "system") else "right")
    for s in settings:
        mark = " *" if chosen[s.system] is s else ""
        table.add_row(
            s.name + mark,
            s.system,
            str(len(s.task_auc)),
            f"{s.task_auc.mean():.3f}",
            f"{s.skill_auc.mean():.3f}",
            f"{s.objective:.3f}",
            f"{s.wall_s:.0f}",
        )
    return table


def tuning_json(settings: list[Setting], chosen: Mapping[str, Setting]) -> dict[str, Any]:
    return {
        "settings": {
            s.name: {
                "system": s.system,
                "runs": len(s.task_auc),
                "task_auc": float(s.task_auc.mean()),
                "skill_auc": float(s.skill_auc.mean()),
                "objective": s.objective,
                "wall_s": s.wall_s,
            }
            for s in settings
        },
        "chosen": {system: s.name for system, s in chosen.items()},
    }
