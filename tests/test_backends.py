"""The backend registry (``envs/backends.py``): every place that depends on the backend reads
its entry, and reading the registry imports no robot."""

from __future__ import annotations

import subprocess
import sys
from typing import get_args

import gymnasium as gym
import pytest

from hgrail_bench.cli.main import build_parser
from hgrail_bench.envs.backends import (
    BACKENDS,
    backend,
    camera_backends,
    make_world,
    transfer_backend,
    twin_backend,
)
from hgrail_bench.envs.calibration import backend_calibration, calibration_of
from hgrail_bench.envs.task import ButtonTask
from hgrail_bench.harness.config import ConfigError, RunConfig, parse_config
from hgrail_bench.harness.protocol import make_eval_world
from hgrail_bench.harness.scheduling import STATED_STEPS_PER_S


def test_the_config_accepts_exactly_the_registry_s_names() -> None:
    annotation = RunConfig.model_fields["backend"].annotation
    assert get_args(annotation) == tuple(BACKENDS) == ("kinematic", "robosuite")
    with pytest.raises(ConfigError, match=r"^backend: Input should be 'kinematic' or 'robosuite'"):
        parse_config({"backend": "mujoco", "systems": {"random": {}}})


def test_every_backend_is_a_gymnasium_environment_and_a_command_line_choice() -> None:
    for name, spec in BACKENDS.items():
        registered = gym.spec(f"hgrail_bench/{spec.gym_id}")
        assert registered.kwargs == {"backend": name}
    for command in (["run", "quickstart"], ["evaluate", "somewhere"], ["bench"]):
        args = build_parser().parse_args([*command, "--backend", "robosuite"])
        assert args.backend == "robosuite"
    assert build_parser().parse_args(["bench"]).backend == "kinematic"  # the twin
    assert STATED_STEPS_PER_S == {"kinematic": 1300.0, "robosuite": 158.0}


def test_calibrations_come_from_the_entries() -> None:
    assert backend_calibration("kinematic") == "point-wrist-1"
    assert backend_calibration("robosuite") == "stylus-2026-12-24"
    # a manifest or an evaluation made before names were stored holds none
    assert calibration_of({}, "robosuite") == "fingers-2026-12-13"
    assert calibration_of({"config_hash": "0"}, "kinematic") == "point-wrist-1"
    assert calibration_of({"calibration": "older"}, "robosuite") == "older"


def test_the_twin_the_transfer_target_and_the_camera_are_the_entries_flags() -> None:
    """Which backend is the twin (its figures need no calibration stamp), which one a twin's
    agents are re-evaluated on, and which have the camera: read from the entries, once each."""
    assert twin_backend() == "kinematic" and transfer_backend() == "robosuite"
    assert camera_backends() == ["robosuite"]
    with pytest.raises(
        ConfigError, match=r"camera is the robot's \(backend: robosuite\), not the tw"
    ):
        parse_config({"world": {"perception": "camera"}, "systems": {"random": {}}})


def test_worlds_are_built_by_name() -> None:
    task = ButtonTask.default()
    assert make_eval_world(task, "kinematic").batch_size == task.n  # one world per goal
    assert make_world(task, "kinematic", 3).batch_size == 3
    # refused before the robot is imported
    with pytest.raises(ValueError, match="steps one world at a time"):
        make_world(task, "robosuite", 2)
    known = r"unknown backend 'mujoco' \(known: kinematic, robosuite\)"
    with pytest.raises(ValueError, match=known):
        backend("mujoco")
    assert dict(backend("robosuite").render_kwargs) == {"render": True}
    assert backend("robosuite").needs_gl and not backend("kinematic").needs_gl


def test_reading_the_registry_imports_no_robot() -> None:
    code = (
        "import sys, hgrail_bench.cli.main, hgrail_bench.harness.config; "
        "import hgrail_bench.harness.protocol; "
        "from hgrail_bench.envs.backends import BACKENDS; "
        "print(sorted(m for m in ('robosuite', 'mujoco', 'torch') if m in sys.modules))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"
