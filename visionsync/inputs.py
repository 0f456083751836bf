"""Input files read with one message per fault: the path and the cause, never a traceback.

:func:`read_text` is how every text input (experiment, vision and sweep configs, calibration
files, the studies document) is read; inputs a library opens itself (scenes: MuJoCo) call
:func:`check_input_file` first. Only a regular file is an input: a device (``/dev/zero``), a
pipe or a socket would be read forever, or block, so each is refused before it is opened; and a
file larger than its cap (:data:`MAX_TEXT_BYTES`, :data:`MAX_SCENE_BYTES`) is no config of ours
and is refused before it is read. Each fault becomes the error class the caller names
(``ConfigError`` for a config, ``SceneError`` for a scene ...), so a command exits with status 2
and one line.

The counts a user gives are inputs too: each has its bound here (:data:`MAX_CASES`,
:data:`MAX_WORKERS`, :data:`MAX_POSES` ...), checked before anything is expanded for it.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

from visionsync.errors import InputError, VisionSyncError

__all__ = ["check_input_file", "read_text", "os_error_text", "MAX_TEXT_BYTES", "MAX_SCENE_BYTES",
           "MAX_CASES", "MAX_CASES_CEILING", "MAX_WORKERS", "MAX_POSES", "MAX_VIEWS", "MAX_IMAGE_SIDE",
           "MAX_SUBFRAMES", "MAX_TICKS", "MAX_REPEATS", "MAX_SEED", "CAMERA_MULTISAMPLE", "CAMERA_BLUR_PX",
           "MAX_MULTISAMPLE", "MAX_BLUR_PX"]

#: Largest text input read (a config, a sweep spec, a calibration file, the studies document) [B].
MAX_TEXT_BYTES = 16 << 20
#: Largest scene file (MJCF) handed to MuJoCo [B].
MAX_SCENE_BYTES = 256 << 20

# ---------------------------------------------------------------- counts
# The bounds of every count a user gives (runs, seeds, poses, views, workers, ticks, pixels),
# checked as it is read (the command line's ``commands.args.count``, the config loader's
# ``maximum``) and before anything is expanded or allocated for it: no typo (``--seeds
# 1000000000``) allocates for minutes with signals held off by one long C call. Each is a typo's
# guard, far beyond any study's needs, not a budget; the runs of a sweep, a tune and a
# consistency check share MAX_CASES, which ``--max-cases`` raises up to MAX_CASES_CEILING.
#: Largest sweep (cases × seeds), tune (candidates × seeds) or consistency check (seeds) accepted
#: unless raised (``--max-cases``): a bigger one is almost surely a typo in a range or a count.
MAX_CASES = 100_000
#: The most ``--max-cases`` may raise it to.
MAX_CASES_CEILING = 10_000_000
#: Processes (or a local Ray instance's CPUs) a command may start at once.
MAX_WORKERS = 256
#: Arm poses a vision check renders (per camera).
MAX_POSES = 100_000
#: Board views a calibration renders.
MAX_VIEWS = 10_000
#: Largest image side [px] (MuJoCo's offscreen buffer is checked as well, before any map is built).
MAX_IMAGE_SIDE = 16_384
#: Renders averaged over one camera exposure.
MAX_SUBFRAMES = 64
#: A camera's optics unless told otherwise (``[[sensors]]``, ``vision-check``, ``calibrate``; chosen
#: on rendered loop frames, docs/camera_loop.md "Rendering"): no offscreen multisampling (a
#: machine-vision sensor has optics, not multisampling), a Gaussian lens PSF of 0.5 px; and their
#: bounds.
CAMERA_MULTISAMPLE = 0
CAMERA_BLUR_PX = 0.5
MAX_MULTISAMPLE = 16
MAX_BLUR_PX = 5.0
#: Control ticks a benchmark repeat runs.
MAX_TICKS = 10_000_000
#: Repeats of a benchmark.
MAX_REPEATS = 1_000
#: Largest seed (NumPy's generators take any integer; 2**64 - 1 is the widest they mix directly).
MAX_SEED = 2**64 - 1


_KINDS = ((stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISFIFO, "a named pipe"), (stat.S_ISSOCK, "a socket"))


def _size(n: int) -> str:
    return f"{n:,} bytes" + (f" ({n / (1 << 20):.3g} MiB)" if n >= 1 << 20 else "")


def _judge(p: Path, st: os.stat_result, what: str, error: type[VisionSyncError], limit: int) -> None:
    mode = st.st_mode
    if stat.S_ISDIR(mode):
        raise error(f"{what} {str(p)!r} is a folder, not a file")
    if not stat.S_ISREG(mode):
        kind = next((name for test, name in _KINDS if test(mode)), "not a regular file")
        raise error(f"{what} {str(p)!r} is {kind}, not a regular file; only a file is read")
    if st.st_size > limit:
        raise error(f"{what} {str(p)!r} is {_size(st.st_size)}, more than the {_size(limit)} such a file "
                    "may be (is it the right file?)")


def _limit(name: str, default: int) -> int:
    try:
        return int(os.pathconf("/", name))
    except (OSError, ValueError):
        return default


def path_fault(path: Path | str, exc: OSError) -> str:
    """Why the system refuses ``path`` (the words after its name): a symbolic link loop, a name
    or a path too long, or the ``OSError``'s own text."""
    if exc.errno == errno.ELOOP:
        return "is a symbolic link loop (it never resolves to a file or a folder)"
    if exc.errno == errno.ENAMETOOLONG:
        longest = max((len(os.fsencode(part)) for part in Path(path).parts), default=0)
        name_max = _limit("PC_NAME_MAX", 255)
        if longest > name_max:
            return (f"is too long: it has a name of {longest} bytes, more than the {name_max} the "
                    "file system allows")
        return (f"is too long: {len(os.fsencode(str(path)))} bytes, more than the "
                f"{_limit('PC_PATH_MAX', 4096)} the system allows")
    return f"cannot be used: {exc.strerror or exc}"


