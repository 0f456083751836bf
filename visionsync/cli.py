"""Command-line interface: ``visionsync <command> ...``.

Each command lives in a module of :mod:`visionsync.commands` exposing
``register(subparsers) -> None``; the parser it adds sets ``func(args) -> int``.

What every command shares is here, once:

* exit statuses (README, "Exit statuses"): 0 done; 2 bad input or an unusable output, found before
  the work; 3 a run diverged (its results are written; ``compare``: a run of the comparison
  stopped, 0 with ``--allow-stopped``); 4 a write failed during the work; 130 /
  143 interrupted by SIGINT / SIGTERM (nothing half-written is left behind); 1 an internal error
  (a bug: the traceback is shown);
* every expected fault is one line ``visionsync <command>: error: ...``; ``--debug`` (or
  ``VISIONSYNC_DEBUG=1``) shows the traceback instead;
* SIGTERM and SIGHUP are handled like Ctrl-C (:mod:`visionsync.signals`);
* an invalid ``MUJOCO_GL`` is set aside before ``mujoco`` is imported, so only rendering commands
  meet it (:mod:`visionsync.environment`);
* a comma list that starts with a negative number (``--distortion -0.2,0.05``) is a value, not
  an option (:class:`ArgumentParser`).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import re
import sys
from collections.abc import Callable
from typing import Any

from visionsync import __version__
from visionsync.commands.args import quiet_logging
from visionsync.environment import debug_requested, sanitize_mujoco_gl
from visionsync.errors import VisionSyncError
from visionsync.inputs import os_error_text
from visionsync.signals import (
    exit_status,
    handle_signals,
    ignore_signals,
    published,
    received_signal,
    signal_name,
)

__all__ = ["main", "console", "run_script", "Guarded", "build_parser", "ArgumentParser", "COMMAND_MODULES",
           "EXIT_IO"]

#: Modules that add a subcommand, in the order ``--help`` lists them.
COMMAND_MODULES = (
    "visionsync.commands.run",
    "visionsync.commands.compare",
    "visionsync.commands.sweep",
    "visionsync.commands.tune",
    "visionsync.commands.consistency",
    "visionsync.commands.reproduce",
    "visionsync.commands.presets",
    "visionsync.commands.scenes",
    "visionsync.commands.bench",
    "visionsync.commands.vision_check",
    "visionsync.commands.calibrate",
    "visionsync.commands.camera_error",
    "visionsync.commands.validate_fast",
)

#: Exit status of an ``OSError`` no check foresaw (disk full, a file removed during the work).
EXIT_IO = 4

_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
#: A negative number, or a comma (or whitespace) separated list whose first entry is one.
NEGATIVE_VALUES = re.compile(rf"^-(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?(?:\s*[,\s]\s*{_NUMBER})*\s*$")


class ArgumentParser(argparse.ArgumentParser):
    """argparse that reads ``-0.2,0.05,0,0,0`` as a value.

    argparse takes an argument starting with ``-`` for an option unless it is a single negative
    number; a comma list of numbers starting with a negative one is a value as well (no option
    of visionsync looks like a number). Subparsers inherit the class.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = NEGATIVE_VALUES


def _import_command(name: str) -> Any | None:
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name == name:  # command not built yet in this checkout
            return None
        raise


def print_version(verbose: bool) -> None:
    """``visionsync --version``; with ``--verbose``, every version a result records."""
    if not verbose:
        print(f"visionsync {__version__}")
        return
    from visionsync.environment import RECORDED_DISTRIBUTIONS, versions

    width = max(map(len, versions()))
    for key, value in versions().items():
        shown = value if value is not None else "not installed" if key in RECORDED_DISTRIBUTIONS else "none"
        print(f"{key:<{width}}  {shown}")


