"""Errors that a user can fix: the command line prints them as one line and exits 2."""

from __future__ import annotations

import sysconfig
import traceback
from pathlib import Path


class UserError(Exception):
    """Bad input (a config, a path, a run directory) described in one line."""


class ConfigError(UserError):
    """A config that cannot be used; ``str()`` is one line naming the field path."""

    def __init__(self, path: str, message: str) -> None:
        super().__init__(f"{path}: {message}" if path else message)
        self.path = path


_STDLIB = Path(sysconfig.get_paths()["stdlib"])


def one_line(error: BaseException) -> str:
    """``Type: message (file.py:12 in method)``, on one line, for an exception raised by code
    that is not the suite's to explain (an agent's): the place is the innermost frame outside
    the standard library (``copy.py`` says nothing of which attribute)."""
    what = " ".join(str(error).split())
    frames = traceback.extract_tb(error.__traceback__)
    ours = [f for f in frames if not Path(f.filename).is_relative_to(_STDLIB)] or frames
    where = (
        f" ({Path(ours[-1].filename).name}:{ours[-1].lineno} in {ours[-1].name})" if ours else ""
    )
    return f"{type(error).__name__}: {what}{where}"
