"""robosuite's irrelevant start-up warnings are filtered out; its other messages pass."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

from hgrail_bench.envs.robosuite_quiet import IRRELEVANT_STARTUP


def test_importing_the_robot_backend_prints_no_startup_warnings(tmp_path: Path) -> None:
    if importlib.util.find_spec("robosuite") is None:
        pytest.skip("robosuite is not installed")
    # A fresh process as a user starts it: other tests' imports set MUJOCO_GL in this one.
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    script = (
        "import logging, hgrail_bench.envs.baxter, hgrail_bench.analysis.bench_robot\n"
        "logging.getLogger('robosuite_logs').warning('a warning that matters')\n"
    )
    # cwd: the installed package, not the checkout's hgrail_bench/ (which lacks envs/)
    command = [sys.executable, "-c", script]
    result = subprocess.run(
        command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120, check=False
    )
    assert result.returncode == 0, result.stderr[-2000:]
    for message in IRRELEVANT_STARTUP:
        assert message not in result.stderr + result.stdout
    assert "a warning that matters" in result.stderr


@pytest.mark.parametrize("verbose", [False, True])
def test_robosuite_info_lines_show_only_with_verbose(tmp_path: Path, verbose: bool) -> None:
    if importlib.util.find_spec("robosuite") is None:
        pytest.skip("robosuite is not installed")
    from hgrail_bench.envs.robosuite_quiet import VERBOSE_ENV

    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", VERBOSE_ENV)}
    if verbose:
        env[VERBOSE_ENV] = "1"  # what hgrail-bench --verbose sets
    script = (
        "import logging, hgrail_bench.envs.baxter\n"
        "logging.getLogger('robosuite_logs').info('Loading controller configuration from: x')\n"
        "logging.getLogger('robosuite_logs').warning('a warning that matters')\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", script],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert ("Loading controller configuration" in result.stderr) == verbose
    assert "a warning that matters" in result.stderr


def test_verbose_flag_sets_the_variable_the_filter_reads(monkeypatch: pytest.MonkeyPatch) -> None:
    from hgrail_bench.cli.main import main
    from hgrail_bench.envs.robosuite_quiet import VERBOSE_ENV

    monkeypatch.setenv(VERBOSE_ENV, "0")  # restored after the test
    assert main(["--verbose", "systems"]) == 0
    assert os.environ[VERBOSE_ENV] == "1"
