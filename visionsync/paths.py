"""Where the shipped data lives: the repository's ``scenes/`` and ``calibration/`` folders.

In a checkout (or an editable install) these are the folders at the repository's top. A regular
install carries copies inside the package (``visionsync/_data/``): scenes are read from there,
and calibration files are written to ``./calibration`` of the working directory and looked up
there first, then among the shipped ones. ``VISIONSYNC_SCENES`` and ``VISIONSYNC_CALIBRATION``
point elsewhere.
"""

from __future__ import annotations

import os
from pathlib import Path

from visionsync.errors import SceneError
from visionsync.inputs import MAX_SCENE_BYTES, check_input_file

__all__ = ["SCENE_DIR", "CALIBRATION_DIR", "IN_CHECKOUT", "calibration_file", "available_scenes",
           "resolve_scene_path"]

_PACKAGE = Path(__file__).resolve().parent
_SHIPPED = _PACKAGE / "_data"
#: Whether the package runs from a source checkout (editable install or PYTHONPATH).
IN_CHECKOUT = (_PACKAGE.parent / "pyproject.toml").is_file() and (_PACKAGE.parent / "scenes").is_dir()


def _dir(name: str, env: str, installed: Path) -> Path:
    if os.environ.get(env):
        return Path(os.environ[env])
    return _PACKAGE.parent / name if IN_CHECKOUT else installed


#: Scenes (MJCF) by name.
SCENE_DIR = _dir("scenes", "VISIONSYNC_SCENES", _SHIPPED / "scenes")
#: Where ``visionsync calibrate`` writes and ``auto`` camera models look first.
CALIBRATION_DIR = _dir("calibration", "VISIONSYNC_CALIBRATION", Path.cwd() / "calibration")


def calibration_file(name: str) -> Path:
    """Path of calibration file ``name``: in :data:`CALIBRATION_DIR`, else a shipped one.

    Returns the :data:`CALIBRATION_DIR` path when neither exists (the file to be written).
    """
    path = CALIBRATION_DIR / name
    shipped = _SHIPPED / "calibration" / name
    if not path.is_file() and not IN_CHECKOUT and shipped.is_file():
        return shipped
    return path


def available_scenes(directory: Path = SCENE_DIR) -> list[str]:
    """Names of the scenes shipped in ``scenes/``."""
    return sorted(p.stem for p in directory.glob("*.xml"))


def resolve_scene_path(scene: str | Path) -> Path:
    """Path of a scene given by name (``"pot_carry"``) or by file path.

    Raises:
        SceneError: if no such file exists (the message lists the shipped scenes), or the path is
            a folder or cannot be read.
    """
    path = Path(scene)
    if path.suffix == ".xml" or path.parent != Path("."):
        # missing, a folder, a device, too large, unreadable
        return check_input_file(path, "scene file", SceneError, limit=MAX_SCENE_BYTES)
    candidate = SCENE_DIR / f"{scene}.xml"
    if candidate.is_file():
        return candidate
    raise SceneError(f"unknown scene {str(scene)!r}; available: {', '.join(available_scenes())}")
