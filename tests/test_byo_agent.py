"""docs/byo_agent.md, run: every command of its ```bash blocks, in order, on a tiny
experiment 1, with the example package installed from examples/novelty_agent; then the
submission on the leaderboard with its code identity, and mypy resolving the suite from the
example package (what editors need)."""

from __future__ import annotations

import importlib.util
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from hgrail_bench.cli.main import main
from hgrail_bench.leaderboard import schema as leaderboard_schema
from hgrail_bench.leaderboard import submissions as leaderboard
from hgrail_bench.leaderboard.agent_checker import CONTRACTS

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "byo_agent.md"
EXAMPLE = ROOT / "examples" / "novelty_agent"
SUBMISSIONS = ROOT / "leaderboard" / "submissions"
#: committed exp1_robot references (small files) copied beside the tiny exp1 references
ROBOT_REFERENCES = ("reference-exp1_robot_oracle.json.gz", "reference-exp1_robot_random.json.gz")
#: experiment 1 shrunk to seconds: the doc's commands run against this as configs/exp1.yaml
TINY_EXP1 = {
    "name": "exp1",
    "seeds": 1,
    "world": {"schedule": [{"from_epoch": 0, "graph": "G1"}]},
    "protocol": {"epochs": 2, "trials_per_epoch": 2, "trial_steps": 10, "eval_every": 1},
    "metrics": {"bootstrap": 50},
    "systems": {"mgrail": {}, "bandit_mdb": {}, "hgrail": {}},
}


def doc_commands() -> list[str]:
    blocks = re.findall(r"```bash\n(.*?)```", DOC.read_text(), flags=re.S)
    lines = [line.strip() for block in blocks for line in block.splitlines()]
    return [line for line in lines if line and not line.startswith("#")]


def install_example(site: Path, tmp: Path) -> None:
    """What ``pip install -e examples/novelty_agent`` does for the test: the package and its
    entry points, installed into a folder of its own on sys.path (the test environment's
    packages are left as they are)."""
    source = tmp / "novelty_agent"
    shutil.copytree(EXAMPLE, source, ignore=shutil.ignore_patterns("build", "*.egg-info"))
    pip = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation"]
    subprocess.run(
        [*pip, "--target", str(site), str(source)],
        check=True,
        capture_output=True,
    )


