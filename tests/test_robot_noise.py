"""robosuite's irrelevant start-up warnings are filtered out; its other messages pass."""

from __future__ import annotations

import subprocess
import sys

import pytest

from hgrail_bench.envs.robosuite_quiet import IRRELEVANT_STARTUP


def test_importing_the_robot_backend_prints_no_startup_warnings() -> None:
    pytest.importorskip("robosuite")
    script = (
        "import logging, hgrail_bench.envs.baxter, hgrail_bench.bench_robot\n"
        "logging.getLogger('robosuite_logs').warning('a warning that matters')\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True
    )
    for message in IRRELEVANT_STARTUP:
        assert message not in result.stderr + result.stdout
    assert "a warning that matters" in result.stderr
