"""Built-in experiment configs (TOML files beside this module)."""

from __future__ import annotations

from importlib import resources

from visionsync.config import ExperimentConfig, loads_config
from visionsync.errors import ConfigError

__all__ = ["preset_names", "preset_text", "load_preset"]


def preset_names() -> list[str]:
    """Names of the built-in presets."""
    root = resources.files(__name__)
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def preset_text(name: str) -> str:
    """TOML text of a preset, as shipped (with its comments)."""
    if name not in preset_names():
        raise ConfigError(f"unknown preset {name!r}; available: {', '.join(preset_names())}")
    return (resources.files(__name__) / f"{name}.toml").read_text()


def load_preset(name: str) -> ExperimentConfig:
    """A preset, parsed and validated."""
    return loads_config(preset_text(name), name)
