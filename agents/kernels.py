"""The learners' compiled kernels (``agents/compiled.py``: the utility-model skills, world
model and MLP), loaded when the switch (``hgrail_bench/kernels.py``) selects them."""

from __future__ import annotations

from types import ModuleType

from ..kernels import DEFAULT, ENV_VAR, KERNELS, Kernels, active, is_compiled, use

__all__ = ["DEFAULT", "ENV_VAR", "KERNELS", "Kernels", "active", "compiled", "use"]

_module: ModuleType | None = None


def compiled() -> ModuleType | None:
    """The compiled kernels' module when that path is selected, else ``None``: hot paths
    call ``if (fast := kernels.compiled()) is not None: return fast.<same method>(...)``."""
    global _module
    if not is_compiled():
        return None
    if _module is None:
        from . import compiled as module  # late: imports numba

        _module = module
    return _module
