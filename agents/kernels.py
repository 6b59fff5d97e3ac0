"""Which implementation of the utility-model skills, world model and MLP runs: the readable
NumPy path (the tested reference) or the same maths compiled by numba (``agents/compiled.py``).

The choice is not a system parameter, so that it changes no config hash: it is read from the
environment variable ``HGRAIL_KERNELS`` (``numpy``, the default, or ``compiled``) the first
time a hot path asks, or set with :func:`use`. Worker processes inherit it through the
environment. numba is imported, and the kernels loaded from its cache or compiled, only when
the compiled path is selected and first used.
"""

from __future__ import annotations

import os
from types import ModuleType
from typing import Literal, get_args

from ..errors import UserError

Kernels = Literal["numpy", "compiled"]
KERNELS: tuple[str, ...] = get_args(Kernels)
#: the environment variable that selects the path (inherited by worker processes)
ENV_VAR = "HGRAIL_KERNELS"
#: the reference; the compiled path agrees with it within a tolerance, not bit for bit
DEFAULT: Kernels = "numpy"

_active: Kernels | None = None
_module: ModuleType | None = None


def _checked(name: str) -> Kernels:
    if name not in KERNELS:
        raise UserError(f"{ENV_VAR} must be one of {', '.join(KERNELS)}, not {name!r}")
    return name  # type: ignore[return-value]


def active() -> Kernels:
    """The path in use: set by :func:`use`, else ``$HGRAIL_KERNELS``, else ``numpy``."""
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


def compiled() -> ModuleType | None:
    """The compiled kernels' module when that path is selected, else ``None``: hot paths
    call ``if (fast := kernels.compiled()) is not None: return fast.<same method>(...)``."""
    global _module
    if (_active or active()) == "numpy":
        return None
    if _module is None:
        from . import compiled as module  # late: imports numba

        _module = module
    return _module
