"""The run harness: a run directory, seeds in parallel workers, resume after interruption.

Layout of a run directory::

    config.yaml              the resolved config (every default filled in)
    manifest.json            config hash, package versions, git commit
    raw/<system>/seed_<k>.json   one finished seed's records (the benchmark's raw data)
    ckpt/<system>/seed_<k>.pkl   the state of an unfinished seed (removed when it finishes)
    tb/<system>/seed_<k>/    TensorBoard events, written from the records
    summary.json             every metric, recomputed from raw/
    plots/                   learning curves
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import subprocess
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from importlib import metadata
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import yaml

from .config import RunConfig, parse_config
from .errors import UserError
from .storage import atomic_write_json, atomic_write_text, load_json, read_json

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


class RunDir:
    """Paths and checks of a run directory.

    :param root: the directory.
    """

    def __init__(self, root: Path) -> None:
        self.root = root

    def raw(self, unit: Unit) -> Path:
        return self.root / "raw" / unit.system / f"{unit.stem}.json"

    def checkpoint(self, unit: Unit) -> Path:
        return self.root / "ckpt" / unit.system / f"{unit.stem}.pkl"

    def tensorboard(self, unit: Unit) -> Path:
        return self.root / "tb" / unit.system / unit.stem

    @property
    def config_file(self) -> Path:
        return self.root / "config.yaml"

    def load_config(self) -> RunConfig:
        """The resolved config (``config.yaml``); missing or unreadable is a UserError."""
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
        return parse_config(data)

    def prepare(self, config: RunConfig) -> None:
        """Create the directory, or check that it holds this very config (to resume)."""
        if self.root.exists() and not self.root.is_dir():
            raise UserError(f"{self.root} is a file, not a directory: choose another --out")
        if self.config_file.exists():
            held = self.load_config().config_hash()
            if held != config.config_hash():
                raise UserError(
                    f"{self.root} holds a different config (hash {held}, this one "
                    f"{config.config_hash()}): choose another --out or delete it"
                )
            return
        if self.root.exists() and any(self.root.iterdir()):
            raise UserError(f"{self.root} exists and is not a run directory: choose another --out")
        self.root.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.config_file, yaml.safe_dump(config.resolved(), sort_keys=False))
        atomic_write_json(
            self.root / "manifest.json",
            {
                "config_hash": config.config_hash(),
                "versions": package_versions(),
                "git_commit": git_commit(),
            },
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


def write_tensorboard(path: Path, records: dict[str, Any]) -> None:
    """TensorBoard events of one seed, derived from its records (so a resumed run writes
    exactly what an uninterrupted one does)."""
    from torch.utils.tensorboard import SummaryWriter

    shutil.rmtree(path, ignore_errors=True)
    buttons = records["buttons"]
    writer = SummaryWriter(str(path))
    for evaluation in records["evals"]:
        epoch = evaluation["epoch"]
        writer.add_scalar("competence/task", evaluation["task_competence"], epoch)
        writer.add_scalar("competence/skill", evaluation["skill_competence"], epoch)
        for name, task, skill in zip(buttons, evaluation["task"], evaluation["skill"], strict=True):
            writer.add_scalar(f"competence_task/{name}", task, epoch)
            writer.add_scalar(f"competence_skill/{name}", skill, epoch)
        for name, value in evaluation["scalars"].items():
            writer.add_scalar(name, value, epoch)
    train = records["train"]
    for epoch, (goals, successes) in enumerate(zip(train["goal"], train["success"], strict=True)):
        writer.add_scalar("charts/train_success", sum(successes) / len(successes), epoch + 1)
        for b, name in enumerate(buttons):
            writer.add_scalar(f"selection/{name}", goals.count(b), epoch + 1)
    writer.close()


ProgressQueue = Any  # a multiprocessing queue of (unit, epochs_done)


def run_unit(
    config_data: dict[str, Any], unit: Unit, root: str, progress: ProgressQueue | None = None
) -> Unit:
    """Run one unit to the end in this process and store it (a worker's whole job)."""
    import torch

    from .protocol import UnitRun

    torch.set_num_threads(1)  # seeds are the parallelism; also keeps numbers reproducible
    config = parse_config(config_data)
    run_dir = RunDir(Path(root))
    checkpoint = run_dir.checkpoint(unit)

    def report(epochs_done: int) -> None:
        if progress is not None:
            progress.put((unit, epochs_done))

    records = UnitRun(config, unit.system, unit.seed_index, checkpoint).run(report)
    records["config_hash"] = config.config_hash()
    write_tensorboard(run_dir.tensorboard(unit), records)
    atomic_write_json(run_dir.raw(unit), records)
    checkpoint.unlink(missing_ok=True)
    return unit


def _resumed_epochs(run_dir: RunDir, unit: Unit) -> int:
    """Epochs already done by an unfinished unit, for the progress bar."""
    import pickle

    path = run_dir.checkpoint(unit)
    try:
        return int(pickle.loads(path.read_bytes())["records"]["epochs_done"])
    except (OSError, pickle.UnpicklingError, EOFError, KeyError):
        return 0


OnProgress = Callable[[int], None]


class _LocalProgress:
    """The queue interface of :func:`run_unit`, advancing the bar directly (one process)."""

    def __init__(self, advance: OnProgress) -> None:
        self.advance = advance
        self.last: dict[Unit, int] = {}

    def put(self, item: tuple[Unit, int]) -> None:
        unit, epochs = item
        self.advance(epochs - self.last.get(unit, epochs - 1))
        self.last[unit] = epochs


def _run_local(
    config: RunConfig, units: Sequence[Unit], root: Path, workers: int, advance: OnProgress
) -> None:
    data = config.resolved()
    if workers <= 1:
        for unit in units:
            run_unit(data, unit, str(root), _LocalProgress(advance))
        return
    context = get_context("spawn")  # no torch or MuJoCo state inherited by a fork
    with context.Manager() as manager:
        queue = manager.Queue()
        with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
            pending: set[Future[Unit]] = {
                pool.submit(run_unit, data, unit, str(root), queue) for unit in units
            }
            last: dict[Unit, int] = {}
            while pending:
                done, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                for future in done:
                    future.result()  # a worker's exception surfaces here
                while not queue.empty():
                    unit, epochs = queue.get()
                    advance(epochs - last.get(unit, epochs - 1))
                    last[unit] = epochs


def _run_ray(config: RunConfig, units: Sequence[Unit], root: Path, advance: OnProgress) -> None:
    try:
        import ray
    except ImportError:
        raise UserError("--ray needs Ray: pip install 'hgrail-bench[ray]'") from None
    if not ray.is_initialized():
        ray.init(address=os.environ.get("RAY_ADDRESS"), ignore_reinit_error=True)
    remote = ray.remote(num_cpus=1)(run_unit)
    data = config.resolved()
    pending = [remote.remote(data, unit, str(root), None) for unit in units]
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        ray.get(done)
        advance(0)


def run(
    config: RunConfig,
    out: Path,
    workers: int | None = None,
    use_ray: bool = False,
    show_progress: bool = True,
) -> dict[str, Any]:
    """Run (or resume) every system on every seed, then write ``summary.json``."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    run_dir = RunDir(out)
    run_dir.prepare(config)
    units = [Unit(s, k) for s in config.systems for k in range(config.seeds)]
    pending = [unit for unit in units if not run_dir.finished(unit, config)]
    epochs = config.protocol.epochs
    workers = workers or os.cpu_count() or 1
    total = len(units) * epochs
    completed = (len(units) - len(pending)) * epochs
    completed += sum(_resumed_epochs(run_dir, unit) for unit in pending)
    columns = ("[progress.description]{task.description}", BarColumn(), MofNCompleteColumn())
    with Progress(*columns, TimeElapsedColumn(), disable=not show_progress) as progress:
        bar = progress.add_task(f"{config.name}: epochs", total=total, completed=completed)
        finished_units = len(units) - len(pending)

        def advance(epochs_done: int) -> None:
            nonlocal finished_units
            if epochs_done:
                progress.advance(bar, epochs_done)
            else:  # a whole unit reported at once (sequential or Ray)
                finished_units += 1
                progress.update(bar, completed=max(finished_units * epochs, completed))

        if use_ray:
            _run_ray(config, pending, out, advance)
        else:
            _run_local(config, pending, out, workers if len(pending) > 1 else 1, advance)
    return write_summary(run_dir, config)


def write_summary(run_dir: RunDir, config: RunConfig) -> dict[str, Any]:
    """Recompute every metric from the raw records and store ``summary.json``."""
    from .metrics import summarize

    manifest = read_json(run_dir.root / "manifest.json")
    summary = {
        "config_hash": config.config_hash(),
        "versions": manifest["versions"],
        "systems": summarize(config, run_dir.load_records(config)),
    }
    atomic_write_json(run_dir.root / "summary.json", summary)
    return summary
