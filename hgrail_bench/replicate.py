"""Re-running a submission's seeds: runs are deterministic, so a seed re-run at the recorded
config must give the submitted raw records byte for byte (``leaderboard --rerun K``)."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .config import RunConfig
from .report import first_difference


def raw_bytes(records: Any) -> bytes:
    """A seed's records as the runner stores them (``raw/<system>/seed_<k>.json``)."""
    return (json.dumps(records, indent=1, sort_keys=True) + "\n").encode()


def draw_seeds(runs: Sequence[Any], count: int) -> list[int]:
    """``count`` seed indices drawn without replacement, from a generator seeded by the digest
    of the submitted records: the same submission always re-runs the same seeds, and which
    ones cannot be known before the records are fixed.

    :param runs: the submission's per-seed records.
    :param count: how many (all of them when it is at least their number).
    """
    digest = hashlib.sha256(json.dumps(runs, sort_keys=True).encode()).digest()
    rng = np.random.default_rng(int.from_bytes(digest[:8], "little"))
    indices = [run["seed_index"] for run in runs]
    return sorted(int(i) for i in rng.choice(indices, size=min(count, len(runs)), replace=False))


def like(new: Any, old: Any) -> Any:
    """``new`` without the mapping keys ``old`` lacks, at every depth: how a legacy record
    (written before a field was added) is compared with a re-run, key for key on what it
    has. A key ``old`` has and ``new`` lacks stays a difference."""
    if isinstance(new, Mapping) and isinstance(old, Mapping):
        return {key: like(value, old[key]) for key, value in new.items() if key in old}
    if isinstance(new, list) and isinstance(old, list) and len(new) == len(old):
        return [like(a, b) for a, b in zip(new, old, strict=True)]
    return new


def rerun_seed(config: RunConfig, system: str, seed_index: int, config_hash: str) -> dict[str, Any]:
    """One seed run from scratch in this process, as a worker runs it, with the config hash
    the runner adds: the submission's, which is the hash of its config as recorded (a
    config recorded before a parameter existed resolves here with that parameter's default,
    so it hashes differently although it runs the same)."""
    import torch

    from .protocol import UnitRun

    torch.set_num_threads(1)  # as run_unit: seeds are the parallelism, numbers reproducible
    records = UnitRun(config, system, seed_index).run()
    records["config_hash"] = config_hash
    return records


def replication_problem(
    config: RunConfig, config_hash: str, system: str, submitted: Mapping[str, Any], legacy: bool
) -> str | None:
    """Why one submitted seed does not re-run to the same bytes, or ``None``.

    :param config: the submission's config (as recorded, defaults filled in).
    :param config_hash: the submission's config hash.
    :param system: the submitted system.
    :param submitted: that seed's submitted records.
    :param legacy: compare only the fields the submitted records have (see :func:`like`).
    """
    records = rerun_seed(config, system, int(submitted["seed_index"]), config_hash)
    if legacy:
        records = like(records, submitted)
    if raw_bytes(records) == raw_bytes(submitted):
        return None
    where = first_difference(json.loads(raw_bytes(records)), json.loads(raw_bytes(submitted)))
    return f"seed {submitted['seed_index']} re-run differs from its records at {where}"
