"""Built-in experiment configs (TOML files beside this module)."""

from __future__ import annotations

import sys
from importlib import resources
from typing import TYPE_CHECKING

from visionsync.errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

if TYPE_CHECKING:
    from visionsync.config import ExperimentConfig

__all__ = ["preset_names", "preset_text", "preset_description", "load_preset"]


def preset_names() -> list[str]:
    """Names of the built-in presets."""
    root = resources.files(__name__)
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def preset_text(name: str) -> str:
    """TOML text of a preset, as shipped (with its comments)."""
    if name not in preset_names():
        raise ConfigError(f"unknown preset {name!r}; available: {', '.join(preset_names())}")
    return (resources.files(__name__) / f"{name}.toml").read_text()


def preset_description(name: str) -> str:
    """A preset's ``description``, read from its TOML alone (``visionsync presets`` lists them
    without building a config: no NumPy, no validation, at once)."""
    description = tomllib.loads(preset_text(name)).get("description", "")
    return description if isinstance(description, str) else ""


def load_preset(name: str) -> ExperimentConfig:
    """A preset, parsed and validated."""
    from visionsync.config import loads_config

    return loads_config(preset_text(name), name)
