"""Tuning: the shipped tuning suite keeps the protocol's rules, and the readout's choice rule."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from hgrail_bench.analysis.tuning import Setting, choose
from hgrail_bench.cli.main import main
from hgrail_bench.envs.graphs import split_of
from hgrail_bench.harness.config import load_config
from hgrail_bench.harness.suites import load_suite

TUNING = Path(__file__).resolve().parents[1] / "configs" / "tuning"


def _setting(name: str, system: str, task: float, skill: float) -> Setting:
    return Setting(name, system, np.full(4, task), np.full(4, skill), wall_s=1.0)


def test_the_tuning_suite_is_disjoint_from_what_is_reported() -> None:
    """Guards the protocol: tuning seeds and graphs are never the reported ones, and every
    system gets the same number of settings, its defaults among them."""
    suite = load_suite(str(TUNING / "grail.yaml"))
    reported = load_config(TUNING.parent / "exp1.yaml")
    for config in suite.tasks.values():
        assert config.seed != reported.seed
        assert all(split_of(graph) == "development" for _, graph in config.task().schedule.entries)
        types = Counter(str(entry["type"]) for entry in config.systems.values())
        assert len(set(types.values())) == 1, types
        assert all(system in config.systems for system in types)


def test_a_setting_replaces_the_defaults_only_by_more_than_the_margin() -> None:
    settings = [
        _setting("hgrail", "hgrail", 0.50, 0.70),  # objective 0.60
        _setting("hgrail-a", "hgrail", 0.52, 0.70),  # 0.61: within the margin
        _setting("mgrail", "mgrail", 0.30, 0.80),  # 0.55
        _setting("mgrail-b", "mgrail", 0.40, 0.80),  # 0.60: a clear lead
    ]
    chosen = choose(settings, margin=0.02)
    assert chosen["hgrail"].name == "hgrail" and chosen["mgrail"].name == "mgrail-b"
    assert choose(settings, margin=0.0)["hgrail"].name == "hgrail-a"


def test_a_tiny_tuning_suite_runs_and_is_read_out(
    tmp_path: Path, tiny_data: dict[str, Any], capsys: pytest.CaptureFixture[str]
) -> None:
    defaults = {k: v for k, v in tiny_data.items() if k != "name"}
    defaults.update(seeds=1, seed=1000)
    defaults["systems"] = {
        "hgrail": {},
        "hgrail-hidden8": {"type": "hgrail", "skills": {"hidden": 8}},
    }
    suite = {
        "purpose": "a tiny tuning suite",
        "defaults": defaults,
        "random_graphs": {"split": "development", "depths": [1, 2], "per_depth": 1},
    }
    path = tmp_path / "tune.yaml"
    path.write_text(yaml.safe_dump(suite))
    out = tmp_path / "tune"
    assert main(["run", "--suite", str(path), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["tuning", str(out), "--json"]) == 0
    captured = capsys.readouterr()
    readout = json.loads(captured.out)
    progress = captured.err.splitlines()
    assert [line.split(": ")[1].split(",")[0] for line in progress] == [
        "1/2 tasks read done",
        "2/2 tasks read done",
    ]
    assert progress[-1].startswith(f"tuning {out}: 2/2") and "ETA 0:00:00" in progress[-1]
    assert set(readout["settings"]) == {"hgrail", "hgrail-hidden8"}
    assert readout["chosen"]["hgrail"] in readout["settings"]
    # the objective is recomputed from the tasks' summaries: 2 tasks x 1 seed per setting
    expected = []
    for task in ("rand_dev_d1_0", "rand_dev_d2_0"):
        summary = json.loads((out / "tasks" / task / "summary.json").read_text())["systems"]
        got = summary["hgrail-hidden8"]
        expected.append(
            (got["task_competence"]["auc"]["mean"] + got["skill_competence"]["auc"]["mean"]) / 2
        )
    entry = readout["settings"]["hgrail-hidden8"]
    assert entry["runs"] == 2 and entry["objective"] == pytest.approx(np.mean(expected))
    assert main(["tuning", str(out)]) == 0
    assert "hgrail-hidden8" in capsys.readouterr().out


def test_the_readout_refuses_what_is_not_a_finished_suite(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["tuning", str(tmp_path)]) == 2
    assert "not a suite run directory" in capsys.readouterr().err
