"""Outputs: checked before the work, written atomically, published only when complete.

Every command that writes names its outputs as :class:`OutputTarget` s and calls
:meth:`OutputTarget.check` before it simulates or renders anything: the target must be
creatable and writable (a probe file is written and removed in the nearest existing folder), not
a file where a folder is needed or the reverse, and not an existing result unless ``force`` was
given. A file is written beside its destination and renamed into place (:func:`atomic_write`); a
result folder is assembled under a temporary name and renamed into place when the block that
fills it ends (:func:`atomic_dir`). A crash, an error or a signal never leaves a half-written
result that looks whole, nor a ``.partial`` temporary behind.

A target is judged by its real path: every symbolic link and ``..`` resolved first
(:func:`real_path`), so ``--out new/../old`` is ``old`` (refused when it holds a result) and an
output folder that is a link (``results -> /scratch/x``) is the folder it points to. What the
check saw is kept; before anything is published :meth:`OutputTarget.verify` refuses a path that
now points elsewhere, or where something else appeared meanwhile, and publishing never replaces
what it was not asked to (a new folder is renamed over nothing or an empty folder, a new file is
linked into place, which fails if one appeared). A result of several files in a shared folder
(a calibration: its YAML files and figure) is published as one unit with a manifest
(:func:`atomic_files`).

``force`` replaces only what the command itself wrote, by one rule for files and folders: the
output must be recognisably the command's own (:data:`Ours`). A folder holds nothing but the
command's names (``owns``) and its key result (:func:`result_folder`: ``metrics.json`` of a run,
``compare.json`` of a comparison ...); a file is listed, as it is, by its unit's manifest, or
carries its format's own mark (:func:`unit_targets`). Anything else (``README.md`` as a
calibration's ``--out``, a folder of notes) is refused, ``force`` or not. Nor is a mount point
ever a destination to rename onto: it is refused at the check, before the work, with the reason
(:func:`is_mount_point`).
"""

from __future__ import annotations

import errno
import fcntl
import hashlib
import json
import math
import os
import shutil
import stat
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from visionsync.errors import OutputError, OutputExistsError, VisionSyncError, WriteError
from visionsync.inputs import path_fault
from visionsync.signals import deferred, note_published

__all__ = [
    "OutputTarget",
    "Ours",
    "result_folder",
    "is_mount_point",
    "check_output",
    "real_path",
    "atomic_write",
    "atomic_dir",
    "atomic_files",
    "unit_targets",
    "write_text",
    "write_bytes",
    "write_json",
    "to_json",
    "ordinary_dir_mode",
    "folder_lock",
    "PARTIAL_SUFFIX",
    "MANIFEST_SUFFIX",
    "LOCK_NAME",
]

#: Suffix of every temporary file and folder (``.<name>.<random>.partial``).
PARTIAL_SUFFIX = ".partial"
#: Suffix of the manifest that lists the files of a result published as one unit.
MANIFEST_SUFFIX = ".manifest.json"
#: The lock file of a folder a process writes into (:func:`folder_lock`); no listing counts it.
LOCK_NAME = ".visionsync.lock"

Kind = Literal["dir", "file"]
#: How a command recognises its own earlier output at a path, the one thing ``--force`` may
#: replace: None when the file or folder there is one, else why it is not (for the message).
Ours = Callable[[Path], "str | None"]
#: What a check saw at a path: (device, inode, file type), or None for nothing.
Seen = tuple[int, int, int] | None


def real_path(path: Path | str, name: str, error: type[VisionSyncError] = OutputError) -> Path:
    """``path`` with every symbolic link and ``..`` resolved; a tail that does not exist yet is
    kept as written (``new/../old`` is ``old``, as it will be once ``new`` exists).

    Raises:
        error: ``name`` and the cause for a symbolic link loop or a path too long.
    """
    p = Path(path)
    try:
        real = Path(os.path.realpath(p))
        os.stat(real)
    except OSError as exc:
        if exc.errno in (errno.ELOOP, errno.ENAMETOOLONG):
            raise error(f"{name} {path_fault(p, exc)}") from None
        # missing (a new output), under a file, unreachable: the caller's check says which
        real = Path(os.path.realpath(p))
    return real


