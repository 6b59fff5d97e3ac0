"""The ``--ray`` path: seeds as Ray tasks on a local cluster give the raw records of local
workers, byte for byte, and a Ray run killed half-way resumes to the same bytes.

Skipped without Ray (``pip install -c constraints.txt -e ".[test,ray]"``, as ``.ci/run`` does).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from hgrail_bench.harness.config import parse_config
from hgrail_bench.harness.runner import run

ray = pytest.importorskip(
    "ray", reason="Ray is not installed: pip install -c constraints.txt -e '.[test,ray]'"
)

#: H-GRAIL on 2 seeds with tiny trials: a learning system, a few seconds of work per seed
SMALL: dict[str, Any] = {
    "name": "ray_small",
    "seeds": 2,
    "protocol": {
        "epochs": 8,
        "eval_every": 4,
        "trials_per_epoch": 4,
        "trial_steps": 15,
        "checkpoint_every": 1,
    },
    "metrics": {"bootstrap": 200},
    "systems": {"hgrail": {}},
}


#: The killed run's length: its first checkpoint comes after epoch 1, so the kill lands with
#: ~99% of the work left (at 40 epochs a fast CPU finished both seeds before the kill)
LONG_EPOCHS = 300


def _raw(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.glob("raw/*/*.json"))}


@pytest.fixture(scope="module")
def local_records(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, bytes]]:
    """The raw records of local workers (one process), per config size."""
    out: dict[str, dict[str, bytes]] = {}
    for label, epochs in (("small", 8), ("long", LONG_EPOCHS)):
        data = {**SMALL, "protocol": {**SMALL["protocol"], "epochs": epochs}}
        root = tmp_path_factory.mktemp(f"local_{label}")
        run(parse_config(data), root / "run", workers=1, show_progress=False)
        out[label] = _raw(root / "run")
    return out


@pytest.fixture(scope="module")
def ray_cluster() -> Any:
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def test_ray_gives_the_records_of_local_workers(
    tmp_path: Path, ray_cluster: Any, local_records: dict[str, dict[str, bytes]]
) -> None:
    run(parse_config(SMALL), tmp_path / "ray", use_ray=True, show_progress=False)
    records = _raw(tmp_path / "ray")
    assert len(records) == 2
    assert records == local_records["small"]


def _descendants(pid: int) -> list[int]:
    """Every live process below ``pid`` (from /proc): Ray starts its workers in sessions of
    their own, so killing the driver's process group does not reach them."""
    parents: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # gone meanwhile
            continue
        parents.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, todo = [], [pid]
    while todo:
        children = parents.get(todo.pop(), [])
        found += children
        todo += children
    return found


def _kill_tree(pid: int) -> None:
    """SIGKILL ``pid`` and every process below it, and wait until they are gone (a worker of
    the killed run left alive would go on writing into the run directory)."""
    victims = [pid, *_descendants(pid)]
    for victim in victims:
        try:
            os.kill(victim, signal.SIGKILL)
        except ProcessLookupError:
            pass
    deadline = time.monotonic() + 30
    while any(Path(f"/proc/{v}").exists() for v in victims[1:]) and time.monotonic() < deadline:
        time.sleep(0.1)


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="finds the killed run's processes in /proc")
def test_a_killed_ray_run_resumes_to_the_same_records(
    tmp_path: Path, ray_cluster: Any, local_records: dict[str, dict[str, bytes]]
) -> None:
    config = tmp_path / "long.yaml"
    config.write_text(
        yaml.safe_dump({**SMALL, "protocol": {**SMALL["protocol"], "epochs": LONG_EPOCHS}})
    )
    out = tmp_path / "ray_long"
    command = [sys.executable, "-m", "hgrail_bench", "run", str(config), "--out", str(out)]
    command += ["--ray", "--quiet"]
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}  # its own local cluster
    # A session of its own: the kill below must not reach this test's own cluster
    driver = subprocess.Popen(
        command, env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    try:
        deadline = time.monotonic() + 300  # a loaded machine starts Ray slowly
        while not list(out.glob("ckpt/*/*.npz")):  # half-way: a seed has checkpointed
            assert driver.poll() is None, driver.stderr.read().decode() if driver.stderr else ""
            assert time.monotonic() < deadline, "no checkpoint within 300 s"
            time.sleep(0.2)
    finally:
        if driver.poll() is None:
            _kill_tree(driver.pid)
        driver.wait(timeout=30)
    assert len(_raw(out)) < 2, "the run finished before it was killed: make it longer"
    # rerun on the test's cluster: finished seeds are kept, the others resume
    run(parse_config(yaml.safe_load(config.read_text())), out, use_ray=True, show_progress=False)
    assert _raw(out) == local_records["long"]
