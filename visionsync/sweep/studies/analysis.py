"""Reading a study's rows: curves over seeds, crossings, the first unstable point."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from visionsync.sweep.figures import aggregate

__all__ = ["Curve", "curve", "draw_curve", "select", "crossing", "first_bad", "mm"]

Row = Mapping[str, Any]


class Curve(NamedTuple):
    """A metric against one swept key, over seeds.

    Attributes:
        x: the key's values, sorted, shape (n,).
        mean, std, lo, hi: the metric over the seeds that finished ok, shape (n,) (NaN where none did).
        bad: whether any seed of the point did not finish ok, shape (n,).
    """

    x: NDArray[np.float64]
    mean: NDArray[np.float64]
    std: NDArray[np.float64]
    lo: NDArray[np.float64]
    hi: NDArray[np.float64]
    bad: NDArray[np.bool_]


def select(rows: Sequence[Row], **where: Any) -> list[Row]:
    """The rows whose params match every ``key=value`` (keys with ``__`` for ``.``)."""
    want = {k.replace("__", "."): v for k, v in where.items()}
    return [r for r in rows if all(_same(r["params"].get(k), v) for k, v in want.items())]


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)
    return bool(a == b)


def curve(rows: Sequence[Row], x: str | Callable[[Row], float], metric: str) -> Curve:
    """The metric of ``rows`` against ``x`` (a swept key, or a function of a row)."""
    xf: Callable[[Row], float] = (lambda r: float(r["params"][x])) if isinstance(x, str) else x
    by_x: dict[float, list[Row]] = {}
    for r in rows:
        by_x.setdefault(round(xf(r), 12), []).append(r)
    xs = sorted(by_x)
    pts = [aggregate(by_x[v], metric) for v in xs]
    col = lambda k: np.array([p[k] for p in pts], dtype=float)  # noqa: E731
    return Curve(
        np.array(xs, dtype=float),
        col("mean"),
        col("std"),
        col("min"),
        col("max"),
        np.array([p["bad"] > 0 for p in pts], dtype=bool),
    )


def crossing(x: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64]) -> float | None:
    """The first x where ``a`` rises to ``b`` (linear between grid points), None if it never does.

    Points where either is NaN (a run that did not finish) end the search there.
    """
    d = a - b
    for i in range(len(x)):
        if not (math.isfinite(d[i])):
            return None
        if d[i] >= 0:
            if i == 0:
                return float(x[0])
            return float(x[i - 1] + (x[i] - x[i - 1]) * (-d[i - 1]) / (d[i] - d[i - 1]))
    return None


def first_bad(c: Curve) -> float | None:
    """The smallest x at which a run did not finish ok."""
    idx = np.nonzero(c.bad)[0]
    return float(c.x[idx[0]]) if idx.size else None


def mm(v: float | None, digits: int = 2) -> str:
    """Metres as millimetres text ("n/a" for None or NaN)."""
    if v is None or not math.isfinite(v):
        return "n/a"
    return f"{v * 1e3:.{digits}f} mm"


def draw_curve(ax: Any, c: Curve, *, color: str, label: str, style: str = "o-", x_scale: float = 1.0,
               y_scale: float = 1e3, alpha: float = 0.2, bad_y: float = 0.97, bad_marker: str = "x") -> None:
    """A study's curve on ``ax``: the mean over the seeds that finished ok, a band from their min
    to max, and a marker at the top (``bad_y``, in axes units) where a seed did not finish ok."""
    ok = ~c.bad
    ax.plot(c.x[ok] * x_scale, c.mean[ok] * y_scale, style, ms=3, color=color, label=label)
    ax.fill_between(c.x[ok] * x_scale, c.lo[ok] * y_scale, c.hi[ok] * y_scale, color=color, alpha=alpha, lw=0)
    if c.bad.any():
        ax.plot(c.x[c.bad] * x_scale, np.full(int(c.bad.sum()), bad_y), bad_marker, color=color,
                transform=ax.get_xaxis_transform(), clip_on=False)
