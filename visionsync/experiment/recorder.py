"""The recorder: named channels (name, shape, unit), one stream per rate.

A :class:`Stream` is laid out from the :class:`~visionsync.measurements.Channel` declarations of
the parts that produce its signals; :meth:`Stream.arrays` cuts the rows into named arrays by the
declared shapes, so no column offset is ever computed by hand. A stream whose number of rows is
known before the run (``control``: one row per recorded tick) is preallocated and written row by
row (:meth:`Stream.row`; a row of another width than declared is refused); an event stream (frames, messages,
measurements) grows a flat list of Python floats that its producer appends to. Streams of a run:

* ``control`` — control ticks (every ``timing.record_dt``, plus the tick that stopped a
  diverged run); its arrays keep their plain names (``t``, ``left/tau``, …);
* ``frames`` — camera frames (one row per frame), arrays named ``frames/…``;
* ``link`` — synchronization messages as delivered, arrays named ``link/…``;
* ``nis``, ``estimates`` — a dynamics filter's innovations and estimates, ``nis/…``, ``estimates/…``.

A run folder stores the arrays (``timeseries.npz``), one CSV per stream (``<stream>.csv``, a
header of ``name[index] [unit]``) and the channel table (``channels.json``);
:func:`read_channels` reads them back by name.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from visionsync.errors import ConfigError
from visionsync.measurements import Channel, Logs

__all__ = ["Channel", "Stream", "Recorder", "read_channels", "event_streams", "PY_FLOAT_BYTES"]

#: Memory of one recorded value while the run is in progress (a float object and its list slot).
PY_FLOAT_BYTES = 32


class Stream:
    """Rows of one rate.

    Args:
        name: stream name (``control``, ``frames``, ``link``).
        channels: the row layout, in order.
        prefix: prefix of the array names (``""`` for the control stream).
        rows: preallocate this many rows (written with :meth:`row`); None: a growing buffer.

    Attributes:
        buffer: the flat rows (an event stream's producer appends with ``buffer.extend(row)``).
    """

    def __init__(
        self, name: str, channels: Iterable[Channel], prefix: str | None = None, rows: int | None = None
    ) -> None:
        self.name = name
        self.channels = tuple(channels)
        names = [c.name for c in self.channels]
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ValueError(f"stream {name!r}: duplicate channel names {', '.join(dup)}")
        self.prefix = f"{name}/" if prefix is None else prefix
        self.width = sum(c.width for c in self.channels)
        self.buffer: list[float] = [math.nan] * (rows * self.width) if rows is not None else []
        self._capacity = rows
        #: Values written into a preallocated buffer (a writer that unrolls :meth:`row` keeps it).
        self.end = 0

    def row(self, values: list[float]) -> None:
        """Write the next preallocated row (``values`` laid out as :attr:`channels`; the rows are
        Python floats until :meth:`arrays`: one slice assignment a row, the 1 kHz path).

        Raises:
            ValueError: ``values`` is not one row wide, or every preallocated row is written.
        """
        end, w = self.end, self.width
        if len(values) != w or end + w > len(self.buffer):
            raise ValueError(f"stream {self.name!r}: a row of {len(values)} values, {w} declared "
                             f"({end // max(w, 1)} of {self._capacity} rows written)")
        self.buffer[end : end + w] = values
        self.end = end + w

    @property
    def rows(self) -> int:
        """Samples recorded so far."""
        if self._capacity is not None:
            return self.end // self.width if self.width else 0
        return len(self.buffer) // self.width if self.width else 0

    def arrays(self) -> dict[str, NDArray[np.float64]]:
        """Named arrays, shape (N, *channel.shape)."""
        values = self.buffer if self._capacity is None else self.buffer[: self.end]
        if len(values) % max(self.width, 1):
            raise RuntimeError(f"stream {self.name!r}: {len(values)} values do not fill rows of {self.width}")
        raw = np.array(values, dtype=float).reshape(-1, self.width)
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


def event_streams(parts: Iterable[object]) -> list[Stream]:
    """The event streams the parts that log (:class:`~visionsync.measurements.Logs`) declare,
    in the order first declared, each attached to its producers; parts of one stream must
    declare it alike (several cameras share ``frames``, two filters ``nis``).

    Raises:
        ValueError: two parts declare one stream differently.
    """
    layouts: dict[str, list[Channel]] = {}
    producers = [p for p in parts if isinstance(p, Logs)]
    for p in producers:
        mine: dict[str, list[Channel]] = {}
        for c in p.log_channels():
            mine.setdefault(c.stream, []).append(c)
        for name, chans in mine.items():
            if layouts.setdefault(name, chans) != chans:
                raise ValueError(f"stream {name!r} declared twice, differently: by {type(p).__name__}")
    streams = [Stream(name, chans) for name, chans in layouts.items()]
    buffers: Mapping[str, list[float]] = {s.name: s.buffer for s in streams}
    for p in producers:
        p.attach_log(buffers)
    return streams


def read_channels(folder: Path) -> dict[str, dict[str, object]]:
    """The channel table of a run folder, by array name (stream, shape, unit)."""
    rows = json.loads((Path(folder) / "channels.json").read_text())
    return {r["name"]: r for r in rows}
