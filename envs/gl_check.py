"""Whether the GL library that ``MUJOCO_GL`` names can be loaded, checked before a robot run.

mujoco (and PyOpenGL under it) loads the library ``MUJOCO_GL`` names when first imported, in
every worker; without it each worker dies with a 40-line ``AttributeError`` after the run has
started. Robot runs need no GL (only pictures do), so unsetting ``MUJOCO_GL`` is always enough.
This module loads nothing of mujoco's: it only asks ctypes whether the library is there.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
from collections.abc import Callable, Mapping

from ..errors import UserError

#: MUJOCO_GL value -> (the library's ctypes name, its usual sonames, the Debian package)
GL_LIBRARIES: dict[str, tuple[str, tuple[str, ...], str]] = {
    "osmesa": ("OSMesa", ("libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so"), "libosmesa6"),
    "egl": ("EGL", ("libEGL.so.1", "libEGL.so"), "libegl1"),
}


def library_loads(name: str, sonames: tuple[str, ...]) -> bool:
    """True if ctypes can load ``name`` (by ``find_library``) or one of ``sonames``."""
    found = ctypes.util.find_library(name)
    for candidate in (*([found] if found else []), *sonames):
        try:
            ctypes.CDLL(candidate)
        except OSError:
            continue
        return True
    return False


def check_user_gl(
    environ: Mapping[str, str] = os.environ,
    loads: Callable[[str, tuple[str, ...]], bool] | None = None,
) -> None:
    """A one-line :class:`UserError` when ``MUJOCO_GL`` names a GL whose library is missing.

    :param environ: the environment the run (and its workers) will have.
    :param loads: whether a library loads (default :func:`library_loads`).
    """
    chosen = environ.get("MUJOCO_GL", "").strip().lower()
    if chosen not in GL_LIBRARIES:
        return  # unset, disable, glfw (which needs a display, not a library we can name)
    name, sonames, package = GL_LIBRARIES[chosen]
    if (loads or library_loads)(name, sonames):
        return
    raise UserError(
        f"MUJOCO_GL={environ['MUJOCO_GL']} but lib{name} is not installed on this machine: "
        f"install it (Debian: apt-get install {package}), or unset MUJOCO_GL, which is enough "
        "to run without pictures (robot runs need no GL, only rendering does)"
    )
