"""A run's ``summary.json``: every metric recomputed from the raw records of the systems whose
seeds are all finished, with the package versions of the run's manifest."""

from __future__ import annotations

from typing import Any

from .config import RunConfig
from .metrics import summarize
from .run_dir import RunDir, Unit, damaged_manifest, only_systems
from .storage import atomic_write_json, read_json


def write_summary(run_dir: RunDir, config: RunConfig) -> dict[str, Any]:
    """Recompute every metric from the raw records and store ``summary.json``: every system of
    ``config`` whose seeds are all finished (a run of a subset of its systems leaves the others
    out until they are run)."""
    path = run_dir.root / "manifest.json"
    try:
        manifest = read_json(path)
    except (OSError, ValueError) as error:  # JSONDecodeError is a ValueError
        raise damaged_manifest(path, error) from None
    finished = [
        name
        for name in config.systems
        if all(run_dir.raw(Unit(name, k)).exists() for k in range(config.seeds))
    ]
    summarized = only_systems(config, finished)
    summary = {
        "config_hash": config.config_hash(),
        "versions": manifest["versions"],
        "systems": summarize(summarized, run_dir.load_records(summarized)),
    }
    atomic_write_json(run_dir.root / "summary.json", summary)
    return summary
