"""The learners' compiled kernels (``agents/compiled.py``: the utility-model skills, world
model and MLP), loaded when the switch (``hgrail_bench/kernels.py``) selects them."""

from __future__ import annotations

from types import ModuleType

from ..kernels import DEFAULT, ENV_VAR, KERNELS, Kernels, active, loader, use

__all__ = ["DEFAULT", "ENV_VAR", "KERNELS", "Kernels", "active", "compiled", "use"]


def _load() -> ModuleType:
    from . import compiled as module  # late: imports numba

    return module


#: ``agents/compiled.py`` when the compiled path is selected, else ``None``
compiled = loader(_load)
