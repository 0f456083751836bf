"""The process environment the commands depend on: ``MUJOCO_GL`` and ``VISIONSYNC_DEBUG``.

MuJoCo reads ``MUJOCO_GL`` when ``mujoco`` is first imported and raises on a value it does not
know, so an invalid value would break every command, even those that never render.
:func:`sanitize_mujoco_gl` (called by the command line before it imports anything that imports
``mujoco``) sets such a value aside; :func:`rejected_mujoco_gl` returns it, and the renderer
(:func:`visionsync.rendering.render.ensure_gl_backend`) refuses it with the valid values and the
backends installed here. Commands that never render are not affected.
"""

from __future__ import annotations

import ctypes.util
import os
import platform

__all__ = [
    "HEADLESS_BACKENDS",
    "GL_LIBRARIES",
    "sanitize_mujoco_gl",
    "rejected_mujoco_gl",
    "installed_gl_backends",
    "debug_requested",
]

#: ``MUJOCO_GL`` values visionsync renders with (offscreen).
HEADLESS_BACKENDS = ("egl", "osmesa", "glfw")
#: The shared library behind each backend.
GL_LIBRARIES = {"egl": "EGL", "osmesa": "OSMesa", "glfw": "glfw"}
_REJECTED = "VISIONSYNC_REJECTED_MUJOCO_GL"


def _mujoco_accepts() -> tuple[str, ...]:
    # The values mujoco/rendering/classic/gl_context.py accepts at import (mujoco 3.x).
    valid: tuple[str, ...] = ("disable", "disabled", "off", "false", "0", "enable", "enabled", "on",
                              "true", "1", "glfw", "")
    system = platform.system()
    if system == "Linux":
        valid += ("glx", "egl", "osmesa")
    elif system == "Windows":
        valid += ("wgl",)
    elif system == "Darwin":
        valid += ("cgl",)
    return valid


def sanitize_mujoco_gl() -> str | None:
    """Set aside a ``MUJOCO_GL`` that ``import mujoco`` would reject; returns it (None if valid).

    The value is kept in ``VISIONSYNC_REJECTED_MUJOCO_GL`` (child processes inherit both).
    """
    value = os.environ.get("MUJOCO_GL")
    if value is None or value.strip().lower() in _mujoco_accepts():
        return None
    del os.environ["MUJOCO_GL"]
    os.environ[_REJECTED] = value
    return value


def rejected_mujoco_gl() -> str | None:
    """The invalid ``MUJOCO_GL`` set aside by :func:`sanitize_mujoco_gl`, if any."""
    return os.environ.get(_REJECTED)


def installed_gl_backends() -> dict[str, str | None]:
    """Backend -> the shared library found for it (None where not installed)."""
    return {b: ctypes.util.find_library(lib) for b, lib in GL_LIBRARIES.items()}


def debug_requested() -> bool:
    """Whether ``VISIONSYNC_DEBUG`` asks for tracebacks (set, and not ``0``/``false``/empty)."""
    return os.environ.get("VISIONSYNC_DEBUG", "").strip().lower() not in ("", "0", "false", "no", "off")
