"""Figures of a sweep: curves with their spread over seeds, heatmaps, the stability boundary.

* one curve figure per plotted metric and numeric swept key: the metric's mean over seeds against
  the key (one line per combination of the other swept keys), a band from its minimum to its
  maximum over seeds, and where any seed of a point did not finish ``ok`` a red × at the top and a
  dotted line at the first such value (the stability boundary along that line);
* one heatmap per metric and pair of numeric swept keys (per combination of the other keys): the
  mean over seeds in each cell, cells where a run diverged crossed out and the boundary between
  stable and unstable cells drawn.

Figures are built on :class:`matplotlib.figure.Figure` (no pyplot, no GUI) and saved atomically;
the drawing functions take an Axes and return it.
"""

from __future__ import annotations

import difflib
import itertools
import logging
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import LogNorm, Normalize
from matplotlib.figure import Figure
from matplotlib.transforms import blended_transform_factory

from visionsync.plots.run import save_figure

__all__ = [
    "sweep_figures",
    "plot_curves",
    "plot_map",
    "numeric_keys",
    "aggregate",
    "Point",
    "MAX_LINES",
    "MAX_MAPS",
]

log = logging.getLogger(__name__)

#: Lines per curve figure, and heatmaps per pair of keys (the rest are named in the log).
MAX_LINES = 10
MAX_MAPS = 4


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def numeric_keys(rows: Sequence[Mapping[str, Any]], keys: Sequence[str]) -> list[str]:
    """The swept keys whose values are numbers and take at least two values."""
    out = []
    for k in keys:
        vals = [r["params"].get(k) for r in rows]
        if vals and all(_is_number(v) for v in vals) and len(set(vals)) > 1:
            out.append(k)
    return out


def _varying(rows: Sequence[Mapping[str, Any]], keys: Sequence[str]) -> list[str]:
    return [k for k in keys if len({repr(r["params"].get(k)) for r in rows}) > 1]


class Point(dict[str, float]):
    """Aggregate of one point over seeds: ``mean``, ``std``, ``min``, ``max`` of the metric over the
    runs that finished ``ok``, ``n`` runs, ``bad`` runs that did not finish ok."""


def aggregate(rows: Iterable[Mapping[str, Any]], metric: str) -> Point:
    """The metric over the rows (seeds) of one point."""
    vals, n, bad = [], 0, 0
    for r in rows:
        n += 1
        if r["status"] != "ok":
            bad += 1
            continue
        v = r.get("metrics", {}).get(metric)
        if v is not None and math.isfinite(v):
            vals.append(float(v))
    a = np.array(vals)
    nan = float("nan")
    return Point(
        mean=float(a.mean()) if a.size else nan,
        std=float(a.std()) if a.size else nan,
        min=float(a.min()) if a.size else nan,
        max=float(a.max()) if a.size else nan,
        n=n,
        bad=bad,
    )


def _label(keys: Sequence[str], values: Sequence[Any]) -> str:
    return (
        ", ".join(
            f"{k.split('.')[-1]}={v:g}" if _is_number(v) else f"{k.split('.')[-1]}={v}"
            for k, v in zip(keys, values)
        )
        or "all"
    )


def _spans(values: Sequence[float], ratio: float = 50.0) -> bool:
    pos = [v for v in values if v > 0 and math.isfinite(v)]
    return (
        len(pos) == len([v for v in values if math.isfinite(v)])
        and len(pos) > 1
        and max(pos) / min(pos) > ratio
    )


def plot_curves(
    ax: Axes,
    rows: Sequence[Mapping[str, Any]],
    key: str,
    metric: str,
    group_keys: Sequence[str] = (),
    max_lines: int = MAX_LINES,
) -> Axes:
    """Metric against ``key``: mean over seeds, min–max band, non-ok points and the boundary marked."""
    groups: dict[tuple[Any, ...], list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(r["params"].get(k) for k in group_keys), []).append(r)
    names = list(groups)[:max_lines]
    if len(groups) > max_lines:
        log.info("sweep figure %s vs %s: %d of %d lines drawn", metric, key, max_lines, len(groups))
    colors = [f"C{i % 10}" for i in range(len(names))]
    top = blended_transform_factory(ax.transData, ax.transAxes)
    xs_all: list[float] = []
    ys_all: list[float] = []
    boundary_labelled = False
    for g, color in zip(names, colors):
        by_x: dict[float, list[Mapping[str, Any]]] = {}
        for r in groups[g]:
            by_x.setdefault(float(r["params"][key]), []).append(r)
        xs = sorted(by_x)
        pts = [aggregate(by_x[x], metric) for x in xs]
        mean = np.array([p["mean"] for p in pts])
        lo, hi = np.array([p["min"] for p in pts]), np.array([p["max"] for p in pts])
        ax.plot(xs, mean, "o-", ms=3, lw=1.3, color=color, label=_label(group_keys, g))
        if any(p["n"] - p["bad"] > 1 for p in pts):
            ax.fill_between(xs, lo, hi, color=color, alpha=0.2, lw=0)
        bad = [x for x, p in zip(xs, pts) if p["bad"]]
        if bad:
            ax.plot(bad, [0.97] * len(bad), "x", color="red", ms=6, mew=1.5, transform=top, clip_on=False)
            ax.axvline(
                bad[0],
                color=color,
                ls=":",
                lw=1.2,
                label=None if boundary_labelled else "first non-ok run (boundary)",
            )
            boundary_labelled = True
        xs_all += xs
        ys_all += [v for v in mean if math.isfinite(v)]
    if _spans(xs_all):
        ax.set_xscale("log")
    if _spans(ys_all, 20.0):
        ax.set_yscale("log")
    ax.set_xlabel(key)
    ax.set_ylabel(metric)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    return ax


