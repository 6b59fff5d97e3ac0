"""Which implementation of the hot paths runs: the same maths compiled by numba (the default)
or the readable NumPy path (the tested reference), for the learners (``agents/compiled.py``:
utility-model skills, world model, MLP) and the kinematic world's step (``envs/compiled.py``).

The compiled learners agree with the NumPy path to rounding (their sums run in another order
than BLAS's), which is what a re-run on another CPU already gives: the outcomes of the
committed reference entries are identical on both paths (``docs/speed.md``). The world's
step is bit for bit the same. The choice is not a system parameter, so that it changes no
config hash: it is read from the environment variable ``HGRAIL_KERNELS`` (``compiled``, the
default, or ``numpy``) the first time a hot path asks, or set with :func:`use`, and recorded
in every run's manifest and every ledger line. Worker processes inherit it through the
environment. Each layer imports numba, and loads its kernels from numba's cache or compiles
them, only when the compiled path is selected and first used (``agents/kernels.py``,
``envs/kinematic.py``).
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any, Literal, get_args

from .errors import UserError

Kernels = Literal["numpy", "compiled"]
KERNELS: tuple[str, ...] = get_args(Kernels)
#: the environment variable that selects the path (inherited by worker processes)
ENV_VAR = "HGRAIL_KERNELS"
#: the compiled path; ``numpy`` is the reference it is tested against (tests/test_kernels.py)
DEFAULT: Kernels = "compiled"

_active: Kernels | None = None


def _checked(name: str) -> Kernels:
    if name not in KERNELS:
        raise UserError(f"{ENV_VAR} must be one of {', '.join(KERNELS)}, not {name!r}")
    return name  # type: ignore[return-value]


def active() -> Kernels:
    """The path in use: set by :func:`use`, else ``$HGRAIL_KERNELS``, else ``compiled``."""
    global _active
    if _active is None:
        _active = _checked(os.environ.get(ENV_VAR, DEFAULT) or DEFAULT)
    return _active


def use(name: str) -> None:
    """Select the path for this process and the worker processes it starts.

    :param name: ``numpy`` or ``compiled``.
    """
    global _active
    _active = _checked(name)
    os.environ[ENV_VAR] = name


def is_compiled() -> bool:
    """Whether the compiled path is selected (hot paths then load their numba kernels)."""
    return (_active or active()) == "compiled"


def loader(load: Callable[[], ModuleType]) -> Callable[[], ModuleType | None]:
    """A layer's access to its kernels: a function that returns the module ``load`` imports
    (once, on first use: importing numba is not free) when the compiled path is selected,
    else ``None``. Hot paths call ``if (fast := compiled()) is not None: return fast.x(...)``.

    :param load: imports and returns the layer's kernels module.
    """
    module: ModuleType | None = None

    def compiled() -> ModuleType | None:
        nonlocal module
        if not is_compiled():
            return None
        if module is None:
            module = load()
        return module

    return compiled


def refresh_cache(kernels: Sequence[Any], sources: Sequence[str | Path]) -> None:
    """Keep numba's cache of ``kernels`` true to ``sources``, the files whose code they
    compile in: numba keys a cached kernel by its own file's stamp only, yet builds the
    kernels it calls from other modules (and the constants it reads from them) into its
    own code, so that an edit there would leave it stale. A digest of the sources is kept
    beside each kernel's cache index; when it differs, the index is dropped and the kernel
    compiles anew on first use. Call it where the kernels are defined, before any runs.

    :param kernels: ``@njit(cache=True)`` dispatchers.
    :param sources: every file they compile in, their own included.
    """
    digest = hashlib.sha256(b"".join(Path(f).read_bytes() for f in sources)).hexdigest()
    for kernel in kernels:
        cache = getattr(kernel, "_cache", None)
        index = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
        if cache is None or index is None:
            continue  # not cached
        stamp = Path(f"{index}.sources")
        try:
            if stamp.exists() and stamp.read_text() == digest:
                continue
            Path(index).unlink(missing_ok=True)
            stamp.parent.mkdir(parents=True, exist_ok=True)
            stamp.write_text(digest)
        except OSError:  # a cache we cannot keep true is not used
            cache.disable()
