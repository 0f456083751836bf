"""``visionsync scenes``: list the shipped scenes or regenerate them."""

from __future__ import annotations

import argparse

from visionsync.sim.plant import available_scenes
from visionsync.sim.scenes import SCENES, build_all


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("scenes", help="list the scenes, or regenerate scenes/*.xml (--build)")
    p.add_argument("--build", action="store_true", help="regenerate scenes/*.xml from the code")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.build:
        for path in build_all():
            print(f"wrote {path}")
        return 0
    for name in available_scenes():
        desc = SCENES[name].description if name in SCENES else "(hand-written)"
        print(f"{name:32s} {desc}")
    return 0
