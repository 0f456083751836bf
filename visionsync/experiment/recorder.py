"""The recorder: named channels (name, shape, unit), one stream per rate.

A :class:`Stream` declares its channels once; the runner appends one flat row of Python floats
per sample (the hot path: ``list.extend``), and :meth:`Stream.arrays` cuts the rows into named
arrays by the declared shapes, so no column offset is ever computed by hand. Streams of a run:

* ``control`` — control ticks (every ``timing.record_dt``, plus the tick that stopped a
  diverged run); its arrays keep their plain names (``t``, ``left/tau``, …);
* ``frames`` — camera frames (one row per frame), arrays named ``frames/…``;
* ``link`` — synchronization messages as delivered, arrays named ``link/…``.

A run folder stores the arrays (``timeseries.npz``), one CSV per stream (``<stream>.csv``, a
header of ``name[index] [unit]``) and the channel table (``channels.json``);
:func:`read_channels` reads them back by name.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from visionsync.errors import ConfigError

__all__ = ["Channel", "Stream", "Recorder", "read_channels", "PY_FLOAT_BYTES"]

#: Memory of one recorded value while the run is in progress (a float object and its list slot).
PY_FLOAT_BYTES = 32


@dataclass(frozen=True)
class Channel:
    """One recorded signal.

    Attributes:
        name: its name, e.g. ``"left/tau"``.
        shape: shape of one sample, e.g. ``(2,)``; ``()`` for a scalar.
        unit: SI unit, e.g. ``"N m"``; ``""`` for dimensionless.
    """

    name: str
    shape: tuple[int, ...]
    unit: str = ""

    @property
    def width(self) -> int:
        """Floats per sample."""
        return math.prod(self.shape)


class Stream:
    """Rows of one rate.

    Args:
        name: stream name (``control``, ``frames``, ``link``).
        channels: the row layout, in order.
        prefix: prefix of the array names (``""`` for the control stream).

    Attributes:
        buffer: the flat rows (append with ``buffer.extend(row)``).
    """

    def __init__(self, name: str, channels: Iterable[Channel], prefix: str | None = None) -> None:
        self.name = name
        self.channels = tuple(channels)
        names = [c.name for c in self.channels]
        if len(set(names)) != len(names):
            raise ValueError(f"stream {name!r}: duplicate channel names")
        self.prefix = f"{name}/" if prefix is None else prefix
        self.width = sum(c.width for c in self.channels)
        self.buffer: list[float] = []

    @property
    def rows(self) -> int:
        """Samples recorded so far."""
        return len(self.buffer) // self.width if self.width else 0

    def arrays(self) -> dict[str, NDArray[np.float64]]:
        """Named arrays, shape (N, *channel.shape)."""
        if len(self.buffer) % max(self.width, 1):
            raise RuntimeError(
                f"stream {self.name!r}: {len(self.buffer)} values do not fill rows of {self.width}"
            )
        raw = np.array(self.buffer, dtype=float).reshape(-1, self.width)
        out, col = {}, 0
        for c in self.channels:
            out[self.prefix + c.name] = raw[:, col : col + c.width].reshape((-1, *c.shape))
            col += c.width
        return out

    def table(self) -> list[dict[str, object]]:
        """The channel table (for ``channels.json``)."""
        return [
            {"stream": self.name, "name": self.prefix + c.name, "shape": list(c.shape), "unit": c.unit}
            for c in self.channels
        ]


class Recorder:
    """The streams of one run."""

    def __init__(self, streams: Iterable[Stream]) -> None:
        self.streams = {s.name: s for s in streams}

    def __getitem__(self, name: str) -> Stream:
        return self.streams[name]

    def arrays(self) -> dict[str, NDArray[np.float64]]:
        """Every stream's arrays by name."""
        out: dict[str, NDArray[np.float64]] = {}
        for s in self.streams.values():
            out.update(s.arrays())
        return out

    def table(self) -> list[dict[str, object]]:
        """Every channel of every stream."""
        return [row for s in self.streams.values() for row in s.table()]

    @staticmethod
    def check_memory(rows: int, width: int, what: str) -> None:
        """Refuse a run whose recording would not fit in half of the machine's memory.

        Raises:
            ConfigError: with the estimate and what to change.
        """
        need = rows * width * PY_FLOAT_BYTES
        try:
            avail = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES")
        except (ValueError, OSError, AttributeError):  # pragma: no cover - not on Linux
            return
        if need > avail // 2:
            raise ConfigError(
                f"{what}: recording {rows} samples x {width} values needs ~{need / 2**30:.1f} GiB, more "
                f"than half the {avail / 2**30:.1f} GiB available; raise timing.record_dt or shorten the run"
            )


def read_channels(folder: Path) -> dict[str, dict[str, object]]:
    """The channel table of a run folder, by array name (stream, shape, unit)."""
    rows = json.loads((Path(folder) / "channels.json").read_text())
    return {r["name"]: r for r in rows}
