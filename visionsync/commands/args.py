"""What the commands share on the command line: argument types and the shared flags, defined once.

Numbers are range-checked as they are parsed: a value out of range is refused by argparse itself
(one line, exit status 2) before anything is allocated, simulated or rendered. Every count has a
bound (:mod:`visionsync.inputs`): none is expanded before it is checked.

The flags several commands take mean the same thing on each, by one definition here:

* ``--out`` where the command writes its result (a new folder; a file for ``calibrate``);
* ``--force`` replace a previous result of the same command, and only that
  (:class:`visionsync.atomic.OutputTarget`);
* ``--workers N`` processes that run the work at once;
* ``--quiet`` print nothing but errors: no progress bar, no log line below ERROR (the workers'
  too), no summary on stdout; the files are written as without it, and ``--json`` still prints
  its document;
* ``--max-cases N`` the most runs (cases x seeds) the command may take, counted before any is
  built.

Standard library and :mod:`visionsync.atomic` only: the parser is built before any heavy import.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from visionsync.atomic import OutputTarget, result_folder
from visionsync.inputs import MAX_CASES, MAX_CASES_CEILING, MAX_SEED, MAX_WORKERS

__all__ = [
    "count",
    "number",
    "seed",
    "add_out",
    "add_force",
    "add_workers",
    "add_quiet",
    "add_max_cases",
    "add_hot_path",
    "quiet_logging",
    "progress",
    "output_target",
    "SHARED_FLAGS",
]

#: The flags with one definition here, shared by the commands.
SHARED_FLAGS = ("--out", "--force", "--workers", "--quiet", "--max-cases")


def count(minimum: int, maximum: int) -> Callable[[str], int]:
    """An integer in [minimum, maximum] (every count is bounded: :mod:`visionsync.inputs`)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {value}")
        if value > maximum:
            raise argparse.ArgumentTypeError(f"must be an integer in {minimum}..{maximum:,}, got {value:,}")
        return value

    parse.__name__ = "count"
    parse.minimum, parse.maximum = minimum, maximum  # type: ignore[attr-defined]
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
seed = count(0, MAX_SEED)
_WORKERS = count(1, MAX_WORKERS)
_MAX_CASES = count(1, MAX_CASES_CEILING)


def add_out(p: argparse.ArgumentParser, what: str, required: bool = False, default: Path | None = None,
            metavar: str = "DIR") -> None:
    """``--out``: where the command writes its result (``what`` says what it is)."""
    p.add_argument("--out", type=Path, required=required, default=default, metavar=metavar,
                   help=f"where the command writes its result (here: {what})")


def add_force(p: argparse.ArgumentParser, what: str = "an existing result") -> None:
    """``--force`` of every command that writes."""
    p.add_argument("--force", action="store_true",
                   help="replace a previous result of this command, and nothing else: never a file or "
                   f"folder it did not write, never without --force (here: {what})")


def add_workers(p: argparse.ArgumentParser, default: int = 2) -> None:
    """``--workers N``: processes that run the work at once."""
    p.add_argument("--workers", type=_WORKERS, default=default, metavar="N",
                   help=f"processes that run the work at once, 1..{MAX_WORKERS} (default {default})")


def add_quiet(p: argparse.ArgumentParser) -> None:
    """``--quiet`` (its meaning: the module's docstring, :func:`quiet_logging`)."""
    p.add_argument("--quiet", action="store_true",
                   help="print nothing but errors: no progress bar, no log below errors (the workers' "
                   "too), no summary on stdout; the files are written as without it")


def add_max_cases(p: argparse.ArgumentParser, what: str) -> None:
    """``--max-cases N``: the most runs the command may take, counted before any is built."""
    p.add_argument("--max-cases", type=_MAX_CASES, default=MAX_CASES, metavar="N",
                   help=f"the most runs the command may take, counted before any is built (here: {what}; "
                   f"default {MAX_CASES:,}, at most {MAX_CASES_CEILING:,})")


def add_hot_path(p: argparse.ArgumentParser) -> None:
    """``--hot-path``: the loop of every run (sets ``timing.hot_path``)."""
    p.add_argument("--hot-path", choices=("python", "compiled", "auto"), default=None,
                   help="the control loop: python (the reference), compiled (the C loop; refused where it "
                   "cannot run) or auto (compiled where it can, else python); default: the config's "
                   "timing.hot_path (auto)")


@contextmanager
def quiet_logging(args: argparse.Namespace) -> Iterator[None]:
    """For the command's duration: with ``--quiet``, the log at ERROR (workers started meanwhile
    log at this process's level), put back afterwards."""
    if not getattr(args, "quiet", False):
        yield
        return
    root = logging.getLogger()
    level = root.level
    root.setLevel(logging.ERROR)
    try:
        yield
    finally:
        root.setLevel(level)


def progress(args: argparse.Namespace) -> bool:
    """Whether to show a progress bar: on a terminal, without ``--quiet``."""
    return not getattr(args, "quiet", False) and sys.stderr.isatty()


def output_target(path: Path, args: argparse.Namespace, owns: tuple[str, ...], key: tuple[str, ...],
                  label: str = "--out") -> OutputTarget:
    """The checked target of a result folder ``--out`` with the command's ``--force``, which
    replaces only a previous result of the command: a folder holding nothing but ``owns`` and
    one of ``key`` (the result file every one of its results holds, a JSON object)."""
    return OutputTarget(Path(path), "dir", force=bool(getattr(args, "force", False)),
                        owns=frozenset(owns), label=label, ours=result_folder(*key)).check()
