"""Where the shipped data lives: the repository's ``scenes/`` and ``calibration/`` folders.

In a checkout (or an editable install) these are the folders at the repository's top; a regular
install carries copies inside the package (``visionsync/_data/``). The environment variables
``VISIONSYNC_SCENES`` and ``VISIONSYNC_CALIBRATION`` point elsewhere.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["SCENE_DIR", "CALIBRATION_DIR", "data_dir"]

_PACKAGE = Path(__file__).resolve().parent


def data_dir(name: str, env: str) -> Path:
    """``$env`` if set, else ``<repository>/<name>`` if present, else the installed copy."""
    if os.environ.get(env):
        return Path(os.environ[env])
    checkout = _PACKAGE.parent / name
    if checkout.is_dir() and (_PACKAGE.parent / "pyproject.toml").is_file():
        return checkout
    return _PACKAGE / "_data" / name


SCENE_DIR = data_dir("scenes", "VISIONSYNC_SCENES")
CALIBRATION_DIR = data_dir("calibration", "VISIONSYNC_CALIBRATION")
