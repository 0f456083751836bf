"""``visionsync presets [show NAME]``: the built-in experiment configs."""

from __future__ import annotations

import argparse
from importlib import resources

from visionsync.config import loads_config
from visionsync.errors import ConfigError


def preset_names() -> list[str]:
    """Names of the built-in presets."""
    root = resources.files("visionsync") / "presets"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def preset_text(name: str) -> str:
    """TOML text of a preset (as shipped, with its comments)."""
    if name not in preset_names():
        raise ConfigError(f"unknown preset {name!r}; available: {', '.join(preset_names())}")
    return (resources.files("visionsync") / "presets" / f"{name}.toml").read_text()


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("presets", help="list built-in experiment configs, or print one")
    p.add_argument("action", nargs="?", choices=["list", "show"], default="list")
    p.add_argument("name", nargs="?", help="preset to print (with `show`)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.action == "show":
        if not args.name:
            raise ConfigError(f"`presets show` needs a NAME; available: {', '.join(preset_names())}")
        print(preset_text(args.name), end="")
        return 0
    for name in preset_names():
        cfg = loads_config(preset_text(name), name)
        print(f"{name:24s} {cfg.description}")
    return 0
