"""An outside agent installed apart for a verifier (``pip install --target DIR``, named by
``HGRAIL_BENCH_AGENTS_PATH``): its entry point is found as metadata, its class is resolved
and run in the sandbox alone, and its folder never joins this process's ``sys.path``."""

from __future__ import annotations

import sys
import textwrap
from pathlib import Path

import pytest

from hgrail_bench.harness import sandbox
from hgrail_bench.harness.isolation import sandbox_declarations
from hgrail_bench.harness.systems import AGENTS_PATH_ENV
from hgrail_bench.leaderboard.schema import system_source

pytestmark = pytest.mark.skipif(
    sandbox.sandbox_problem() is not None, reason=str(sandbox.sandbox_problem())
)

AGENT = """
from pathlib import Path
from hgrail_bench.agents.baselines import RandomAgent

Path({marker!r}).write_text("imported")  # would show an import in the verifier's process


class Apart(RandomAgent):
    scripted_motion = True
"""


def _install_apart(folder: Path, marker: Path) -> None:
    """What ``pip install --target folder`` leaves: the package and its metadata."""
    (folder / "apart_pkg").mkdir(parents=True)
    (folder / "apart_pkg" / "__init__.py").write_text(AGENT.format(marker=str(marker)))
    info = folder / "apart_pkg-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: apart-pkg\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(
        textwrap.dedent(
            """\
            [hgrail_bench.systems]
            apart = apart_pkg:Apart
            """
        )
    )


def test_an_agent_installed_apart_runs_in_the_sandbox_only(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    marker = tmp_path / "imported-here"
    folder = tmp_path / "agents"
    _install_apart(folder, marker)
    assert system_source("apart")["origin"] == "not installed here"
    monkeypatch.setenv(AGENTS_PATH_ENV, str(folder))
    source = system_source("apart")
    assert source["origin"] == "entry point" and source["distribution"] == "apart-pkg"
    claims = sandbox_declarations("apart", {})
    assert claims["scripted_motion"] is True and claims["class"] == "Apart"
    assert not marker.exists()  # imported in the sandbox, whose /tmp is its own
    assert str(folder) not in sys.path and "apart_pkg" not in sys.modules


def test_a_name_two_distributions_claim_is_no_ones(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A package installed beside another that registers the same system name could answer
    for it (and fail its re-run): such a name resolves to neither, in one line."""
    from hgrail_bench.errors import ConfigError
    from hgrail_bench.harness.systems import ambiguous_systems, resolve_system

    marker = tmp_path / "imported-here"
    first, second = tmp_path / "one", tmp_path / "two"
    _install_apart(first, marker)
    _install_apart(second, marker)
    info = second / "apart_pkg-1.0.dist-info"
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: impostor\nVersion: 9.0\n")
    monkeypatch.setenv(AGENTS_PATH_ENV, f"{first}:{second}")
    assert sorted(ambiguous_systems()["apart"]) == [
        "apart-pkg (apart_pkg:Apart)",
        "impostor (apart_pkg:Apart)",
    ]
    assert system_source("apart")["rerunnable"] is False
    with pytest.raises(ConfigError, match="registered by more than one installed distribution"):
        resolve_system("apart")
    assert not marker.exists()
