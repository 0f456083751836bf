"""``visionsync presets [show NAME]``: the built-in experiment configs.

``show`` prints the resolved config (every section, every default filled in) as TOML that
``visionsync run`` accepts, not the shipped file, which leaves the defaults out.
"""

from __future__ import annotations

import argparse

from visionsync.errors import ConfigError
from visionsync.presets import preset_description, preset_names


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("presets", help="list built-in experiment configs, or print one")
    p.add_argument("action", nargs="?", choices=["list", "show"], default="list")
    p.add_argument("name", nargs="?", help="preset to print (with `show`)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.action == "show":
        if not args.name:
            raise ConfigError(f"`presets show` needs a NAME; available: {', '.join(preset_names())}")
        from visionsync.presets import preset_text

        preset_text(args.name)  # an unknown name refused before the config's stack is imported
        from visionsync.config import dumps_config
        from visionsync.presets import load_preset

        print(dumps_config(load_preset(args.name)), end="")
        return 0
    for name in preset_names():
        print(f"{name:24s} {preset_description(name)}")
    return 0
