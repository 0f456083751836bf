"""Make .venv hold exactly a lock's versions: remove what no lock names, then check the rest.

    .venv/bin/python scripts/lock_sync.py [--check] LOCK [OTHER_LOCK ...]

Run by scripts/install.sh after ``pip install --require-hashes -r LOCK``. A distribution that is in
none of the given lock files (left from an earlier install) is uninstalled; the checkout itself
(visionsync) is kept. Then every package of LOCK must be installed at its locked version, else the
script fails naming the first differences (``--check``: nothing is removed, only checked). It
prints one line saying which lock the environment equals. Standard library only: it runs before
the package is installed.
"""

from __future__ import annotations

import re
import subprocess
import sys
from importlib import metadata

_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;\\]+)")


def canonical(name: str) -> str:
    """A distribution name as PEP 503 compares it."""
    return re.sub(r"[-_.]+", "-", name).lower()


class LockError(Exception):
    """A lock file that cannot be used: its one-line message names the file and the cause."""


def read_lock(path: str) -> dict[str, str]:
    """The pins of a lock file written by scripts/lock.sh: canonical name -> version.

    Raises:
        LockError: the file is missing, a folder, unreadable, not UTF-8 text, or pins nothing.
    """
    pins: dict[str, str] = {}
    try:
        with open(path, encoding="utf-8") as f:
            for line in f:
                m = _PIN.match(line)
                if m:
                    pins[canonical(m.group(1))] = m.group(2)
    except FileNotFoundError:
        raise LockError(f"lock file {path!r} does not exist") from None
    except IsADirectoryError:
        raise LockError(f"lock file {path!r} is a folder, not a file") from None
    except OSError as exc:
        raise LockError(f"lock file {path!r} cannot be read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise LockError(f"lock file {path!r} is not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at "
                        f"offset {exc.start})") from None
    if not pins:
        raise LockError(f"lock file {path!r} pins no package (NAME==VERSION lines)")
    return pins


def installed() -> dict[str, str]:
    """Installed distributions of this interpreter: canonical name -> version."""
    return {canonical(d.metadata["Name"]): d.version for d in metadata.distributions() if d.metadata["Name"]}


def main(argv: list[str]) -> int:
    """Exit statuses: 0 the environment is the lock; 1 it differs; 2 bad input (one line)."""
    try:
        return _sync(argv)
    except LockError as exc:
        print(f"lock_sync.py: error: {exc}", file=sys.stderr)
        return 2
    except subprocess.CalledProcessError as exc:
        print(f"lock_sync.py: error: pip uninstall failed (exit status {exc.returncode})", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("lock_sync.py: interrupted", file=sys.stderr)
        return 130


def _sync(argv: list[str]) -> int:
    check_only = bool(argv) and argv[0] == "--check"
    argv = argv[1:] if check_only else argv
    options = [a for a in argv if a.startswith("-")]
    if not argv or options:
        what = f"unknown option {options[0]!r}" if options else "no lock file given"
        print(f"lock_sync.py: error: {what}; usage: lock_sync.py [--check] LOCK [OTHER_LOCK ...]",
              file=sys.stderr)
        return 2
    wanted = read_lock(argv[0])
    known = set(wanted)
    for other in argv[1:]:
        known |= set(read_lock(other))
    stray = sorted(n for n in installed() if n not in known and n != "visionsync")
    if stray and not check_only:
        print(f"removing {len(stray)} package(s) that no lock names: {', '.join(stray)}")
        subprocess.run([sys.executable, "-m", "pip", "uninstall", "-q", "-y", *stray], check=True)
    have = installed()
    wrong = [f"{n} {have.get(n, 'missing')} (locked {v})"
             for n, v in sorted(wanted.items()) if have.get(n) != v]
    if wrong:
        print(f"error: the environment differs from {argv[0]}: {'; '.join(wrong[:5])}", file=sys.stderr)
        return 1
    extra = sorted(n for n in have if n not in wanted and n != "visionsync")
    also = f" (and {len(extra)} of another lock)" if extra else ""
    print(f"environment: the {len(wanted)} packages of {argv[0]} at their locked versions{also}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
