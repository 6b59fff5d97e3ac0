"""Where systems come from: the built-in registry, installed packages' entry points, and
import paths, plus the code identity (distribution, version, commit) a result records.

A config's ``type`` is resolved in this order:

1. ``"package.module:Class"``: imported (the package need not be installed, only importable);
2. a built-in name (``agents/registry.py``: only that system's module is imported);
3. a name an installed distribution registers in the entry-point group
   ``hgrail_bench.systems`` (``[project.entry-points."hgrail_bench.systems"]`` in its
   ``pyproject.toml``: ``my_name = "my_pkg.agents:MyAgent"``).
"""

from __future__ import annotations

import functools
import importlib
import inspect
import os
import subprocess
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from ..agents import registry
from ..agents.base import Agent, TaskView, interface_problem
from ..errors import ConfigError, UserError

ENTRY_POINT_GROUP = "hgrail_bench.systems"
#: folders of outside agents' packages installed apart (``pip install --target``) for a
#: verifier: their entry points are read as metadata and their code is searched by the
#: sandbox alone, never put on this process's ``sys.path`` (where a package there could
#: shadow a module this process imports later)
AGENTS_PATH_ENV = "HGRAIL_BENCH_AGENTS_PATH"


def agents_path() -> list[str]:
    """The folders of :data:`AGENTS_PATH_ENV` (``os.pathsep``-separated) that exist."""
    listed = os.environ.get(AGENTS_PATH_ENV, "")
    return [folder for folder in listed.split(os.pathsep) if folder and Path(folder).is_dir()]


@dataclass(frozen=True)
class SystemSource:
    """One available system name and where it comes from.

    :param name: what a config's ``type`` says.
    :param target: ``module:Class``.
    :param origin: ``built-in`` or ``entry point``.
    :param distribution: the installed distribution that provides it.
    :param version: that distribution's version.
    """

    name: str
    target: str
    origin: str
    distribution: str | None
    version: str | None


def _builtins() -> Mapping[str, type[Agent]]:
    return registry.SYSTEMS  # names only: a system's module is imported when read


def _entry_point_claims() -> dict[str, list[metadata.EntryPoint]]:
    """Every system name installed distributions register (those of :func:`agents_path`
    included), with each distinct claim on it: a distribution and the class it names."""
    claims: dict[str, list[metadata.EntryPoint]] = {}
    installed = list(metadata.entry_points(group=ENTRY_POINT_GROUP))
    apart = [
        ep
        for dist in metadata.distributions(path=agents_path())
        for ep in dist.entry_points.select(group=ENTRY_POINT_GROUP)
    ]
    for ep in [*installed, *apart]:
        mine = claims.setdefault(ep.name, [])
        if all((_claimant(ep), ep.value) != (_claimant(seen), seen.value) for seen in mine):
            mine.append(ep)
    return claims


def _claimant(ep: metadata.EntryPoint) -> str | None:
    return ep.dist.name if ep.dist is not None else None


def _entry_points() -> dict[str, metadata.EntryPoint]:
    """The systems installed distributions register, each name that one distribution alone
    claims (a name two claim is no one's: a package installed beside another could answer
    for its system, :func:`ambiguous_systems`)."""
    return {name: eps[0] for name, eps in _entry_point_claims().items() if len(eps) == 1}


def ambiguous_systems() -> dict[str, list[str]]:
    """The system names that more than one installed distribution (or class) claims, with
    the claimants."""
    return {
        name: [f"{_claimant(ep)} ({ep.value})" for ep in eps]
        for name, eps in _entry_point_claims().items()
        if len(eps) > 1
    }


def available_systems() -> list[SystemSource]:
    """Every system a config can name without an import path: built-ins first, then the
    entry points of installed distributions (a name that a built-in already has is not
    listed: the built-in wins)."""
    own = metadata.version("hgrail-bench")
    sources = [
        SystemSource(name, registry.target(name), "built-in", "hgrail-bench", own)
        for name in _builtins()
    ]
    taken = {source.name for source in sources}
    for name, ep in sorted(_entry_points().items()):
        if name in taken:
            continue
        dist = ep.dist
        sources.append(
            SystemSource(
                name,
                ep.value,
                "entry point",
                dist.name if dist else None,
                dist.version if dist else None,
            )
        )
    return sources


def _known() -> str:
    names = sorted({*_builtins(), *_entry_points()})
    return f"known: {', '.join(names)}; or an import path 'package.module:Class'"


def _import_path(spec: str, field: str) -> Any:
    module_name, _, attribute = spec.partition(":")
    if not module_name or not attribute:
        raise ConfigError(field, f"{spec!r} is not an import path 'package.module:Class'")
    try:
        module = importlib.import_module(module_name)
    except Exception as error:  # anything the user's module raises on import is their error
        first = str(error).splitlines()[0] if str(error) else ""
        raise ConfigError(
            field, f"cannot import {module_name!r} ({type(error).__name__}: {first})"
        ) from None
    target: Any = module
    for part in attribute.split("."):
        if not hasattr(target, part):
            raise ConfigError(field, f"module {module_name!r} has no attribute {attribute!r}")
        target = getattr(target, part)
    return target


def _load_entry_point(ep: metadata.EntryPoint, field: str) -> Any:
    try:
        return ep.load()
    except Exception as error:  # a broken plug-in is one line, not a traceback
        dist = f" of {ep.dist.name}" if ep.dist else ""
        first = str(error).splitlines()[0] if str(error) else ""
        raise ConfigError(
            field,
            f"entry point {ep.name!r}{dist} ({ep.value}) fails to load "
            f"({type(error).__name__}: {first})",
        ) from None


