"""A run directory: its layout, the paths of a unit's files, the manifest written when it is
created, the checks that a rerun resumes the very config it holds (or grows it to more seeds),
and the lock a run holds on it.

Layout of a run directory::

    config.yaml              the resolved config (every default filled in)
    manifest.json            config hash, package versions, git commit, each system's code
    raw/<system>/seed_<kkk>.json   one finished seed's records (the benchmark's raw data)
    ckpt/<system>/seed_<kkk>.npz   the state of an unfinished seed (removed when it finishes)
    agents/<system>/seed_<kkk>.npz the final agent (re-evaluated by ``hgrail-bench evaluate``)
                             (both JSON and arrays, never pickles: ``state_io.py``)
    evaluations/<backend>/...    those re-evaluations, one JSON per seed
    timing/<system>/seed_<kkk>.json  wall time and control steps (training and evaluation) of
                             the unit, summed over the sessions it ran in (not part of
                             the results)
    tb/<system>/seed_<kkk>/    TensorBoard events, written from the records as the seed runs
    summary.json             every metric, recomputed from raw/
    plots/                   learning curves

``<kkk>`` is the seed index in three digits: ``seed_000.json`` is seed 0.
"""

from __future__ import annotations

import fcntl
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import yaml

from .. import kernels
from ..envs.calibration import CALIBRATION_KEY, backend_calibration, calibration_of
from ..errors import UserError
from .config import RunConfig, first_difference, parse_config
from .machine import cpu_identity
from .storage import (
    atomic_write_json,
    atomic_write_text,
    load_json,
    make_output_dir,
    read_json,
)

PACKAGES = (
    "hgrail-bench",
    "numpy",
    "torch",
    "gymnasium",
    "stable-baselines3",
    "robosuite",
    "mujoco",
    "pydantic",
)


@dataclass(frozen=True)
class Unit:
    """One system on one seed: the unit of work, of storage and of resumption."""

    system: str
    seed_index: int

    @property
    def stem(self) -> str:
        return f"seed_{self.seed_index:03d}"


def package_versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "absent"
    return versions


def git_commit() -> str | None:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def only_systems(config: RunConfig, systems: Sequence[str]) -> RunConfig:
    """A copy of ``config`` with only ``systems`` (of its own), in its order."""
    kept = {name: entry for name, entry in config.systems.items() if name in systems}
    return config.model_copy(update={"systems": kept}, deep=True)


def is_subset(config: RunConfig, held: RunConfig) -> bool:
    """Whether ``config`` is ``held`` with fewer systems (each with the same settings)."""
    if not set(config.systems) <= set(held.systems):
        return False
    return only_systems(held, list(config.systems)).config_hash() == config.config_hash()


def with_seeds(config: RunConfig, seeds: int) -> RunConfig:
    """A copy of ``config`` with ``seeds`` seeds."""
    return config.model_copy(update={"seeds": seeds}, deep=True)


def runs_in(config: RunConfig, held: RunConfig) -> bool:
    """Whether ``config``'s units run in a directory holding ``held``: the very config, or a
    subset of its systems."""
    return config.config_hash() == held.config_hash() or is_subset(config, held)


def config_difference(config: RunConfig, held: RunConfig) -> str:
    """Where ``config`` differs from ``held`` other than in its seed count and in systems it
    leaves out: the first field path (``protocol.epochs``, ``systems.hgrail``)."""
    compared = held
    if set(config.systems) <= set(held.systems):
        compared = only_systems(held, list(config.systems))
    found = first_difference(compared.identity(), with_seeds(config, held.seeds).identity())
    return found or "seeds"


def damaged_manifest(path: Path, error: Exception) -> UserError:
    """A ``manifest.json`` that cannot be read (truncated): what it held cannot be rebuilt."""
    return UserError(
        f"{path} is damaged ({type(error).__name__}): the raw records are kept, but not what "
        "ran them (versions, commit, code); rerun into a new --out (the same records)"
    )


