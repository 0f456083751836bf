"""Outputs: checked before the work, written atomically, published only when complete.

Every command that writes names its outputs as :class:`OutputTarget` s and calls
:meth:`OutputTarget.check` before it simulates or renders anything: the target must be
creatable and writable (a probe file is written and removed in the nearest existing folder), not
a file where a folder is needed or the reverse, and not an existing result unless ``force`` was
given. A file is written beside its destination and renamed into place (:func:`atomic_write`); a
result folder is assembled under a temporary name and renamed into place when the block that
fills it ends (:func:`atomic_dir`). A crash, an error or a signal never leaves a half-written
result that looks whole, nor a ``.partial`` temporary behind.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from visionsync.errors import OutputError, OutputExistsError, WriteError
from visionsync.signals import deferred

__all__ = [
    "OutputTarget",
    "check_output",
    "atomic_write",
    "atomic_dir",
    "write_text",
    "write_bytes",
    "write_json",
    "to_json",
    "ordinary_dir_mode",
    "PARTIAL_SUFFIX",
]

#: Suffix of every temporary file and folder (``.<name>.<random>.partial``).
PARTIAL_SUFFIX = ".partial"

Kind = Literal["dir", "file"]


@dataclass(frozen=True)
class OutputTarget:
    """An output a command writes, checked before the work.

    Attributes:
        path: the folder or file.
        kind: ``"dir"`` (a result folder, published whole by :func:`atomic_dir`) or ``"file"``.
        force: replace an existing result.
        owns: for a folder: the names a previous result of the same command holds; ``force``
            replaces an existing folder only when it holds nothing else (so ``--force`` never
            deletes a folder of unrelated files). Empty: any folder.
        update: for a folder: files are written into it, the folder itself is kept (``scenes
            --build``); an existing folder is then no conflict.
        label: how messages name it (the option that gave it, e.g. ``"--out"``).
    """

    path: Path
    kind: Kind = "dir"
    force: bool = False
    owns: frozenset[str] = field(default_factory=frozenset)
    update: bool = False
    label: str = "output"

    def __post_init__(self) -> None:
        object.__setattr__(self, "path", Path(self.path))
        object.__setattr__(self, "owns", frozenset(self.owns))
        if self.kind not in ("dir", "file"):
            raise ValueError(f"kind must be 'dir' or 'file', got {self.kind!r}")

    def _name(self) -> str:
        return f"{self.label} {str(self.path)!r}"

    def check(self) -> OutputTarget:
        """Raise unless the target can be written as asked; returns ``self``.

        Raises:
            OutputExistsError: an existing result (a non-empty folder, an existing file) and no
                ``force``; or ``force`` on a folder that also holds files of something else.
            OutputError: a file where a folder is needed or the reverse, a path under a file, a
                folder where nothing can be created (permission, read-only file system, full).
        """
        path = self.path
        if path.exists() or path.is_symlink():
            self._check_existing(path)
        probe_in = path if (self.kind == "dir" and self.update and path.is_dir()) else path.parent
        anc = probe_in
        while not anc.exists() and anc != anc.parent:
            anc = anc.parent
        if not anc.is_dir():
            raise OutputError(f"{self._name()} cannot be created: {str(anc)!r} is a file, not a folder")
        _probe(anc, self._name())
        return self

    def _check_existing(self, path: Path) -> None:
        if self.kind == "file":
            if path.is_dir():
                raise OutputError(f"{self._name()} is a folder; a file is needed here")
            if not path.is_file():  # a device, a socket, a dangling link: never renamed over
                raise OutputError(f"{self._name()} exists and is not a regular file")
            if not self.force:
                raise OutputExistsError(f"{self._name()} already exists; choose another, or use "
                                        "--force to replace it")
            return
        if not path.is_dir():
            raise OutputError(f"{self._name()} is a file; a folder is needed here")
        if self.update:
            return
        try:
            contents = sorted(p.name for p in path.iterdir())
        except OSError as exc:
            raise OutputError(f"{self._name()} cannot be listed: {exc.strerror or exc}") from exc
        if not contents:
            return
        if not self.force:
            raise OutputExistsError(f"{self._name()} already exists and is not empty; choose "
                                    "another, or use --force to replace it")
        foreign = [n for n in contents if self.owns and n not in self.owns]
        if foreign:
            raise OutputExistsError(
                f"{self._name()}: --force replaces only a previous result, and this folder also "
                f"holds {', '.join(foreign[:5])}{' ...' if len(foreign) > 5 else ''}")


def check_output(path: Path | str, kind: Kind = "dir", force: bool = False,
                 owns: Iterable[str] = (), update: bool = False, label: str = "output"
                 ) -> OutputTarget:
    """:meth:`OutputTarget.check` of a new target; returns it."""
    return OutputTarget(Path(path), kind, force, frozenset(owns), update, label).check()


def _probe(folder: Path, name: str) -> None:
    """Write and remove a small file in ``folder``; OutputError naming the cause if that fails."""
    try:
        fd, probe = tempfile.mkstemp(prefix=".visionsync-probe-", dir=folder)
    except OSError as exc:
        raise OutputError(f"{name} cannot be written: no file can be created in {str(folder)!r} "
                          f"({exc.strerror or exc})") from exc
    try:
        try:
            os.write(fd, b"probe\n")
        finally:
            os.close(fd)
    except OSError as exc:
        raise OutputError(f"{name} cannot be written: writing in {str(folder)!r} fails "
                          f"({exc.strerror or exc})") from exc
    finally:
        Path(probe).unlink(missing_ok=True)


def _write_error(path: Path, exc: OSError) -> WriteError:
    return WriteError(path, exc.strerror or str(exc))


def atomic_write(path: Path | str, write: Callable[[Path], object]) -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it to ``path``.

    What ``write`` returns is ignored (``Path.write_text`` returns the count written).

    Raises:
        WriteError: an ``OSError`` while writing (disk full, permission): it names ``path``,
            and the temporary file is removed.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=PARTIAL_SUFFIX, dir=path.parent)
    except OSError as exc:
        raise _write_error(path, exc) from exc
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; results are ordinary files
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise _write_error(path, exc) from exc
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


@contextmanager
def atomic_dir(dest: OutputTarget | Path | str, force: bool = False,
               owns: Iterable[str] = ()) -> Iterator[Path]:
    """Yield a temporary folder that becomes ``dest`` when the block finishes.

    ``dest`` is checked first (:meth:`OutputTarget.check`). If the block raises (or a signal
    arrives), the temporary folder is removed and ``dest`` is never touched. With ``force`` a
    previous result at ``dest`` is replaced only once the new one is complete.
    """
    target = (dest if isinstance(dest, OutputTarget)
              else OutputTarget(Path(dest), "dir", force, frozenset(owns)))
    target.check()
    out = target.path
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=PARTIAL_SUFFIX, dir=out.parent))
    except OSError as exc:
        raise _write_error(out, exc) from exc
    try:
        ordinary_dir_mode(tmp)
        yield tmp
    except WriteError as exc:  # name the file as the user will look for it, not its temporary
        shutil.rmtree(tmp, ignore_errors=True)
        where = Path(str(exc.path))
        if where.is_relative_to(tmp):
            raise WriteError(out / where.relative_to(tmp), exc.why) from exc
        raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    try:
        with deferred():  # the renames are not split by a signal
            _publish(tmp, out)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise _write_error(out, exc) from exc
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _publish(tmp: Path, dest: Path) -> None:
    if dest.is_dir() and not any(dest.iterdir()):
        dest.rmdir()
    if not dest.exists():
        os.replace(tmp, dest)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{dest.name}.old.", suffix=PARTIAL_SUFFIX, dir=dest.parent))
    try:
        os.replace(dest, old / dest.name)  # the previous result, replaced only by a complete one
        try:
            os.replace(tmp, dest)
        except OSError:
            os.replace(old / dest.name, dest)
            raise
    finally:
        shutil.rmtree(old, ignore_errors=True)


def ordinary_dir_mode(path: Path) -> None:
    """Give a directory made by ``tempfile.mkdtemp`` (0700) the usual permissions."""
    os.chmod(path, 0o777 & ~_umask())


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(path: Path | str, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (UTF-8)."""
    return atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))


def write_bytes(path: Path | str, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    return atomic_write(path, lambda p: p.write_bytes(data))


def to_json(obj: Any) -> Any:
    """``obj`` with NumPy values made plain and non-finite floats as None (JSON null)."""
    if isinstance(obj, dict):
        return {str(k): to_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_json(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if np.isfinite(v) else None
    if isinstance(obj, (np.integer, np.bool_)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return to_json(obj.tolist())
    return obj


def write_json(path: Path | str, obj: Any) -> Path:
    """Write ``obj`` as indented JSON atomically (NaN and inf written as null)."""
    return write_text(path, json.dumps(to_json(obj), indent=2) + "\n")
