"""Run folders, written atomically: nothing half-written ever looks like a finished result.

A run folder holds ``config.toml`` (the resolved config), ``timeseries.npz`` (plain arrays,
``numpy.load`` reads them; no pickles), ``metrics.json`` (status, message, metrics, scene facts)
and ``figures/*.png``. The folder is assembled under a temporary name beside its destination and
renamed into place at the end; an existing non-empty destination is never overwritten.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from visionsync.errors import OutputExistsError

__all__ = ["check_output_dir", "atomic_dir", "write_json", "write_text", "save_arrays", "load_arrays"]


def check_output_dir(path: Path) -> None:
    """Raise OutputExistsError if ``path`` exists and is not an empty directory."""
    if path.exists() and (not path.is_dir() or any(path.iterdir())):
        raise OutputExistsError(f"output {str(path)!r} already exists and is not empty; choose another --out")


@contextmanager
def atomic_dir(dest: Path) -> Iterator[Path]:
    """Yield a temporary directory that replaces ``dest`` when the block finishes.

    If the block raises, the temporary directory is kept beside ``dest`` (its name is logged by
    the caller) only when it holds something; ``dest`` is never touched.
    """
    dest = Path(dest)
    check_output_dir(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", suffix=".partial", dir=dest.parent))
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if dest.exists():
        dest.rmdir()  # empty (checked above)
    os.replace(tmp, dest)


def _atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    _atomic_write(Path(path), lambda p: p.write_text(text))


def write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON atomically (NaN written as null)."""
    write_text(Path(path), json.dumps(_clean(obj), indent=2, sort_keys=False) + "\n")


def _clean(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if np.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    return obj


def save_arrays(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Save named arrays to an ``.npz`` atomically (names keep their '/' separators)."""

    def write(p: Path) -> None:
        with open(p, "wb") as f:
            np.savez_compressed(f, **arrays)  # type: ignore[arg-type]

    _atomic_write(Path(path), write)


def load_arrays(path: Path) -> dict[str, np.ndarray]:
    """Arrays of a ``timeseries.npz``."""
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}