def _stat_error(p: Path, exc: OSError, what: str, error: type[VisionSyncError]) -> VisionSyncError:
    name = f"{what} {str(p)!r}"
    if exc.errno == errno.ENOENT:
        if os.path.islink(p):
            return error(f"{name} is a symbolic link to {os.readlink(p)!r}, which does not exist")
        return error(f"{name} does not exist")
    if exc.errno == errno.ENOTDIR:
        return error(f"{name} does not exist (a part of the path is a file, not a folder)")
    if exc.errno in (errno.EACCES, errno.EPERM):
        return error(f"{name} cannot be read: permission denied")
    return error(f"{name} {path_fault(p, exc)}")


def check_input_file(path: Path | str, what: str, error: type[VisionSyncError] = InputError,
                     limit: int = MAX_TEXT_BYTES) -> Path:
    """``path`` if it is a readable regular file of at most ``limit`` bytes; ``error`` naming it
    and the cause otherwise (missing, a folder, a device or pipe, a symbolic link loop or a
    dangling link, a path too long, too large, unreadable).

    Args:
        path: the file.
        what: how the message names it (``"config file"``).
        error: the exception class raised.
        limit: the largest size accepted [B].
    """
    p = Path(path)
    try:
        st = os.stat(p)
    except OSError as exc:
        raise _stat_error(p, exc, what, error) from None
    _judge(p, st, what, error, limit)
    if not os.access(p, os.R_OK):
        raise error(f"{what} {str(p)!r} cannot be read: permission denied")
    return p


def read_bytes(path: Path | str, what: str, error: type[VisionSyncError] = InputError,
               limit: int = MAX_TEXT_BYTES) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes (the faults of
    :func:`check_input_file`). The file is opened without blocking and judged again by what was
    opened, so one swapped for a pipe or a device in between is refused too."""
    p = check_input_file(path, what, error, limit)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        raise _stat_error(p, exc, what, error) from None
    try:
        _judge(p, os.fstat(fd), what, error, limit)
        chunks, size = [], 0
        while size <= limit:
            chunk = os.read(fd, min(1 << 20, limit + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as exc:
        raise error(f"{what} {str(p)!r} cannot be read: {exc.strerror or exc}") from exc
    finally:
        os.close(fd)
    if size > limit:  # it grew while read
        raise error(f"{what} {str(p)!r} is more than the {_size(limit)} such a file may be")
    return b"".join(chunks)


def read_text(path: Path | str, what: str, error: type[VisionSyncError] = InputError,
              encoding: str = "utf-8", limit: int = MAX_TEXT_BYTES) -> str:
    """The text of ``path``; ``error`` naming the file and the cause for every expected fault.

    Faults: those of :func:`check_input_file`, an I/O error, not text in ``encoding`` (the
    message gives the first bad byte and its line).
    """
    data = read_bytes(path, what, error, limit)
    try:
        return data.decode(encoding)
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise error(
            f"{what} {str(path)!r} is not {encoding.upper()} text: byte 0x{data[exc.start]:02x} on "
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


__all__ += ["read_bytes", "path_fault"]
