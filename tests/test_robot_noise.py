"""robosuite's irrelevant start-up warnings are filtered out; its other messages pass."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest
from hgrail_bench.envs.robosuite_quiet import IRRELEVANT_STARTUP


def test_importing_the_robot_backend_prints_no_startup_warnings(tmp_path: Path) -> None:
    # find_spec, not importorskip: importing robosuite here would set MUJOCO_GL for the child
    if importlib.util.find_spec("robosuite") is None:
        pytest.skip("robosuite is not installed")
    script = (
        "import logging, hgrail_bench.envs.baxter, hgrail_bench.bench_robot\n"
        "logging.getLogger('robosuite_logs').warning('a warning that matters')\n"
    )
    # cwd: the installed package, not the checkout's hgrail_bench/ (which lacks envs/)
    command = [sys.executable, "-c", script]
    result = subprocess.run(
        command, cwd=tmp_path, capture_output=True, text=True, timeout=120, check=False
    )
    assert result.returncode == 0, result.stderr[-2000:]
    for message in IRRELEVANT_STARTUP:
        assert message not in result.stderr + result.stdout
    assert "a warning that matters" in result.stderr
