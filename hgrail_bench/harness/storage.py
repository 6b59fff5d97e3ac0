"""Atomic file writes: a reader (or a resumed run) never sees half a file."""

from __future__ import annotations

import json
import os
import re
import tempfile
from pathlib import Path
from typing import Any

from ..errors import UserError
from . import untrusted


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_umask()  # what open() would give; mkstemp alone gives 0600


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write to a temporary file beside ``path``, fsync, then rename over it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, _FILE_MODE)
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def raw_bytes(data: Any) -> bytes:
    """JSON as the runner stores it (a seed's records: ``raw/<system>/seed_<kkk>.json``)."""
    return (json.dumps(data, indent=1, sort_keys=True) + "\n").encode()


def atomic_write_json(path: Path, data: Any) -> None:
    atomic_write_bytes(path, raw_bytes(data))


def read_json(path: Path) -> Any:
    return json.loads(path.read_text())


def load_json(path: Path) -> Any:
    """Read JSON a user handed us: a missing or unreadable file is a one-line UserError, and
    so is one too large or nested too deeply to read safely (:mod:`.untrusted`)."""
    try:
        return untrusted.load_json_file(path)
    except untrusted.UntrustedFileError as error:
        if error.reason == "no such file":
            raise UserError(f"{path} is missing") from None
        if error.reason.startswith("not readable JSON"):
            raise UserError(f"{path} is {error.reason}") from None
        raise UserError(f"{path} is not read: {error.reason}") from None


def make_output_dir(path: Path, option: str = "--out") -> None:
    """Create ``path`` (and its parents) and check that files can be written in it, before any
    work starts: a folder that cannot hold results is a one-line UserError naming ``option``."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=path, prefix=".write-test.")
        probe.close()
    except OSError as error:
        reason = error.strerror or type(error).__name__
        raise UserError(f"{option} {path}: cannot write there ({reason})") from None


def safe_filename(name: str) -> str:
    """``name`` with anything but letters, digits, ``_.-`` turned into ``_``."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "unnamed"