def plot_map(ax: Axes, rows: Sequence[Mapping[str, Any]], x_key: str, y_key: str, metric: str) -> Axes:
    """Heatmap of the metric's mean over seeds; non-ok cells crossed, the stable/unstable border drawn."""
    xs = sorted({float(r["params"][x_key]) for r in rows})
    ys = sorted({float(r["params"][y_key]) for r in rows})
    cells: dict[tuple[int, int], list[Mapping[str, Any]]] = {}
    for r in rows:
        cells.setdefault(
            (ys.index(float(r["params"][y_key])), xs.index(float(r["params"][x_key]))), []
        ).append(r)
    z = np.full((len(ys), len(xs)), np.nan)
    bad = np.zeros_like(z, dtype=bool)
    seen = np.zeros_like(bad)
    for (i, j), rs in cells.items():
        p = aggregate(rs, metric)
        z[i, j], bad[i, j], seen[i, j] = p["mean"], p["bad"] > 0, True
    finite = z[np.isfinite(z)]
    norm: Normalize
    if finite.size and finite.min() > 0 and finite.max() / finite.min() > 20:
        norm = LogNorm(finite.min(), finite.max())
    else:
        norm = Normalize(*(float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0))
    im = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis", norm=norm, interpolation="nearest")
    ax.figure.colorbar(im, ax=ax, label=metric)
    for i, j in zip(*np.nonzero(bad)):
        ax.plot(j, i, "x", color="red", ms=7, mew=1.5)
    for i in range(len(ys)):  # the border between cells that finished ok and cells that did not
        for j in range(len(xs)):
            if j + 1 < len(xs) and seen[i, j] and seen[i, j + 1] and bad[i, j] != bad[i, j + 1]:
                ax.plot([j + 0.5, j + 0.5], [i - 0.5, i + 0.5], color="red", lw=2)
            if i + 1 < len(ys) and seen[i, j] and seen[i + 1, j] and bad[i, j] != bad[i + 1, j]:
                ax.plot([j - 0.5, j + 0.5], [i + 0.5, i + 0.5], color="red", lw=2)
    ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs], rotation=60 if len(xs) > 8 else 0, fontsize=7)
    ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys], fontsize=7)
    ax.set_xlabel(x_key)
    ax.set_ylabel(y_key)
    return ax


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", text).strip("_")


def _save(fig: Figure, path: Path) -> Path:
    save_figure(fig, path)
    return path


def _metrics(rows: Sequence[Mapping[str, Any]], wanted: Sequence[str]) -> list[str]:
    have: set[str] = set()
    for r in rows:
        have.update(r.get("metrics", {}))
    out = []
    for m in wanted:
        if m in have:
            out.append(m)
        elif have:
            near = difflib.get_close_matches(m, sorted(have), n=3)
            log.warning(
                "sweep figures: no metric %r in the results%s",
                m,
                f"; did you mean {', '.join(near)}?" if near else "",
            )
    return out


def sweep_figures(result: Any, folder: Path) -> list[Path]:
    """Every curve and heatmap of a :class:`~visionsync.sweep.run.SweepResult` into ``folder``."""
    rows = result.ordered_rows()
    keys = result.spec.swept_keys
    numeric = numeric_keys(rows, keys)
    varying = _varying(rows, keys)
    out: list[Path] = []
    for metric in _metrics(rows, result.spec.metrics):
        for key in numeric:
            others = [k for k in varying if k != key]
            fig = Figure(figsize=(7.0, 4.5), layout="constrained")
            plot_curves(fig.add_subplot(), rows, key, metric, others)
            fig.suptitle(f"{result.spec.name}: {metric} vs {key} (mean over seeds, band min-max)", fontsize=9)
            out.append(_save(fig, folder / f"curve_{_slug(metric)}__{_slug(key)}.png"))
        for x_key, y_key in itertools.combinations(numeric, 2):
            others = [k for k in varying if k not in (x_key, y_key)]
            groups: dict[tuple[Any, ...], list[Mapping[str, Any]]] = {}
            for r in rows:
                groups.setdefault(tuple(r["params"].get(k) for k in others), []).append(r)
            for n, (g, rs) in enumerate(list(groups.items())[:MAX_MAPS]):
                fig = Figure(figsize=(7.0, 5.0), layout="constrained")
                plot_map(fig.add_subplot(), rs, x_key, y_key, metric)
                fig.suptitle(
                    f"{result.spec.name}: {metric} ({_label(others, g)}; x: did not finish ok)", fontsize=9
                )
                suffix = f"__{n}" if len(groups) > 1 else ""
                out.append(
                    _save(fig, folder / f"map_{_slug(metric)}__{_slug(x_key)}__{_slug(y_key)}{suffix}.png")
                )
            if len(groups) > MAX_MAPS:
                log.info("sweep figures: %d of %d maps of %s x %s drawn", MAX_MAPS, len(groups), x_key, y_key)
    return out