class RunDir:
    """Paths and checks of a run directory.

    :param root: the directory.
    """

    def __init__(self, root: Path) -> None:
        self.root = root

    def raw(self, unit: Unit) -> Path:
        return self.root / "raw" / unit.system / f"{unit.stem}.json"

    def checkpoint(self, unit: Unit) -> Path:
        return self.root / "ckpt" / unit.system / f"{unit.stem}.npz"

    def final_agent(self, unit: Unit) -> Path:
        return self.root / "agents" / unit.system / f"{unit.stem}.npz"

    def refuse_pickled(self, path: Path, what: str, how: str) -> None:
        """A UserError when ``path``'s pickle of an older version (``.pkl``) is there: it is
        never opened, since unpickling a file can run any code (``docs/trust.md``)."""
        old = path.with_suffix(".pkl")
        if old.exists():
            raise UserError(
                f"{old} is {what} in the pickle format of older versions, which is never opened "
                f"(unpickling a file can run any code): {how}"
            )

    def timing(self, unit: Unit) -> Path:
        return self.root / "timing" / unit.system / f"{unit.stem}.json"

    def evaluation(self, backend: str, unit: Unit) -> Path:
        return self.root / "evaluations" / backend / unit.system / f"{unit.stem}.json"

    def tensorboard(self, unit: Unit) -> Path:
        return self.root / "tb" / unit.system / unit.stem

    @property
    def config_file(self) -> Path:
        return self.root / "config.yaml"

    def load_config(self, resolve_systems: bool = True) -> RunConfig:
        """The resolved config (``config.yaml``); missing or unreadable is a UserError.

        :param resolve_systems: import the systems it names (to run them); ``False`` to read
            results only (:func:`~hgrail_bench.harness.config.parse_config`).
        """
        path = self.config_file
        if self.root.exists() and not self.root.is_dir():
            raise UserError(f"{self.root} is a file, not a run directory")
        try:
            data = yaml.safe_load(path.read_text())
        except FileNotFoundError:
            raise UserError(f"{path} is missing: {self.root} is not a run directory") from None
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
            raise UserError(f"{path} is not readable YAML ({type(error).__name__})") from None
        if not isinstance(data, dict):
            raise UserError(f"{path} does not hold a config mapping")
        return parse_config(data, resolve_systems)

    def prepare(self, config: RunConfig, isolated: bool = False) -> RunConfig:
        """Create the directory, or check that it holds this very config, or a config of which
        ``config`` is a subset of the systems (``--systems``), to resume; a config asking for
        more seeds than the directory holds grows it (:meth:`grow`).

        :param isolated: the run is isolated: the directory's config, already resolved, is
            read without importing its systems.
        :return: the config the directory holds, under which its units run (a unit of a subset
            then gives the very records of a full run: same config, same hash).
        """
        if self.root.exists() and not self.root.is_dir():
            raise UserError(f"{self.root} is a file, not a directory: choose another --out")
        if self.config_file.exists():
            held = self.load_config(resolve_systems=not isolated)
            if not runs_in(config, held):
                self._refuse(config, held)
            self._check_calibration(config.backend)
            if config.seeds > held.seeds:
                held = self.grow(held, config.seeds)
            return config if config.config_hash() == held.config_hash() else held
        if self.root.exists() and any(self.root.iterdir()):
            raise UserError(f"{self.root} exists and is not a run directory: choose another --out")
        make_output_dir(self.root)
        atomic_write_text(self.config_file, yaml.safe_dump(config.resolved(), sort_keys=False))
        atomic_write_json(
            self.root / "manifest.json",
            {
                "config_hash": config.config_hash(),
                "versions": package_versions(),
                "git_commit": git_commit(),
                "cpu": cpu_identity(),  # which SIMD kernels computed the floats
                "kernels": kernels.active(),  # the learners' NumPy or compiled path
                "mkl_cbwr": os.environ.get("MKL_CBWR"),  # torch's MKL branch (docs/trust.md)
                CALIBRATION_KEY: backend_calibration(config.backend),
                # what code each system is (an outside system's distribution and commit)
                "systems": {
                    name: {"type": config.system_type(name), "code": config.system_code(name)}
                    for name in config.systems
                },
            },
        )
        return config

    def _refuse(self, config: RunConfig, held: RunConfig) -> None:
        """The one line refusing ``config`` in a directory holding ``held``: more seeds grow
        it, so what is left is fewer seeds or another field, named."""
        if runs_in(with_seeds(config, held.seeds), held):
            if config.seeds > held.seeds:
                return  # grown by prepare
            raise UserError(
                f"{self.root} holds {held.seeds} seeds of this config, this one {config.seeds}: "
                f"a run directory grows but does not shrink; rerun with --seeds {held.seeds} "
                "to resume it, or choose another --out"
            )
        raise UserError(
            f"{self.root} holds a different config (hash {held.config_hash()}, this one "
            f"{config.config_hash()}; they differ at {config_difference(config, held)}): "
            "choose another --out or delete it"
        )

    def grow(self, held: RunConfig, seeds: int) -> RunConfig:
        """The directory's config (``held``) raised to ``seeds`` seeds, every unit kept.

        A unit's identity is its system and seed index (its random numbers come from the base
        seed and the index, ``protocol.unit_seeds``), not the seed count, so a finished seed is
        already what a run at ``seeds`` seeds from the start stores; only the config hash its
        records carry names the count, and is rewritten to the grown config's: the records
        are then byte for byte those of that run. Records first, ``config.yaml`` last, so that
        a grow cut short is done again by the next run.
        """
        grown = with_seeds(held, seeds)
        old, new = held.config_hash(), grown.config_hash()
        with out_lock(self.root):
            for path in sorted((self.root / "raw").glob("*/seed_*.json")):
                try:
                    records = read_json(path)
                except (OSError, ValueError):
                    continue  # unreadable: not finished, so recomputed (:meth:`finished`)
                if isinstance(records, dict) and records.get("config_hash") in (old, new):
                    atomic_write_json(path, {**records, "config_hash": new})
            manifest_path = self.root / "manifest.json"
            if manifest_path.exists():
                try:
                    manifest = read_json(manifest_path)
                except (OSError, ValueError) as error:
                    raise damaged_manifest(manifest_path, error) from None
                atomic_write_json(manifest_path, {**manifest, "config_hash": new})
            # the file as written, its seed count raised (the systems' code as recorded)
            data = yaml.safe_load(self.config_file.read_text())
            data["seeds"] = seeds
            atomic_write_text(self.config_file, yaml.safe_dump(data, sort_keys=False))
        return grown

    def _check_calibration(self, backend: str) -> None:
        """A run is resumed only under the backend calibration it was started with."""
        try:
            manifest = read_json(self.root / "manifest.json")
        except FileNotFoundError:
            return  # no manifest to say otherwise (a run directory older than manifests)
        except (OSError, ValueError) as error:  # before any work, not at its end
            raise damaged_manifest(self.root / "manifest.json", error) from None
        held = calibration_of(manifest, backend)
        if held != backend_calibration(backend):
            raise UserError(
                f"{self.root} was run under the {backend} calibration {held!r}, this code has "
                f"{backend_calibration(backend)!r}: choose another --out (its results would mix)"
            )

    def finished(self, unit: Unit, config: RunConfig) -> bool:
        path = self.raw(unit)
        if not path.exists():
            return False
        try:
            records = read_json(path)
        except (OSError, json.JSONDecodeError):
            return False  # unreadable: recompute rather than trust it
        return bool(records.get("epochs_done") == config.protocol.epochs)

    def load_records(self, config: RunConfig) -> dict[str, list[dict[str, Any]]]:
        """Every stored seed's raw records, by system (``raw/<system>/seed_*.json``)."""
        return {
            system: [
                load_json(path) for path in sorted((self.root / "raw" / system).glob("seed_*.json"))
            ]
            for system in config.systems
        }


#: in a run directory while a run writes it: who holds it (pid, start, command)
LOCK_FILE = ".lock"


@contextmanager
def out_lock(root: Path) -> Iterator[None]:
    """Hold ``root``'s lock for a run (``fcntl.flock``, released when the process ends,
    however it ends): a second run into the same ``--out`` at once is refused in one line
    naming the first, rather than doing all the work twice."""
    path = root / LOCK_FILE
    handle = path.open("a+")
    try:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = " ".join(handle.read().split()) or "another process"
            raise UserError(
                f"{root} is being written by another run ({holder}): wait for it to finish "
                "or stop it, then rerun to resume; or choose another --out"
            ) from None
        except OSError:  # a file system without locks (some network mounts): run unlocked
            yield
            return
        handle.seek(0)
        handle.truncate()
        started = time.strftime("%Y-%m-%d %H:%M:%S")
        handle.write(f"pid {os.getpid()}, started {started}: {shlex.join(sys.argv)}\n")
        handle.flush()
        yield
    finally:
        handle.close()  # releases the lock