class _Version(argparse.Action):
    """``--version`` (``main`` answers ``--version --verbose`` in either order before parsing)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        print_version(bool(getattr(namespace, "verbose", False)))
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every available subcommand."""
    parser = ArgumentParser(
        prog="visionsync",
        description="Adaptive synchronous control of two arms in MuJoCo, with simulated cameras.",
        epilog="Exit statuses: 0 done, 2 bad input or unusable output (found before the work), "
        "3 a run diverged (results written; compare: a run of the comparison stopped, 0 with "
        "--allow-stopped), 4 a write failed during the work, 130/143 "
        "interrupted by SIGINT/SIGTERM (nothing half-written left), 1 internal error.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of an error (also VISIONSYNC_DEBUG=1)")
    parser.add_argument("--version", action=_Version, nargs=0,
                        help="print the version and exit; with -v/--verbose, also Python's, the "
                        "numerical libraries' and the git commit")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMAND_MODULES:
        module = _import_command(name)
        if module is not None:
            module.register(sub)
    for p in sub.choices.values():  # `visionsync run --debug ...` as well as `visionsync --debug run`
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help="show the traceback of an error (also VISIONSYNC_DEBUG=1)")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``visionsync`` console script; returns the exit status."""
    sanitize_mujoco_gl()  # before anything imports mujoco
    given = sys.argv[1:] if argv is None else argv
    words = [a for a in given if not a.startswith("-")]
    if not words and "--version" in given:
        print_version(verbose=bool({"-v", "--verbose"} & set(given)))
        return 0
    run = Guarded(f"visionsync {words[0]}" if words else "visionsync")  # named even before parsing

    def command() -> int:
        args = build_parser().parse_args(argv)
        args.argv = list(given)  # the command line as given (a result's provenance)
        run.name = f"visionsync {args.command}"
        run.debug = run.debug or args.debug
        logging.basicConfig(
            level=logging.DEBUG if args.verbose else logging.INFO,
            format="%(levelname)s %(name)s: %(message)s",
        )
        with quiet_logging(args):  # --quiet: one meaning for every command
            return int(args.func(args) or 0)

    return run(command)


class Guarded:
    """Runs a command's body as every command runs: SIGTERM and SIGHUP handled like Ctrl-C, an
    expected fault one line ``NAME: error: ...`` with its exit status, a signal one line with
    128 + its number. The scripts in ``scripts/`` run through it too (:func:`run_script`).

    Attributes:
        name: how the lines name the command (``visionsync run``, ``camera_targets.py``).
        debug: show the traceback instead (``--debug``, ``VISIONSYNC_DEBUG=1``).
    """

    def __init__(self, name: str) -> None:
        self.name, self.debug = name, debug_requested()

    def __call__(self, body: Callable[[], int]) -> int:
        with handle_signals():
            try:
                return body()
            except KeyboardInterrupt as exc:  # SIGINT, and SIGTERM / SIGHUP (signals.Terminated)
                return _stopped_by(exit_status(exc) - 128, self.name)
            except Exception as exc:
                received = received_signal()
                if received is not None:  # the signal's exception, turned into another by a library
                    return _stopped_by(received, self.name)
                return _error_status(exc, self.name, self.debug)


def run_script(name: str, body: Callable[[], int]) -> None:
    """A script of ``scripts/`` as a command: :class:`Guarded`, then exit with its status."""
    sanitize_mujoco_gl()
    status = Guarded(name)(body)
    ignore_signals()
    sys.exit(status)


def _stopped_by(signum: int, command: str) -> int:
    """The line of a command a signal stopped, and its status, 128 + the signal; a command that
    had published a result first says which (complete, in place) and that the rest did not run."""
    line = f"{command}: {'interrupted' if signum == 2 else 'terminated'} ({signal_name(signum)})"
    done = published()
    if done:
        line += (f" after writing {', '.join(done)}, which {'is' if len(done) == 1 else 'are'} complete; "
                 "the rest of the command did not run")
    print(line, file=sys.stderr)
    return 128 + signum


def console() -> None:
    """The ``visionsync`` console script: :func:`main`'s status as the process's exit status. Once
    the command has finished, a signal changes nothing: the process only exits (a SIGTERM during
    the interpreter's teardown would otherwise end it with no line and another status)."""
    status = main()
    ignore_signals()
    sys.exit(status)


def _error_status(exc: Exception, command: str, debug: bool) -> int:
    """The one-line error of an expected fault and its exit status; anything else is raised."""
    if isinstance(exc, VisionSyncError) and not debug:
        print(f"{command}: error: {exc}", file=sys.stderr)
        return exc.exit_status
    if isinstance(exc, BrokenPipeError):  # `visionsync ... | head`: the reader left; so do we, quietly
        _silence_stdout()
        return 141
    if isinstance(exc, OSError) and not debug:
        print(f"{command}: error: {os_error_text(exc)}", file=sys.stderr)
        return EXIT_IO
    raise exc


def _silence_stdout() -> None:
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


if __name__ == "__main__":  # pragma: no cover
    console()
