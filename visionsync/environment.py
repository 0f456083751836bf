"""The process environment the commands depend on: ``MUJOCO_GL``, ``VISIONSYNC_DEBUG``, and the
versions every result records (:func:`versions`).

MuJoCo reads ``MUJOCO_GL`` when ``mujoco`` is first imported and raises on a value it does not
know, so an invalid value would break every command, even those that never render.
:func:`sanitize_mujoco_gl` (called by the command line before it imports anything that imports
``mujoco``) sets such a value aside; :func:`rejected_mujoco_gl` returns it, and the renderer
(:func:`visionsync.rendering.render.ensure_gl_backend`) refuses it with the valid values and the
backends installed here. Commands that never render are not affected.
"""

from __future__ import annotations

import functools
import os
import sys
from pathlib import Path

__all__ = [
    "HEADLESS_BACKENDS",
    "GL_LIBRARIES",
    "sanitize_mujoco_gl",
    "rejected_mujoco_gl",
    "installed_gl_backends",
    "debug_requested",
    "versions",
    "RECORDED_DISTRIBUTIONS",
]

#: Distributions whose versions every result records (key -> distribution name).
RECORDED_DISTRIBUTIONS = {
    "mujoco": "mujoco",
    "numpy": "numpy",
    "scipy": "scipy",
    "opencv": "opencv-python-headless",
    "filterpy": "filterpy",
}

#: ``MUJOCO_GL`` values visionsync renders with (offscreen).
HEADLESS_BACKENDS = ("egl", "osmesa", "glfw")
#: The shared library behind each backend.
GL_LIBRARIES = {"egl": "EGL", "osmesa": "OSMesa", "glfw": "glfw"}
_REJECTED = "VISIONSYNC_REJECTED_MUJOCO_GL"


def _mujoco_accepts() -> tuple[str, ...]:
    # The values mujoco/rendering/classic/gl_context.py accepts at import (mujoco 3.x).
    valid: tuple[str, ...] = ("disable", "disabled", "off", "false", "0", "enable", "enabled", "on",
                              "true", "1", "glfw", "")
    if sys.platform.startswith("linux"):
        valid += ("glx", "egl", "osmesa")
    elif sys.platform == "win32":
        valid += ("wgl",)
    elif sys.platform == "darwin":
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
    import ctypes.util

    return {b: ctypes.util.find_library(lib) for b, lib in GL_LIBRARIES.items()}


def debug_requested() -> bool:
    """Whether ``VISIONSYNC_DEBUG`` asks for tracebacks (set, and not ``0``/``false``/empty)."""
    return os.environ.get("VISIONSYNC_DEBUG", "").strip().lower() not in ("", "0", "false", "no", "off")


def _distribution_version(name: str) -> str | None:
    from importlib import metadata

    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def _git(root: Path, *args: str) -> str | None:
    import subprocess

    try:
        done = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=5,
                              check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


@functools.lru_cache(maxsize=1)
def versions() -> dict[str, str | bool | None]:
    """What a result came from: Python, visionsync, the numerical libraries, and, where the package
    runs from a git checkout, its commit and whether the checkout had uncommitted changes.

    Recorded in every run folder (``metrics.json``), ``compare.json``, ``summary.json``,
    ``sensitivity.json``, a sweep's ``sweep.json``, a study's ``findings.json`` and ``tune.json``;
    printed by ``visionsync --version --verbose``. A library that is not installed is ``None``; the
    commit is ``None`` outside a checkout. Computed once per process.
    """
    import platform

    from visionsync import __version__

    out: dict[str, str | bool | None] = {
        "python": platform.python_version(),
        "visionsync": __version__,
    }
    for key, dist in RECORDED_DISTRIBUTIONS.items():
        out[key] = _distribution_version(dist)
    root = Path(__file__).resolve().parents[1]
    commit = _git(root, "rev-parse", "HEAD") if (root / ".git").exists() else None
    out["git_commit"] = commit
    if commit is not None:
        status = _git(root, "status", "--porcelain", "--untracked-files=no")
        out["git_dirty"] = None if status is None else bool(status)
    return out
