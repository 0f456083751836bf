"""Argument types shared by the commands: numbers range-checked as they are parsed.

A value out of range is refused by argparse itself (one line, exit status 2) before anything
is allocated, simulated or rendered.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path

from visionsync.atomic import OutputTarget, result_folder

__all__ = ["count", "number", "seed", "add_force", "output_target"]


def count(minimum: int = 1, maximum: int | None = None) -> Callable[[str], int]:
    """An integer in [minimum, maximum]."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum or (maximum is not None and value > maximum):
            bound = f">= {minimum}" if maximum is None else f"in {minimum}..{maximum}"
            raise argparse.ArgumentTypeError(f"must be an integer {bound}, got {value}")
        return value

    parse.__name__ = "count"
    return parse


def number(lo: float = -math.inf, hi: float = math.inf, unit: str = "") -> Callable[[str], float]:
    """A finite number in [lo, hi]."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value) or not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be a number in {lo:g}..{hi:g}{unit}, got {text}")
        return value

    parse.__name__ = "number"
    return parse


#: A seed of numpy's generator: an integer >= 0.
seed = count(0)


def add_force(p: argparse.ArgumentParser, what: str = "an existing result") -> None:
    """The ``--force`` flag of every command that writes."""
    p.add_argument("--force", action="store_true",
                   help=f"replace {what} (never done without it)")


def add_hot_path(p: argparse.ArgumentParser) -> None:
    """``--hot-path``: the loop of every run (sets ``timing.hot_path``)."""
    p.add_argument("--hot-path", choices=("python", "compiled", "auto"), default=None,
                   help="the control loop: python (the reference), compiled (the C loop; refused where it "
                   "cannot run) or auto (compiled where it can, else python); default: the config's "
                   "timing.hot_path (auto)")


def output_target(path: Path, args: argparse.Namespace, owns: tuple[str, ...], key: tuple[str, ...],
                  label: str = "--out") -> OutputTarget:
    """The checked target of a result folder ``--out`` with the command's ``--force``, which
    replaces only a previous result of the command: a folder holding nothing but ``owns`` and
    one of ``key`` (the result file every one of its results holds, a JSON object)."""
    return OutputTarget(Path(path), "dir", force=bool(getattr(args, "force", False)),
                        owns=frozenset(owns), label=label, ours=result_folder(*key)).check()
