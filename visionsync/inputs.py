"""Input files read with one message per fault: the path and the cause, never a traceback.

:func:`read_text` is how every text input (experiment and vision configs) is read; binary and
library-parsed inputs (calibration files, scenes) call :func:`check_input_file` first. Each
fault becomes the error class the caller names (``ConfigError`` for a config, ``SceneError``
for a scene ...), so a command exits with status 2 and one line.
"""

from __future__ import annotations

import os
from pathlib import Path

from visionsync.errors import InputError, VisionSyncError

__all__ = ["check_input_file", "read_text", "os_error_text"]


def check_input_file(path: Path | str, what: str, error: type[VisionSyncError] = InputError) -> Path:
    """``path`` if it is a readable file; ``error`` naming it and the cause otherwise.

    Args:
        path: the file.
        what: how the message names it (``"config file"``).
        error: the exception class raised.
    """
    p = Path(path)
    if p.is_dir():
        raise error(f"{what} {str(p)!r} is a folder, not a file")
    if not p.exists():
        raise error(f"{what} {str(p)!r} does not exist")
    if not os.access(p, os.R_OK):
        raise error(f"{what} {str(p)!r} cannot be read: permission denied")
    return p


def read_text(path: Path | str, what: str, error: type[VisionSyncError] = InputError,
              encoding: str = "utf-8") -> str:
    """The text of ``path``; ``error`` naming the file and the cause for every expected fault.

    Faults: missing, a folder, unreadable (permission, I/O error), not text in ``encoding``
    (the message gives the first bad byte and its line).
    """
    p = check_input_file(path, what, error)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise error(f"{what} {str(p)!r} cannot be read: {exc.strerror or exc}") from exc
    try:
        return data.decode(encoding)
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise error(
            f"{what} {str(p)!r} is not {encoding.upper()} text: byte 0x{data[exc.start]:02x} on "
            f"line {line}"
        ) from None


def os_error_text(exc: OSError) -> str:
    """One line for an ``OSError``: the path(s) it names and the cause."""
    why = exc.strerror or str(exc) or type(exc).__name__
    if exc.filename is not None:
        where = repr(os.fsdecode(exc.filename))
        if exc.filename2 is not None:
            where += f" -> {os.fsdecode(exc.filename2)!r}"
        return f"{where}: {why}"
    return why