def _lstat(path: Path) -> os.stat_result | None:
    try:
        return os.lstat(path)
    except FileNotFoundError:
        return None
    except NotADirectoryError:
        return None


def _seen(st: os.stat_result | None) -> Seen:
    return None if st is None else (st.st_dev, st.st_ino, stat.S_IFMT(st.st_mode))


@dataclass(frozen=True)
class OutputTarget:
    """An output a command writes, checked before the work.

    Attributes:
        path: the folder or file, as the user gave it (messages name it so).
        kind: ``"dir"`` (a result folder, published whole by :func:`atomic_dir`) or ``"file"``.
        force: replace an existing result.
        owns: for a folder: the names a previous result of the same command holds; ``force``
            replaces an existing folder only when it holds nothing else (so ``--force`` never
            deletes a folder of unrelated files). Empty: no folder that holds anything.
        update: files are written into the folder, the folder itself is kept (``scenes
            --build``, a sweep); for a file: it is edited, not replaced (``--docs``, a study's
            section); an existing one is then no conflict.
        label: how messages name it (the option that gave it, e.g. ``"--out"``).
        ours: how the command recognises its own earlier output there (:data:`Ours`): with
            ``force`` a file is replaced only when it is one, a folder only when it is one and
            holds nothing else (``owns``). A file without it is never replaced; a folder without
            it, by its names alone.
        real: set by :meth:`check`: the real path (links and ``..`` resolved), where everything
            is written.
        seen: set by :meth:`check`: what was at ``real`` then (:meth:`verify` compares).
    """

    path: Path
    kind: Kind = "dir"
    force: bool = False
    owns: frozenset[str] = field(default_factory=frozenset)
    update: bool = False
    label: str = "output"
    ours: Ours | None = field(default=None, compare=False, repr=False)
    real: Path | None = field(default=None, init=False, compare=False, repr=False)
    seen: Seen = field(default=None, init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "path", Path(self.path))
        object.__setattr__(self, "owns", frozenset(self.owns))
        if self.kind not in ("dir", "file"):
            raise ValueError(f"kind must be 'dir' or 'file', got {self.kind!r}")

    @property
    def name(self) -> str:
        """How messages name the target: its label and path (and the real path, when another)."""
        return self._name()

    @property
    def dest(self) -> Path:
        """Where the output is written: the real path once checked, else the path as given."""
        return self.real if self.real is not None else self.path

    def _name(self) -> str:
        text = f"{self.label} {str(self.path)!r}"
        if self.real is not None and self.real != self.path.absolute():
            text += f" (= {str(self.real)!r})"
        return text

    def check(self) -> OutputTarget:
        """Raise unless the target can be written as asked; returns ``self``.

        The path is resolved first (:func:`real_path`); every judgement is of what it points to.

        Raises:
            OutputExistsError: an existing result (a non-empty folder, an existing file) and no
                ``force``; or ``force`` on a folder that also holds files of something else.
            OutputError: a file where a folder is needed or the reverse, a path under a file, a
                folder where nothing can be created (permission, read-only file system, full), a
                symbolic link loop, a path too long.
        """
        object.__setattr__(self, "real", None)
        real = real_path(self.path, self._name())
        object.__setattr__(self, "real", real)
        try:
            st = _lstat(real)
        except OSError as exc:
            raise OutputError(f"{self._name()} cannot be reached: {exc.strerror or exc}") from None
        if st is not None:
            self._check_existing(real, st)
        is_dir = st is not None and stat.S_ISDIR(st.st_mode)
        probe_in = real if (self.kind == "dir" and self.update and is_dir) else real.parent
        anc = probe_in
        while not os.path.lexists(anc) and anc != anc.parent:
            anc = anc.parent
        if not anc.is_dir():
            raise OutputError(f"{self._name()} cannot be created: {str(anc)!r} is a file, not a folder")
        _probe(anc, self._name())
        object.__setattr__(self, "seen", _seen(st))
        return self

    def _check_existing(self, path: Path, st: os.stat_result) -> None:
        mode = st.st_mode
        if self.kind == "file":
            if stat.S_ISDIR(mode):
                raise OutputError(f"{self._name()} is a folder; a file is needed here")
            if not stat.S_ISREG(mode):  # a device, a socket, a pipe: never renamed over
                raise OutputError(f"{self._name()} exists and is not a regular file")
            self._check_not_mounted(path, st)
            if self.update:
                return
            if not self.force:
                raise OutputExistsError(f"{self._name()} already exists; choose another, or use "
                                        "--force to replace it")
            why = "nothing recognises one" if self.ours is None else self.ours(path)
            if why is not None:
                raise OutputExistsError(f"{self._name()}: --force replaces only a file this command "
                                        f"wrote, and this one is not: {why}; choose another, or "
                                        "move it away first")
            return
        if not stat.S_ISDIR(mode):
            what = "a file" if stat.S_ISREG(mode) else "not a folder (a device, a socket or a pipe)"
            raise OutputError(f"{self._name()} is {what}; a folder is needed here")
        if self.update:
            return
        self._check_not_mounted(path, st)
        self._check_contents(path)

    def check_contents(self) -> None:
        """For a folder written in place (``update``) whose earlier contents the command may
        clear (a sweep started again): what :meth:`check` asks of a folder it would replace,
        less the rename (a mount point is written into)."""
        if self.real is None:
            self.check()
        if os.path.isdir(self.dest):
            self._check_contents(self.dest)

    def _check_contents(self, path: Path) -> None:
        try:
            contents = listing(path)
        except OSError as exc:
            raise OutputError(f"{self._name()} cannot be listed: {exc.strerror or exc}") from exc
        if not contents:
            return
        if not self.force:
            raise OutputExistsError(f"{self._name()} already exists and is not empty; choose "
                                    "another, or use --force to replace it")
        self._check_ours(path, contents)

    def _check_ours(self, folder: Path, contents: list[str]) -> None:
        """``force`` on a non-empty folder: it must hold the command's names only, and be one of
        its results (:attr:`ours`)."""
        foreign = [n for n in contents if n not in self.owns]
        if foreign:
            raise OutputExistsError(
                f"{self._name()}: --force replaces only a previous result, and this folder also "
                f"holds {', '.join(foreign[:5])}{' ...' if len(foreign) > 5 else ''}")
        why = None if self.ours is None else self.ours(folder)
        if why is not None:
            raise OutputExistsError(f"{self._name()}: --force replaces only a previous result, and "
                                    f"this folder is not one: {why}")

    def _check_not_mounted(self, path: Path, st: os.stat_result) -> None:
        """A mount point is never renamed onto or over (EBUSY, after the work): refused now."""
        if is_mount_point(path, st):
            what = "folder" if self.kind == "dir" else "file"
            inside = (f"; give a new folder inside it (e.g. {str(self.path / 'result')!r})"
                      if self.kind == "dir" else "; choose another path")
            raise OutputError(f"{self._name()} is a mount point: a result is published by renaming "
                              f"it into place, and a mounted {what} cannot be renamed onto"
                              f"{inside}")

    def verify(self) -> Path:
        """Before publishing: the path still leads where :meth:`check` found, and what is there is
        what the check accepted (or nothing). Returns the real path.

        Raises:
            WriteError: the path now points elsewhere (a link or a folder on the way changed), or
                something else is there now (a result appeared, the folder was replaced); nothing
                is replaced.
        """
        if self.real is None:
            self.check()
        checked, seen = self.dest, self.seen
        try:
            now = real_path(self.path, self._name())
        except OutputError as exc:
            raise WriteError(self.path, f"{exc}; nothing was replaced") from None
        if now != checked:
            raise WriteError(self.path, f"it led to {str(checked)!r} when checked and leads to "
                             f"{str(now)!r} now; nothing was replaced")
        st = _lstat(now)
        if st is None:
            return now  # nothing there: nothing can be overwritten
        if _seen(st) != seen:
            what = ("something was created there" if seen is None
                    else "what was there was replaced by another file or folder")
            raise WriteError(self.path, f"{what} while the result was computed; nothing was replaced")
        try:
            self._check_existing(now, st)
        except OutputError as exc:
            raise WriteError(self.path, f"{exc} now; nothing was replaced") from None
        return now

    @property
    def replaces(self) -> bool:
        """Whether publishing may replace what is there (``force``, or a file ``update`` edits,
        and the check found one)."""
        return (self.force or (self.update and self.kind == "file")) and self.seen is not None


