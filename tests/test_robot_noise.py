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
        "import logging, hgrail_bench.envs.baxter, hgrail_bench.bench_robot\n"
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
