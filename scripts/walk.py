"""Walk one call of ``build_experiment``: which of the package's rooms it enters and how often
it climbs.

A room is a top-level group of ``visionsync`` (``config``, ``kinds``, ``sensors``, …); a climb is a
call from a room to a room of a higher layer (``tests/test_layers.py``'s ``LAYER``: imports point
down, so a climb is a call against that grain, e.g. the config's registry finding a kind), counted
once per (calling module, called module). Traced with ``sys.setprofile`` over the build alone (the
imports done before it, the scene's MuJoCo compile included, are not calls of the package)::

    python scripts/walk.py [PRESET|CONFIG.toml]     # default: pot_carry_vision
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from pathlib import Path
from types import FrameType
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "visionsync"


def _module(frame: FrameType | None) -> str | None:
    """``config.kinds`` of a frame running the package's code (None: another's)."""
    if frame is None:
        return None
    path = Path(frame.f_code.co_filename)
    try:
        rel = path.resolve().relative_to(PACKAGE)
    except ValueError:
        return None
    return ".".join(rel.with_suffix("").parts)


def walk(cfg: Any, layer: Mapping[str, int]) -> tuple[list[str], list[tuple[str, str]]]:
    """(the rooms entered in order, the climbs as (caller, callee) modules) of
    ``build_experiment(cfg)``, by the layers ``layer`` (each room's)."""
    from visionsync.experiment.setup import build_experiment

    rooms: dict[str, None] = {}
    climbs: dict[tuple[str, str], None] = {}

    def profile(frame: FrameType, event: str, arg: object) -> None:
        if event != "call":
            return
        callee = _module(frame)
        if callee is None:
            return
        room = callee.split(".")[0]
        rooms.setdefault(room, None)
        caller = _module(frame.f_back)
        if caller is not None and layer.get(caller.split(".")[0], 0) < layer.get(room, 0):
            climbs.setdefault((caller, callee), None)

    sys.setprofile(profile)
    try:
        exp = build_experiment(cfg)
    finally:
        sys.setprofile(None)
    close = getattr(exp, "close", None)
    if callable(close):
        close()
    return list(rooms), list(climbs)


def main(argv: list[str]) -> int:
    sys.path[:0] = [str(ROOT), str(ROOT / "tests")]  # this checkout's package, whatever is installed
    from test_layers import LAYER  # the layers as the tests hold them

    from visionsync.commands.run import config_from_argument

    cfg = config_from_argument(argv[0] if argv else "pot_carry_vision")
    import visionsync.experiment.setup  # noqa: F401  (imported before the walk, as a run has it)

    rooms, climbs = walk(cfg, LAYER)
    print(f"build_experiment({cfg.name}): {len(rooms)} rooms, {len(climbs)} climbs")
    print("rooms: " + ", ".join(f"{r} ({LAYER.get(r, '?')})" for r in rooms))
    for caller, callee in climbs:
        layers = [LAYER.get(m.split(".")[0]) for m in (caller, callee)]
        print(f"climb: {caller} ({layers[0]}) -> {callee} ({layers[1]})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