def is_mount_point(path: Path, st: os.stat_result | None = None) -> bool:
    """Whether ``path`` (a folder or a file) is a mount point: on another device than the folder
    holding it (a bind-mounted file too), or the root of its file system. Nothing can be renamed
    onto or over it (EBUSY)."""
    try:
        st = os.lstat(path) if st is None else st
        parent = os.lstat(Path(path).parent)
    except OSError:
        return False
    if stat.S_ISLNK(st.st_mode):
        return False
    return st.st_dev != parent.st_dev or (st.st_ino == parent.st_ino and st.st_dev == parent.st_dev)


def _json_object(path: Path) -> bool:
    """Whether ``path`` is a regular file holding a JSON object (read up to 64 MiB)."""
    try:
        if not stat.S_ISREG(os.lstat(path).st_mode):
            return False
        with open(path, "rb") as f:
            return isinstance(json.loads(f.read(1 << 26).decode("utf-8")), dict)
    except (OSError, ValueError):
        return False


def result_folder(*keys: str) -> Ours:
    """The mark of a command's result folder (:data:`Ours`): it holds one of ``keys``, a JSON
    object, as every result the command publishes does (a run's ``metrics.json`` ...)."""

    def ours(folder: Path) -> str | None:
        if any(_json_object(folder / k) for k in keys):
            return None
        return (f"it holds no {' or '.join(keys)} (a JSON object), which every result of the "
                "command holds")

    return ours