@pytest.fixture
def sandbox(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A working directory with a tiny configs/exp1.yaml as the official protocol and its own
    leaderboard/submissions/."""
    (tmp_path / "configs").mkdir()
    (tmp_path / "configs" / "exp1.yaml").write_text(yaml.safe_dump(TINY_EXP1))
    # exp1_robot's official config, for its committed references that the test copies in
    shutil.copy(ROOT / "configs" / "exp1_robot.yaml", tmp_path / "configs")
    (tmp_path / "leaderboard" / "submissions").mkdir(parents=True)
    monkeypatch.setattr(leaderboard_schema, "DEFAULT_OFFICIAL_DIR", tmp_path / "configs")
    monkeypatch.setattr(
        leaderboard_schema, "DEFAULT_SUBMISSIONS_DIR", tmp_path / "leaderboard" / "submissions"
    )
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_walk_through(
    sandbox: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    commands = doc_commands()
    assert commands[0].startswith("pip install -e examples/novelty_agent")
    assert [c.split()[1] for c in commands[1:]] == [
        "systems",
        "check-agent",
        "run",
        "report",
        "compare",
        "submit",
        "verify",
        "leaderboard",
    ]
    site = sandbox / "site"
    install_example(site, sandbox)
    monkeypatch.syspath_prepend(str(site))
    # the leaderboard's references of the (tiny) experiment 1, more than one as committed, and
    # exp1_robot's beside them: their files start `reference-exp1` too, and compare must leave
    # them out (their protocol differs)
    reference = ["run", "configs/exp1.yaml", "--systems", "hgrail,mgrail", "--out", "runs/ref"]
    assert main([*reference, "--workers", "1", "--quiet"]) == 0
    for system in ("hgrail", "mgrail"):
        leaderboard.submit(sandbox / "runs" / "ref", system, None, "reference-exp1")
    for robot in ROBOT_REFERENCES:
        shutil.copy(SUBMISSIONS / robot, sandbox / "leaderboard" / "submissions")
    capsys.readouterr()
    outputs = {}
    for command in commands[1:]:
        args = shlex.split(command)[1:]
        if args[0] == "run":
            args += ["--workers", "1", "--quiet"]  # one process: the example is on sys.path
        if args[0] == "verify":
            args[args.index("--rerun") + 1] = "1"  # the tiny experiment has one seed
        assert main(args) == 0, command
        outputs[args[0]] = capsys.readouterr().out

    assert "hgrail_novelty.agent:CountNovelty" in outputs["systems"]
    assert "hgrail-novelty 0.1.0" in outputs["systems"]
    assert all(f"ok  {contract}" in outputs["check-agent"] for contract in CONTRACTS)
    assert (
        "next: hgrail-bench verify leaderboard/submissions/Count_novelty_example_novelty"
        in (outputs["submit"])
    )
    assert "1 seeds re-run (seeds 0): outcomes identical" in outputs["verify"], outputs["verify"]
    for system in ("novelty", "hgrail", "bandit_mdb"):
        assert f"│ {system}" in outputs["report"]
    for row in ("runs/exp1-novelty/novelty", "reference-exp1/hgrail", "reference-exp1/mgrail"):
        assert f"│ {row}" in outputs["compare"]
    assert "exp1_robot" not in outputs["compare"]
    assert (
        sandbox / "runs" / "exp1-novelty" / "plots" / "compare" / "task_competence.png"
    ).exists()
    (submission,) = (sandbox / "leaderboard" / "submissions").glob("Count*.json.gz")
    verified = leaderboard.verify(submission)
    # what the verifier resolved (an installed entry point), not what the file says
    assert verified["source"]["distribution"] == "hgrail-novelty"
    assert verified["source"]["version"] == "0.1.0" and verified["source"]["rerunnable"]
    table = (sandbox / "leaderboard" / "README.md").read_text()
    row = next(line for line in table.splitlines() if "Count novelty (example)" in line)
    assert "| novelty | hgrail-novelty 0.1.0" in row and "not replicated" not in row


def test_the_pages_code_is_the_examples() -> None:
    (code,) = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    source = {line.strip() for line in (EXAMPLE / "hgrail_novelty" / "agent.py").open()}
    assert [line for line in code.splitlines() if line.strip() not in source] == []


def test_code_is_what_resolves_here() -> None:
    """Guards provenance: the code column says what the verifier resolves a type to,
    without importing it."""
    label = lambda kind: leaderboard.code_label(leaderboard.system_source(kind))  # noqa: E731
    assert label("gone") == "not installed here"
    assert label("hgrail") == "built-in"
    assert label("pkg.mod:Agent") == "import path (not re-runnable here)"


@pytest.mark.skipif(importlib.util.find_spec("mypy") is None, reason="mypy is not installed")
def test_mypy_resolves_the_suite_from_the_example(tmp_path: Path) -> None:
    """The editable install must be visible to static analysers: mypy, run in the example
    package's folder, resolves hgrail_bench.agents.base (an import-hook install fails here
    with 'Cannot find implementation or library stub')."""
    probe = tmp_path / "probe.py"
    probe.write_text("from hgrail_bench.agents.base import TaskView\nreveal_type(TaskView.of)\n")
    mypy = [sys.executable, "-m", "mypy", "--cache-dir", str(tmp_path / "cache")]
    result = subprocess.run(
        [*mypy, "--python-executable", sys.executable, "hgrail_novelty", str(probe)],
        cwd=EXAMPLE,
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stdout
    assert "def (task: hgrail_bench.envs.task.ButtonTask" in result.stdout, result.stdout
