"""``visionsync scenes``: list the shipped scenes or regenerate them."""

from __future__ import annotations

import argparse
from pathlib import Path

from visionsync.atomic import OutputTarget
from visionsync.errors import OutputError
from visionsync.paths import IN_CHECKOUT
from visionsync.sim.plant import available_scenes
from visionsync.sim.scenes import SCENE_DIR, SCENES, build_all


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("scenes", help="list the scenes, or regenerate scenes/*.xml (--build)")
    p.add_argument("--build", action="store_true", help="regenerate scenes/*.xml from the code")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="with --build: the folder to write (default: the checkout's scenes/)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.build:
        directory = args.out
        if directory is None:
            if not IN_CHECKOUT:
                raise OutputError(
                    f"the scenes of an installed package ({SCENE_DIR}) are not rebuilt in place; "
                    "give --out DIR"
                )
            directory = SCENE_DIR
        # Regenerating is the point of --build: files in the folder are updated, the folder kept.
        target = OutputTarget(directory, "dir", update=True, label="--out" if args.out else "scenes folder")
        written = build_all(target.check().dest)  # into the folder it really is (links, '..')
        for path in written:
            print(f"wrote {path}")
        print(f"{len(SCENES) - len(written)} of {len(SCENES)} scenes already up to date in {directory}")
        return 0
    for name in available_scenes():
        desc = SCENES[name].description if name in SCENES else "(hand-written)"
        print(f"{name:32s} {desc}")
    return 0
