"""Systems from anywhere: import paths, entry points of installed distributions, one-line
errors naming the config field, the code identity a run records, and learners that cannot
reach the graph."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hgrail_bench.agents.base import TaskView
from hgrail_bench.agents.hgrail import HGrail
from hgrail_bench.agents.registry import SYSTEMS
from hgrail_bench.cli.main import main
from hgrail_bench.envs.world import Perception
from hgrail_bench.harness.config import ConfigError, parse_config
from hgrail_bench.harness.protocol import UnitRun, build_agent
from hgrail_bench.harness.run_dir import RunDir
from hgrail_bench.harness.systems import available_systems, resolve_system
from hgrail_bench.leaderboard.agent_checker import find_graph

PLUGIN = '''
import numpy as np
from hgrail_bench.agents.baselines import RandomAgent


class Plugged(RandomAgent):
    """Uniform goals, from an installed plug-in."""


class Broken:
    pass
'''


@pytest.fixture
def plugin(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    """A distribution ``plugged-agents 1.2.3`` installed in a folder on ``sys.path``, which
    registers ``plugged`` (and ``broken``, not an agent) in ``hgrail_bench.systems``."""
    (tmp_path / "plugged_agents.py").write_text(PLUGIN)
    info = tmp_path / "plugged_agents-1.2.3.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: plugged-agents\nVersion: 1.2.3\n")
    (info / "top_level.txt").write_text("plugged_agents\n")
    (info / "entry_points.txt").write_text(
        "[hgrail_bench.systems]\nplugged = plugged_agents:Plugged\n"
        "broken = plugged_agents:Broken\nmissing = plugged_agents_gone:Agent\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "plugged_agents"
    sys.modules.pop("plugged_agents", None)


def _config(**system: Any) -> dict[str, Any]:
    return {"seeds": 1, "protocol": {"epochs": 2, "eval_every": 1}, "systems": {"mine": system}}


def test_import_path_and_entry_point_resolve(plugin: str) -> None:
    by_path = parse_config(_config(type="plugged_agents:Plugged", actions="reach"))
    assert by_path.system_params("mine") == {"actions": "reach"}
    assert by_path.system_code("mine") == {
        "distribution": "plugged-agents",
        "version": "1.2.3",
        "commit": None,  # not in a git checkout
    }
    by_name = parse_config(_config(type="plugged"))
    assert resolve_system("plugged").__name__ == "Plugged"
    assert UnitRun(by_name, "mine", 0).run()["epochs_done"] == 2
    sources = {s.name: s for s in available_systems()}
    assert sources["plugged"].origin == "entry point"
    assert sources["plugged"].distribution == "plugged-agents"
    assert sources["hgrail"].origin == "built-in"


@pytest.mark.parametrize(
    ("system", "message"),
    [
        ({"type": "nosuch"}, "systems.mine.type: unknown system 'nosuch' (known: "),
        ({"type": "no_such_module:Agent"}, "cannot import 'no_such_module' (ModuleNotFound"),
        ({"type": "plugged_agents:Nope"}, "module 'plugged_agents' has no attribute 'Nope'"),
        ({"type": "plugged_agents:Broken"}, "'plugged_agents:Broken' is not an agent"),
        ({"type": "broken"}, "'broken' is not an agent"),
        ({"type": "missing"}, "entry point 'missing' of plugged-agents"),
        ({"type": "hgrail_bench.agents.base:Agent"}, "is abstract (it does not implement act"),
        ({"type": "plugged_agents:Plugged", "speed": 3}, "systems.mine.speed: Extra inputs"),
    ],
)
def test_bad_types_are_one_line_errors(plugin: str, system: dict, message: str) -> None:
    with pytest.raises(ConfigError) as caught:
        parse_config(_config(**system))
    assert message in str(caught.value) and "\n" not in str(caught.value)


def test_cli_errors_exit_2(plugin: str, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    config = tmp_path / "c.yaml"
    config.write_text(json.dumps(_config(type="plugged_agents:Broken")))
    assert main(["run", str(config), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("hgrail-bench run: error: systems.mine.type: ") and err.count("\n") == 1


def test_systems_command_lists_where_each_is_from(
    plugin: str, capsys: pytest.CaptureFixture
) -> None:
    assert main(["systems"]) == 0
    out = capsys.readouterr().out
    assert "plugged_agents:Plugged" in out and "plugged-agents 1.2.3" in out
    assert "hgrail_bench.agents.hgrail:HGrail" in out and "built-in" in out


def test_manifest_records_code_identity(plugin: str, tmp_path: Path) -> None:
    config = parse_config(_config(type="plugged"))
    RunDir(tmp_path / "run").prepare(config)
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert manifest["systems"]["mine"] == {
        "type": "plugged",
        "code": {"distribution": "plugged-agents", "version": "1.2.3", "commit": None},
    }
    resolved = parse_config(config.resolved())  # a resolved config parses again, unchanged
    assert resolved.resolved() == config.resolved()


def test_code_identity_is_not_part_of_the_config_hash(tiny_data: dict[str, Any]) -> None:
    config = parse_config(tiny_data)
    moved = config.resolved()
    moved["systems"]["random"]["code"] = {"distribution": "x", "version": "9", "commit": None}
    assert parse_config(moved).config_hash() == config.config_hash()
    own = config.system_code("oracle")
    assert own is not None and own["distribution"] == "hgrail-bench"


@pytest.mark.parametrize("system", list(SYSTEMS))
def test_learners_cannot_reach_the_graph(system: str) -> None:
    """Agents get a TaskView (names, step size, perception mode) and no learner holds a
    graph, schedule or task after a run; only a privileged system is told the graph."""
    params = {"flat_ppo": {"n_steps": 16, "batch_size": 8}}.get(system, {})
    config = parse_config(
        {
            "seeds": 1,
            "protocol": {"epochs": 1, "trials_per_epoch": 2, "trial_steps": 5},
            "systems": {system: params},
        }
    )
    agent = build_agent(config, system, 0)
    assert isinstance(agent.task, TaskView) and not hasattr(agent.task, "schedule")
    run = UnitRun(config, system, 0)
    run.run()
    if "graph" in run.agent.privileged:
        assert system == "oracle"
    else:
        assert find_graph(run.agent) is None


def test_paper_perception_is_distances_and_lit_only(monkeypatch: pytest.MonkeyPatch) -> None:
    """The GRAIL systems follow the paper's perception: they get (d, s), the rest NaN."""
    seen: list[Perception] = []
    act = HGrail.act

    def spy(self: HGrail, goals: np.ndarray, perception: Perception, *rest: Any) -> np.ndarray:
        seen.append(perception)
        return act(self, goals, perception, *rest)

    monkeypatch.setattr(HGrail, "act", spy)
    tiny = {"epochs": 1, "trials_per_epoch": 1, "trial_steps": 3}
    config = parse_config({"seeds": 1, "protocol": tiny, "systems": {"hgrail": {}, "oracle": {}}})
    run = UnitRun(config, "hgrail", 0)
    assert run.agent.task.perception == "paper"
    run.run()
    assert seen and all(np.isnan(p.offsets).all() and np.isnan(p.wrist).all() for p in seen)
    assert all(np.isfinite(p.distances).all() and p.lit.dtype == bool for p in seen)
    assert UnitRun(config, "oracle", 0).agent.task.perception == "vector"