def make_agent(cls: type[Agent], params: Mapping[str, Any], view: TaskView, seed: int) -> Agent:
    """An agent of class ``cls`` from what it may know: its parameters (validated here), its
    view of the task and its seed (also torch's, when it uses torch). Built this way in this
    process (``protocol.build_agent``) and in an isolated agent's own (``isolation.py``)."""
    if (problem := interface_problem(cls)) is not None:
        raise UserError(problem)
    validated = cls.Params.model_validate(dict(params))
    if cls.uses_torch:
        import torch  # late: only a system that uses torch pays for its import (seconds)

        torch.manual_seed(seed)  # networks initialised from the run's seed
    return cls(view, validated, seed)


#: the optional extra that installs a module a built-in system needs
EXTRA_OF_MODULE = {"torchrl": "torchrl", "tensordict": "torchrl"}


def resolve_system(spec: str, field: str = "type") -> type[Agent]:
    """The agent class a config's ``type`` names.

    :param spec: a built-in name, an entry-point name, or ``package.module:Class``.
    :param field: the config field, for the error message (``systems.<name>.type``).
    :raises ConfigError: one line naming ``field``: unknown name, import error, not an agent.
    """
    builtins = _builtins()
    if ":" in spec:
        target = _import_path(spec, field)
    elif spec in builtins:
        try:
            return builtins[spec]
        except ModuleNotFoundError as error:  # an optional extra's system, not installed
            extra = EXTRA_OF_MODULE.get((error.name or "").partition(".")[0])
            how = f" (pip install 'hgrail-bench[{extra}]')" if extra else ""
            raise ConfigError(
                field, f"system {spec!r} needs {error.name!r}, which is not installed{how}"
            ) from None
    elif (ep := _entry_points().get(spec)) is not None:
        target = _load_entry_point(ep, field)
    else:
        if claimants := ambiguous_systems().get(spec):
            raise ConfigError(
                field,
                f"system {spec!r} is registered by more than one installed distribution "
                f"({', '.join(claimants)}): none is run; uninstall all but one",
            )
        raise ConfigError(field, f"unknown system {spec!r} ({_known()})")
    if not (isinstance(target, type) and issubclass(target, Agent)):
        raise ConfigError(
            field, f"{spec!r} is not an agent (a subclass of hgrail_bench.agents.base.Agent)"
        )
    if inspect.isabstract(target):
        missing = ", ".join(sorted(target.__abstractmethods__))
        raise ConfigError(field, f"{spec!r} is abstract (it does not implement {missing})")
    return target


# -- code identity ----------------------------------------------------------------------------


@functools.cache  # a scan of every installed distribution (a second or more) per sys.path
def _packages_distributions(search_path: tuple[str, ...]) -> Mapping[str, list[str]]:
    return metadata.packages_distributions()


def _distribution_of(module_name: str) -> metadata.Distribution | None:
    top = module_name.partition(".")[0]
    # Our own package is hgrail-bench's (an editable install may not even list its mapped
    # packages): no scan of every installed distribution, which costs most of a second.
    if top == "hgrail_bench":
        names = ["hgrail-bench"]
    else:
        names = _packages_distributions(tuple(sys.path)).get(top, [])
    for name in names:
        try:
            return metadata.distribution(name)
        except metadata.PackageNotFoundError:
            continue
    return None


def _git(folder: Path, *args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", *args], cwd=folder, capture_output=True, text=True, timeout=5, check=True
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def _commit_of(source: Path) -> str | None:
    """The commit of the git checkout that tracks ``source`` (``-dirty`` when tracked files
    of the checkout have uncommitted changes), or ``None`` when no checkout tracks it (e.g.
    an installed wheel in a virtual environment that happens to sit inside a checkout)."""
    folder = source.parent
    if _git(folder, "ls-files", "--error-unmatch", source.name) is None:
        return None
    commit = _git(folder, "rev-parse", "HEAD")
    if not commit:
        return None
    changes = _git(folder, "status", "--porcelain", "--untracked-files=no")
    return f"{commit}-dirty" if changes else commit


def commit_of(source: Path) -> str | None:
    """The commit of the git checkout that tracks file ``source`` (``-dirty`` when it has
    uncommitted changes), or ``None``; :func:`code_identity`'s ``commit``."""
    return _commit_of(Path(source).resolve())


def code_identity(cls: type) -> dict[str, str | None]:
    """What code a system is: ``{"distribution", "version", "commit"}``, each ``None`` when
    unknown (a module imported from a folder that no distribution installed, a checkout
    without git)."""
    return dict(_code_identity(cls))


@functools.cache  # git and the distribution scan cost milliseconds; configs parse often
def _code_identity(cls: type) -> tuple[tuple[str, str | None], ...]:
    dist = _distribution_of(cls.__module__)
    module = sys.modules.get(cls.__module__)
    path = getattr(module, "__file__", None)
    return (
        ("distribution", dist.metadata["Name"] if dist else None),
        ("version", dist.version if dist else None),
        ("commit", _commit_of(Path(path).resolve()) if path else None),
    )


def installed_version(distribution: str) -> str | None:
    """The installed version of ``distribution``, or ``None`` when it is not installed."""
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return None
