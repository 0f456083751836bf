"""Run folders, written atomically: nothing half-written ever looks like a finished result.

A run folder holds ``config.toml`` (the resolved config), ``timeseries.npz`` (plain arrays,
``numpy.load`` reads them; no pickles), ``metrics.json`` (status, message, metrics, scene facts)
and ``figures/*.png``. The folder is assembled under a temporary name beside its destination and
renamed into place at the end; an existing non-empty destination is never overwritten.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from visionsync.atomic import atomic_write, ordinary_dir_mode, write_json, write_text
from visionsync.errors import OutputExistsError

__all__ = ["check_output_dir", "atomic_dir", "write_json", "write_text", "save_arrays", "load_arrays"]


def check_output_dir(path: Path) -> None:
    """Raise OutputExistsError if ``path`` exists and is not an empty directory."""
    if path.exists() and (not path.is_dir() or any(path.iterdir())):
        raise OutputExistsError(f"output {str(path)!r} already exists and is not empty; choose another --out")


@contextmanager
def atomic_dir(dest: Path) -> Iterator[Path]:
    """Yield a temporary directory that replaces ``dest`` when the block finishes.

    If the block raises, the temporary directory is removed and ``dest`` is never touched.
    """
    dest = Path(dest)
    check_output_dir(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", suffix=".partial", dir=dest.parent))
    ordinary_dir_mode(tmp)
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if dest.exists():
        dest.rmdir()  # empty (checked above)
    os.replace(tmp, dest)


def save_arrays(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Save named arrays to an ``.npz`` atomically (names keep their '/' separators)."""

    def write(p: Path) -> None:
        with open(p, "wb") as f:
            # The stubs type **kwds like allow_pickle (bool); the arrays are what they take.
            np.savez_compressed(f, **arrays)  # type: ignore[arg-type]

    atomic_write(Path(path), write)


def load_arrays(path: Path) -> dict[str, np.ndarray]:
    """Arrays of a ``timeseries.npz``."""
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}