def listing(folder: Path) -> list[str]:
    """The names in ``folder``, sorted, without its lock file (:data:`LOCK_NAME`)."""
    return sorted(n for n in os.listdir(folder) if n != LOCK_NAME)


@contextmanager
def folder_lock(folder: Path, name: str, what: str = "another visionsync process") -> Iterator[None]:
    """Hold an exclusive lock on ``folder`` (created if missing) for the block.

    The lock is ``flock`` on :data:`LOCK_NAME` inside the folder: the kernel releases it when
    the process ends, however it ends, so a killed process leaves no stale lock (at most the
    empty lock file, which nothing counts). The file is removed when the block ends.

    Raises:
        OutputError: another process holds the lock (its process id named).
    """
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise OutputError(f"{name} is in use: {what} (process {holder}) is writing there; wait "
                              "until it ends, or choose another folder") from None
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:  # the holder removed it as we opened it: take the next one
            same = False
        if same:
            break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield
    finally:
        Path(path).unlink(missing_ok=True)
        os.close(fd)


def check_output(path: Path | str, kind: Kind = "dir", force: bool = False,
                 owns: Iterable[str] = (), update: bool = False, label: str = "output",
                 ours: Ours | None = None) -> OutputTarget:
    """:meth:`OutputTarget.check` of a new target; returns it."""
    return OutputTarget(Path(path), kind, force, frozenset(owns), update, label, ours).check()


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


