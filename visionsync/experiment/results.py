"""Run folders, written atomically: nothing half-written ever looks like a finished result.

A run folder holds ``config.toml`` (the resolved config), ``timeseries.npz`` (plain arrays,
``numpy.load`` reads them; no pickles), ``metrics.json`` (status, message, metrics, scene facts)
and ``figures/*.png``. The folder is assembled under a temporary name beside its destination and
renamed into place at the end (:func:`visionsync.atomic.atomic_dir`); an existing non-empty
destination is never overwritten unless asked (``--force``), and then only by a complete result.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from visionsync.atomic import OutputTarget, atomic_dir, atomic_write, write_json, write_text

__all__ = ["check_output_dir", "atomic_dir", "write_json", "write_text", "save_arrays", "load_arrays"]


def check_output_dir(path: Path, force: bool = False, owns: tuple[str, ...] = ()) -> None:
    """Raise unless ``path`` can become a result folder (see :class:`visionsync.atomic.OutputTarget`).

    Raises:
        OutputExistsError: ``path`` exists and is not empty (and ``force`` was not given).
        OutputError: ``path`` is a file, lies under one, or cannot be created.
    """
    OutputTarget(Path(path), "dir", force=force, owns=frozenset(owns)).check()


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
