"""The official configs and suites that ship with the benchmark, found by name.

In a wheel they are package data (``hgrail_bench/configs/``); in a checkout (and its strict
editable install, whose links resolve to the checkout) they are ``configs/`` beside the
package. ``hgrail-bench run quickstart`` and ``run --suite random-test`` work from any folder;
a path works as before.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import UserError

#: the package's folder (``hgrail_bench/``; this module is in ``hgrail_bench/harness/``)
_PACKAGE = Path(__file__).resolve().parents[1]
#: where the leaderboard's submissions live in a checkout (``leaderboard/submissions/``)
DEFAULT_SUBMISSIONS_DIR: Path = _PACKAGE.parent / "leaderboard" / "submissions"


def shipped_configs() -> Path:
    """The folder of the shipped configs (``exp1.yaml``, ``suites/``, ``tuning/``...)."""
    packaged = _PACKAGE / "configs"
    return packaged if packaged.is_dir() else _PACKAGE.parent / "configs"


def resolve_config(name_or_path: str) -> Path:
    """``name_or_path`` as a path when it names a file (or looks like a path: a folder or a
    ``.yaml`` suffix), else the shipped config of that name (``quickstart`` ->
    ``.../configs/quickstart.yaml``); an unknown name is a one-line UserError listing them."""
    path = Path(name_or_path)
    if path.exists() or len(path.parts) > 1 or path.suffix in (".yaml", ".yml"):
        return path
    found = shipped_configs() / f"{name_or_path}.yaml"
    if found.is_file():
        return found
    known = ", ".join(sorted(p.stem for p in shipped_configs().glob("*.yaml")))
    raise UserError(f"{name_or_path!r} is neither a file nor a shipped config (known: {known})")