def _temp_file(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=PARTIAL_SUFFIX, dir=path.parent)
    os.close(fd)
    return Path(name)


def atomic_write(path: Path | str, write: Callable[[Path], object]) -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it to ``path``.

    What ``write`` returns is ignored (``Path.write_text`` returns the count written). This is
    how files are written inside a result being assembled; an output the user named is written
    through its :class:`OutputTarget` (:func:`atomic_files`), which also refuses what it must not
    replace.

    Raises:
        WriteError: an ``OSError`` while writing (disk full, permission): it names ``path``,
            and the temporary file is removed.
    """
    path = Path(path)
    try:
        tmp = _temp_file(path)
    except OSError as exc:
        raise _write_error(path, exc) from exc
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; results are ordinary files
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, WriteError):
            raise
        raise _write_error(path, exc) from exc
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


@contextmanager
def atomic_dir(dest: OutputTarget | Path | str, force: bool = False,
               owns: Iterable[str] = ()) -> Iterator[Path]:
    """Yield a temporary folder that becomes ``dest`` when the block finishes.

    ``dest`` is checked first (:meth:`OutputTarget.check`) and verified again before it is
    published (:meth:`OutputTarget.verify`). If the block raises (or a signal arrives), the
    temporary folder is removed and ``dest`` is never touched. With ``force`` a previous result
    at ``dest`` is replaced only once the new one is complete.
    """
    target = (dest if isinstance(dest, OutputTarget)
              else OutputTarget(Path(dest), "dir", force, frozenset(owns)))
    target.check()
    out = target.dest
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=PARTIAL_SUFFIX, dir=out.parent))
    except OSError as exc:
        raise _write_error(target.path, exc) from exc
    try:
        ordinary_dir_mode(tmp)
        yield tmp
    except WriteError as exc:  # name the file as the user will look for it, not its temporary
        shutil.rmtree(tmp, ignore_errors=True)
        where = Path(str(exc.path))
        if where.is_relative_to(tmp):
            raise WriteError(target.path / where.relative_to(tmp), exc.why) from exc
        raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    try:
        with deferred():  # the check and the renames are not split by a signal
            _publish_dir(tmp, target.verify(), target.replaces)
            note_published([str(target.path)])
    except WriteError:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise _write_error(target.path, exc) from exc
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _publish_dir(tmp: Path, dest: Path, replace: bool) -> None:
    try:
        os.rename(tmp, dest)  # over nothing or an empty folder (POSIX), never over a result
        return
    except OSError as exc:
        if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST) or not replace:
            if exc.errno in (errno.ENOTEMPTY, errno.EEXIST):
                raise WriteError(dest, "a result appeared there while this one was computed; "
                                 "nothing was replaced") from None
            raise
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


# ------------------------------------------------------------------ files published as a unit
def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _manifest_doc(manifest: Path) -> dict[str, Any] | None:
    """A manifest's document; None when it is not one of ours (or not a regular file)."""
    try:
        if not stat.S_ISREG(os.lstat(manifest).st_mode):
            return None
        with open(manifest, "rb") as f:
            doc = json.loads(f.read(1 << 20).decode("utf-8"))
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) and isinstance(doc.get("files"), dict) else None


def _manifest_files(manifest: Path) -> dict[str, str] | None:
    """The files (name -> sha256) a manifest lists; None when it is not one of ours."""
    doc = _manifest_doc(manifest)
    try:
        return None if doc is None else {str(k): str(v["sha256"]) for k, v in doc["files"].items()}
    except (KeyError, TypeError, AttributeError):
        return None


