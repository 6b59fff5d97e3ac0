"""Commands start fast: the command line, the NumPy systems and the quickstart's config
import neither torch nor Stable-Baselines3 (seconds of imports), and a NumPy system's
records do not depend on whether torch happens to be loaded; the systems that need torch
still resolve, and torch is still seeded for them."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from hgrail_bench.agents.registry import SYSTEMS, TARGETS
from hgrail_bench.harness.config import parse_config
from hgrail_bench.harness.protocol import UnitRun, build_agent
from hgrail_bench.harness.systems import available_systems, resolve_system

QUICKSTART = Path(__file__).resolve().parents[1] / "configs" / "quickstart.yaml"
HEAVY = ("torch", "stable_baselines3", "matplotlib")


def _python(code: str, *args: str) -> str:
    done = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    return done.stdout.strip().splitlines()[-1]


PROBE = f"""
import json, sys
import hgrail_bench.cli.main
from hgrail_bench.harness.config import load_config
from hgrail_bench.harness.protocol import UnitRun
from hgrail_bench.harness.systems import available_systems, resolve_system

for name in sys.argv[2:]:
    assert not resolve_system(name).uses_torch, name
listed = {{source.name: source.target for source in available_systems()}}
config = load_config(sys.argv[1], ["protocol.epochs=1"])
for system in config.systems:
    UnitRun(config, system, 0).run()
print(json.dumps({{"loaded": [m for m in {HEAVY!r} if m in sys.modules], "listed": listed}}))
"""


def _numpy_systems() -> list[str]:
    return [name for name in TARGETS if not SYSTEMS[name].uses_torch]


def test_numpy_systems_and_the_quickstart_import_no_torch() -> None:
    """The command line, every built-in that says it needs no torch, and a run of the
    quickstart's systems: none of them imports torch, SB3 or matplotlib."""
    numpy_systems = _numpy_systems()
    assert {"random", "oracle", "hgrail", "mgrail", "bandit_mdb"} <= set(numpy_systems)
    seen = json.loads(_python(PROBE, str(QUICKSTART), *numpy_systems))
    assert seen["loaded"] == []
    assert seen["listed"]["hgrail_sac"] == "hgrail_bench.agents.grail_sb3:HGrailSB3"


def test_every_builtin_target_is_its_class() -> None:
    listed = {source.name: source.target for source in available_systems()}
    for name in TARGETS:
        cls = SYSTEMS[name]
        assert listed[name] == f"{cls.__module__}:{cls.__qualname__}"
        assert resolve_system(name) is cls
    assert "hgrail_sac" in SYSTEMS and "nonexistent" not in SYSTEMS
    assert list(SYSTEMS) == list(TARGETS)


def test_torch_systems_resolve_and_are_seeded() -> None:
    import torch

    cls = resolve_system("hgrail_sac")
    assert cls.__name__ == "HGrailSB3" and cls.uses_torch
    config = parse_config({"seeds": 1, "systems": {"flat_ppo": {}}})
    build_agent(config, "flat_ppo", 1234)
    assert torch.initial_seed() == 1234


def test_a_numpy_system_keeps_no_torch_state(tiny_data: dict[str, Any]) -> None:
    config = parse_config(tiny_data)
    run = UnitRun(config, "random", 0)
    assert not run.agent.uses_torch
    run.run()
    assert run.final_state is not None and run.final_state["torch_rng"] is None


RECORDS = """
import json, sys
if sys.argv[1] == "torch":
    import torch  # loaded, and seeded differently: a NumPy system must not notice
    torch.manual_seed(99)
from hgrail_bench.harness.config import parse_config
from hgrail_bench.harness.protocol import UnitRun
config = parse_config({"seeds": 1, "protocol": {"epochs": 3, "eval_every": 1},
                       "systems": {"hgrail": {}}})
print(json.dumps(UnitRun(config, "hgrail", 0).run(), sort_keys=True))
"""


@pytest.mark.slow
def test_numpy_records_do_not_depend_on_torch_being_loaded() -> None:
    assert _python(RECORDS, "torch") == _python(RECORDS, "none")


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in TARGETS if SYSTEMS[n].uses_torch])
def test_a_system_that_says_it_uses_torch_does(name: str) -> None:
    """A built-in left at ``uses_torch = True`` (the default) whose module needs no torch
    would make every command that names it pay torch's import: it must say False."""
    probe = "import sys; from hgrail_bench.agents import registry; registry.load(sys.argv[1]);"
    assert _python(probe + "print('torch' in sys.modules)", name) == "True"
