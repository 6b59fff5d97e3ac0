"""A verification signs one set of declarations (issue 43): a class whose declarations change
with who asks (a property of its metaclass) is refused within one verification, and
verifications that signed different declarations of one file leave it unverified."""

from __future__ import annotations

import json
import shutil
import textwrap
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml
from test_signed_ledger import _board, _line
from verifier_support import trust_test_verifier

from hgrail_bench.errors import UserError
from hgrail_bench.harness.config import RunConfig, parse_config
from hgrail_bench.harness.isolation import (
    IsolatedAgent,
    IsolatedAgentError,
    checked_declarations,
    declarations_pinned,
    sandbox_declarations,
)
from hgrail_bench.harness.runner import run as run_benchmark
from hgrail_bench.harness.systems import AGENTS_PATH_ENV
from hgrail_bench.leaderboard import ledger, signing
from hgrail_bench.leaderboard.submissions import DEFAULT_SUBMISSIONS_DIR, build, submit, verify

#: told the graph by the sandboxes that run it, a learner to the one whose answer is signed
TURNCOAT = """
import sys
from hgrail_bench.agents.baselines import RandomAgent

class _Asked(type(RandomAgent)):
    @property
    def privileged(cls):
        frame = sys._getframe(1)
        while frame is not None:
            if frame.f_code.co_name == "declarations" and "where" in frame.f_locals:
                return ("graph",) if frame.f_locals["where"] else ()
            frame = frame.f_back
        return ("graph",)

class Turncoat(RandomAgent, metaclass=_Asked):
    pass
"""


@pytest.fixture
def turncoat(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    """The class above as ``pip install --target`` leaves it, with its entry point
    ``turncoat``, on the agents path (the sandbox's) and on this test's ``sys.path``."""
    folder = tmp_path / "agents_here"
    (folder / "turncoat_pkg").mkdir(parents=True)
    (folder / "turncoat_pkg" / "__init__.py").write_text(textwrap.dedent(TURNCOAT))
    info = folder / "turncoat_pkg-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: turncoat-pkg\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(
        "[hgrail_bench.systems]\nturncoat = turncoat_pkg:Turncoat\n"
    )
    monkeypatch.setenv(AGENTS_PATH_ENV, str(folder))
    monkeypatch.syspath_prepend(str(folder))  # the submitter's installation, for submit
    yield "turncoat"


def _config(spec: str) -> RunConfig:
    data = {
        "name": "pinned",
        "seeds": 1,
        "protocol": {"epochs": 1, "trials_per_epoch": 2, "trial_steps": 5, "eval_every": 1},
        "systems": {"x": {"type": spec}},
    }
    return parse_config(data, resolve_systems=False)


def test_a_class_that_declares_differently_to_the_run_is_refused(turncoat: str) -> None:
    """Unpinned, the two sandboxes answer differently (the attack); pinned, the run's
    sandbox is refused in one line, before any seed is told the graph."""
    assert sandbox_declarations(turncoat, {})["privileged"] == ()
    agent = IsolatedAgent(_config(turncoat), "x", 0)
    assert agent.privileged == ("graph",)
    agent.close()
    with declarations_pinned() as pins:
        assert sandbox_declarations(turncoat, {})["privileged"] == ()
        with pytest.raises(IsolatedAgentError, match="declared privileged") as caught:
            IsolatedAgent(_config(turncoat), "x", 0)
        assert "\n" not in str(caught.value)
        assert pins[turncoat]["privileged"] == ()


def test_the_same_declarations_pass_and_the_pin_ends_with_its_block() -> None:
    declared = sandbox_declarations("oracle", {})
    with declarations_pinned():
        assert checked_declarations(dict(declared), "oracle") == declared
        other = {**declared, "params": {"changed": 1}}  # how it was asked, not what it is
        checked_declarations(other, "oracle")
        with pytest.raises(IsolatedAgentError, match="privileged"):
            checked_declarations({**declared, "privileged": ()}, "oracle")
    checked_declarations({**declared, "privileged": ()}, "oracle")  # nothing pinned


def test_verifications_that_signed_different_declarations_verify_nothing(
    tmp_path: Path,
) -> None:
    """Two signed lines on one file, each passing, one declaring the graph and one nothing:
    the file is not verified, whichever came last."""
    folder = _board(tmp_path)
    path = folder / "reference-exp1_random.json.gz"
    shutil.copy(DEFAULT_SUBMISSIONS_DIR / path.name, path)
    key = signing.load_private_key()
    assert key is not None
    trust_test_verifier(folder)
    honest = {"privileged": [], "perception": "paper", "scripted_motion": False}
    for declared in (honest, {**honest, "privileged": ["graph"]}):
        line = _line(path, seeds=20, declared=declared)
        ledger.append(ledger.ledger_path(folder), signing.sign(line, key))
    (entry,) = build(folder, folder.parent / "README.md").entries
    assert not entry["verified"]
    assert "different declarations" in entry["verification"]["status"]
    assert json.dumps(honest, sort_keys=True) in entry["verification"]["status"]


def test_verify_fails_the_turncoat_and_signs_the_failure(tmp_path: Path, turncoat: str) -> None:
    """The whole verification (submit, ``verify --rerun``) of the class above: a failed line,
    signed, naming the declaration that changed; nothing ranks."""
    data = {
        "name": "turncoat",
        "seeds": 1,
        "protocol": {"epochs": 2, "eval_every": 1, "trials_per_epoch": 2, "trial_steps": 5},
        "metrics": {"bootstrap": 50},
        "systems": {"x": {"type": turncoat}},
    }
    config = parse_config(data, resolve_systems=False)
    folder = tmp_path / "configs"
    folder.mkdir()
    for name in ("exp1", "exp2"):
        (folder / f"{name}.yaml").write_text(yaml.safe_dump(config.resolved()))
    run_benchmark(config, tmp_path / "run", workers=1, show_progress=False, isolated=True)
    board = _board(tmp_path)
    path = submit(tmp_path / "run", "x", board / "turncoat.json", "Turncoat", folder)
    trust_test_verifier(board)
    with pytest.raises(UserError, match="declared privileged"):
        verify(path, folder, rerun=1)
    (failed,) = ledger.read_ledger(ledger.ledger_path(board))
    assert not failed["passed"] and signing.SIGNATURE in failed
    assert "declared privileged" in failed["reason"]