def _unfinished(paths: Sequence[Path], manifest: Path) -> bool:
    """Whether ``paths`` and ``manifest`` are an earlier unit that was cut off while it was being
    published: the manifest (published first) lists exactly these files, some are missing, and
    every one present is the file it lists."""
    real = [Path(os.path.realpath(p)) for p in paths]
    listed = _manifest_files(Path(os.path.realpath(manifest)))
    if listed is None or set(listed) != {p.name for p in real}:
        return False
    present = [p for p in real if p.is_file()]
    if len(present) == len(real):
        return False
    return all(_sha256(p) == listed[p.name] for p in present)


def _unit_ours(manifest: Path, produced_by: str, mark: Callable[[Path], bool] | None) -> Ours:
    """A file of a unit is the command's own when the unit's manifest (written by
    ``produced_by``) lists it as it is, or it carries its format's own ``mark``; the manifest is
    when it is one of ``produced_by``'s."""

    def listed() -> dict[str, Any] | None:
        doc = _manifest_doc(Path(os.path.realpath(manifest)))
        if doc is None or (produced_by and doc.get("produced_by") != produced_by):
            return None
        return dict(doc["files"])

    def as_listed(path: Path, entry: Any) -> bool:
        try:  # the size first: a large file of someone else's is never read through
            return (isinstance(entry, dict) and entry.get("bytes") == os.lstat(path).st_size
                    and entry.get("sha256") == _sha256(path))
        except OSError:
            return False

    def ours(path: Path) -> str | None:
        files = listed()
        if files is not None and Path(path).name == Path(os.path.realpath(manifest)).name:
            return None
        if files is not None and as_listed(path, files.get(Path(path).name)):
            return None
        if mark is not None and mark(path):
            return None
        who = produced_by or "the command"
        return (f"no {manifest.name} of {who} lists it as it is now"
                + (f", and nothing in it shows that {who} wrote it" if mark is not None else ""))

    return ours


def unit_targets(paths: Sequence[Path], manifest: Path, force: bool = False,
                 label: str = "output", produced_by: str = "",
                 mark: Callable[[Path], bool] | None = None) -> list[OutputTarget]:
    """The checked targets of a result of several files published as one unit, its manifest
    last (:func:`atomic_files`).

    An earlier unit that was cut off while it was being published (some of its files missing,
    the others those its manifest lists) is no result to protect: it is replaced without
    ``force``. Any other existing file is refused unless ``force``, and with it unless it is the
    command's own: listed, as it is, by the unit's manifest (``produced_by``'s, when given), or
    recognised by its format's own ``mark`` (e.g. a header naming the command).
    """
    every = [*paths, manifest]
    force = force or _unfinished(paths, manifest)
    ours = _unit_ours(manifest, produced_by, mark)
    return [OutputTarget(Path(p), "file", force=force, label=label, ours=ours).check() for p in every]


@contextmanager
def atomic_files(targets: Sequence[OutputTarget], manifest: Mapping[str, Any] | None = None
                 ) -> Iterator[list[Path]]:
    """Yield one temporary file per target; when the block ends, every file is complete and they
    are published together.

    With ``manifest`` (extra fields of the document), the last target is the unit's manifest:
    JSON that lists every other file of the unit with its SHA-256, written by this function and
    published first, so a unit cut off while being published (a kill between two renames) is
    recognised (:func:`unit_targets`). Each target is verified (:meth:`OutputTarget.verify`)
    before anything is renamed; a rename that fails puts back every file already published.

    Raises:
        WriteError: a write failed, or a target changed since it was checked; nothing is
            published and no temporary is left.
    """
    for t in targets:
        if t.real is None:
            t.check()
    files = list(targets[:-1]) if manifest is not None else list(targets)
    temps: list[Path] = []
    try:
        for t in targets:
            temps.append(_temp_file(t.dest))
    except OSError as exc:
        for tmp in temps:
            tmp.unlink(missing_ok=True)
        raise _write_error(targets[len(temps)].path, exc) from exc
    try:
        yield temps[: len(files)]
        if manifest is not None:
            doc = {**manifest, "files": {
                t.dest.name: {"sha256": _sha256(tmp), "bytes": tmp.stat().st_size}
                for t, tmp in zip(files, temps)}}
            temps[-1].write_text(json.dumps(to_json(doc), indent=2) + "\n", encoding="utf-8")
        for tmp in temps:
            os.chmod(tmp, 0o666 & ~_umask())
        order = ([len(targets) - 1] if manifest is not None else []) + list(range(len(files)))
        with deferred():
            _publish_files([(targets[i], temps[i]) for i in order])
            note_published([str(t.path) for t in targets])
    except OSError as exc:
        for tmp in temps:
            tmp.unlink(missing_ok=True)
        raise _unit_write_error(exc, targets, temps) from exc
    except BaseException:
        for tmp in temps:
            tmp.unlink(missing_ok=True)
        raise


