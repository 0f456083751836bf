"""Command-line interface: ``visionsync <command> ...``.

Each command lives in a module of :mod:`visionsync.commands` exposing
``register(subparsers) -> None``; the parser it adds sets ``func(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from visionsync import __version__
from visionsync.errors import VisionSyncError

__all__ = ["main", "COMMAND_MODULES"]

#: Modules that add a subcommand, in the order ``--help`` lists them.
COMMAND_MODULES = (
    "visionsync.commands.run",
    "visionsync.commands.reproduce",
    "visionsync.commands.presets",
    "visionsync.commands.scenes",
    "visionsync.commands.bench",
    "visionsync.commands.vision_check",
    "visionsync.commands.calibrate",
)


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every available subcommand."""
    parser = argparse.ArgumentParser(
        prog="visionsync",
        description="Adaptive synchronous control of two arms in MuJoCo, with simulated cameras.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    parser.add_argument("--version", action="version", version=f"visionsync {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # command not built yet in this checkout
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``visionsync`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args.func(args) or 0)
    except VisionSyncError as exc:
        print(f"visionsync {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