def _unit_write_error(exc: OSError, targets: Sequence[OutputTarget], temps: Sequence[Path]) -> WriteError:
    """The error of a unit's write, naming the file as the user will look for it: a temporary of
    the unit (or one a writer made beside it, e.g. a figure saved atomically into it) is the
    target it stands for."""
    where = exc.path if isinstance(exc, WriteError) else exc.filename
    why = exc.why if isinstance(exc, WriteError) else (exc.strerror or str(exc))
    if where is not None:
        name = Path(os.fsdecode(where) if isinstance(where, bytes) else str(where)).name
        for t, tmp in zip(targets, temps):
            if name == tmp.name or (name.startswith(f".{tmp.name}.") and name.endswith(PARTIAL_SUFFIX)):
                return WriteError(t.path, why)
        if isinstance(exc, WriteError):
            return exc
    return WriteError(targets[0].path, why)


def _publish_files(pairs: Sequence[tuple[OutputTarget, Path]]) -> None:
    dests = [t.verify() for t, _ in pairs]
    done: list[tuple[Path, Path | None]] = []  # (published, the file it replaced, kept aside)
    try:
        for (t, tmp), dest in zip(pairs, dests):
            old = None
            if t.replaces and os.path.lexists(dest):
                old = _temp_file(dest)
                os.replace(dest, old)
            try:
                _link_into_place(tmp, dest)
            except OSError:
                if old is not None:
                    os.replace(old, dest)
                raise
            done.append((dest, old))
    except BaseException:
        for dest, old in reversed(done):
            if old is not None:
                os.replace(old, dest)
            else:
                dest.unlink(missing_ok=True)
        raise
    for _, old in done:
        if old is not None:
            old.unlink(missing_ok=True)


def _link_into_place(tmp: Path, dest: Path) -> None:
    """``tmp`` becomes ``dest``, which must not exist: a hard link fails if something appeared."""
    try:
        os.link(tmp, dest)
    except FileExistsError:
        raise WriteError(dest, "a file appeared there while the result was computed; nothing was "
                         "replaced") from None
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV):
            raise
        if os.path.lexists(dest):  # a file system without hard links: check, then rename
            raise WriteError(dest, "a file appeared there while the result was computed; nothing "
                             "was replaced") from None
        os.replace(tmp, dest)
        return
    os.unlink(tmp)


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
    """``obj`` with NumPy values made plain and non-finite floats as None (JSON null).

    NumPy is not imported here: a NumPy value can only exist once something else imported it
    (a command that writes no array never pays for the import)."""
    np = sys.modules.get("numpy")
    if isinstance(obj, dict):
        return {str(k): to_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_json(v) for v in obj]
    if isinstance(obj, float) or (np is not None and isinstance(obj, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if np is not None and isinstance(obj, (np.integer, np.bool_)):
        return obj.item()
    if np is not None and isinstance(obj, np.ndarray):
        return to_json(obj.tolist())
    return obj


def write_json(path: Path | str, obj: Any) -> Path:
    """Write ``obj`` as indented JSON atomically (NaN and inf written as null)."""
    return write_text(path, json.dumps(to_json(obj), indent=2) + "\n")
