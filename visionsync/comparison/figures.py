"""Figures of ``visionsync compare``: every run overlaid, one colour per feedback mode.

With synchronization solid, without dashed; a camera mode's second estimator lighter and thinner.
The figures carry no legend: the page shows one for all of them (:func:`legend_entries`). The
synchronization error is drawn on a log scale with the start of the steady part marked and each
run's largest value before and after it (○ transient, △ steady): what the headline compares. The
y range of the other panels follows the runs that finished, so a run that stopped is drawn up to
its stop (marked ×) without flattening the others; where such a run leaves the axes the panel says
so ("clipped", a ▲ where it leaves), and a 0–0.5 s panel on the right (log scale) shows every run
whole wherever a run stopped in that time; symlog tick labels are thinned so that none overprints
another (:func:`thin_ticks`).
Figures are 9 in wide at :data:`DPI` (1350 px) and are built on
:class:`matplotlib.figure.Figure` (no pyplot state); none is shown.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import to_hex
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter
from numpy.typing import NDArray

from visionsync.atomic import write_bytes
from visionsync.comparison.rows import PRESETS, Column

__all__ = ["MODE_COLOURS", "DPI", "WIDTH_IN", "ZOOM_S", "VELOCITY_RMS_S", "FIGURES", "compare_figures",
           "save_figure_png", "rolling_rms", "legend_entries", "thin_ticks"]

#: Colour of each feedback mode in every figure (matplotlib's tab10).
MODE_COLOURS = {m: p.colour for m, p in PRESETS.items()}
#: Resolution [dots per inch] and width [in] of every figure (1350 px).
DPI, WIDTH_IN = 150, 9.0
#: The zoom panel's time span where runs stop early [s].
ZOOM_S = 0.5
#: Window of the velocity-estimate error's rolling RMS [s].
VELOCITY_RMS_S = 0.05
_STYLE = {"sync": "-", "nosync": "--"}

#: Every figure: stem → (title, caption).
FIGURES = {
    "sync_error": ("Synchronization error ‖ε₁₂‖", "The true synchronization error (eq. 4.1, task frame) of "
                   "every run, with synchronization (top) and without (bottom), on a log scale; the dotted "
                   "line is the start of the steady part, ○ each finished run's largest value before it (the "
                   "start-up transient) and △ after it. The headline ranks by the RMS after the line."),
    "sync_integral": ("Synchronization integral β∫ε", "What the synchronization term's integral (eq. 4.2) "
                      "adds to the first arm's reference, each axis (the second arm's is its negative), runs "
                      "with synchronization. On the welded pot ε cannot reach zero, so without an "
                      "anti-wind-up it grows with every offset, its sign set by the offset's."),
    "pot_error": ("Pot position error ‖p − p_d‖", "The carried pot's centre against its path (eq. 5.1); "
                  "solid with synchronization, dashed without."),
    "internal_force": ("Internal force on the welded pot", "Tension (> 0) or compression (< 0) between the "
                       "two grasps, with synchronization (top) and without (bottom)."),
    "tracking_error": ("Tracking error ‖x̃‖ per arm", "The true end-effector error against the task's "
                       "target; solid with synchronization, dashed without."),
    "estimate_error": ("Camera estimate against the truth", "Each camera mode's end-effector estimate, the "
                       "position its controller acts on, against the true end effector, both in the "
                       "arm's believed base frame; solid with synchronization, dashed without."),
    "velocity_estimate_error": ("Velocity-estimate error, 50 ms rolling RMS", "‖ẋ̂ − ẋ‖ of the rate each "
                                "controller acts on (lag included), as an RMS over a sliding 50 ms window; "
                                "runs with synchronization."),
    "theta_hat": ("Parameter estimates Θ̂ (eq. 3.13)", "Each arm's adapted parameters (the pot's mass and "
                  "the welded constraint enter through them), runs with synchronization; each panel names "
                  "the arm's own Θ without the pot: the adaptation law tracks, it need not identify."),
    "torque": ("Joint torques τ, with synchronization", "Each joint's torque; runs with synchronization."),
}

Key = tuple[str, str]
Series = Mapping[str, NDArray[np.float64]]
Runs = Mapping[Key, Series]


def _z(column: str) -> float:
    """The reference (``ideal``) is drawn over the others, so it stays visible under noise."""
    return 3.0 if Column.parse(column).preset.reference else 2.0


def _norm(y: NDArray[np.float64]) -> NDArray[np.float64]:
    """Row norms without overflow (a diverged run's last samples may be near the float limit)."""
    y = np.asarray(y, dtype=float)
    if y.ndim == 1:
        return np.abs(y)
    return np.asarray(np.hypot(y[:, 0], y[:, 1]) if y.shape[1] == 2 else np.abs(y).max(axis=1))


def rolling_rms(t: NDArray[np.float64], y: NDArray[np.float64], window_s: float) -> NDArray[np.float64]:
    """RMS of ``y`` (shape (N,), NaN where undefined) over a centred window of ``window_s`` [s]
    of uniformly sampled ``t``; NaN where the window holds no finite sample."""
    y = np.asarray(y, dtype=float)
    if t.size < 2:
        return y.copy()
    n = min(max(1, int(round(window_s / float(np.median(np.diff(t)))))), y.size)
    ok = np.isfinite(y)
    sq = np.where(ok, y, 0.0) ** 2
    kernel = np.ones(n)
    total = np.convolve(sq, kernel, mode="same")
    count = np.convolve(ok.astype(float), kernel, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, np.sqrt(total / np.maximum(count, 1.0)), np.nan)


#: Points per drawn line: min and max of each of this many buckets (no spike is lost).
_BUCKETS = 1200


def decimate(t: NDArray[np.float64], y: NDArray[np.float64], buckets: int = _BUCKETS
             ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(t, y)`` cut to the first and the extreme samples of ``buckets`` equal spans, in time
    order: what a line at figure resolution shows, without losing a peak."""
    n = t.size
    if n <= 2 * buckets:
        return t, y
    b = -(-n // buckets)  # samples per bucket
    pad = np.full(b * buckets - n, np.nan) if b * buckets > n else np.zeros(0)
    grid = np.concatenate([np.asarray(y, dtype=float), pad])[: b * buckets].reshape(-1, b)
    ok = np.isfinite(grid)
    lo = np.where(ok, grid, np.inf).argmin(axis=1)
    hi = np.where(ok, grid, -np.inf).argmax(axis=1)
    start = np.arange(grid.shape[0]) * b
    keep = np.unique(np.concatenate([[0, n - 1], start + lo, start + hi]))
    keep = keep[keep < n]
    return t[keep], y[keep]


def _plain(v: float, _pos: object = None) -> str:
    """A log axis's tick label without mathtext (0.001, 1000, 10⁶)."""
    if v == 0 or not math.isfinite(v):
        return "0" if v == 0 else ""
    e = math.log10(abs(v))
    if abs(e - round(e)) < 1e-9 and abs(e) >= 4:
        sup = str(int(round(e))).translate(str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻"))
        return ("−" if v < 0 else "") + f"10{sup}"
    return f"{v:g}"


class _Style:
    """Colour, width and label of each run; what the page's one legend shows (:meth:`entries`)."""

    def __init__(self, names: Mapping[str, str], stopped: Mapping[Key, float]) -> None:
        self.names, self.stopped = names, stopped
        self.first: dict[str, str] = {}
        self.handles: dict[str, Line2D] = {}

    def of(self, key: Key) -> tuple[str, float, float, str]:
        column, run = key
        col = Column.parse(column)
        est = col.estimator or ""
        first = est in ("", self.first.setdefault(col.mode, est))
        label = f"{self.names.get(column, column)} {run}"
        if key in self.stopped:
            label += f" (stopped {self.stopped[key]:.2f} s)"
        return MODE_COLOURS.get(col.mode, "k"), 1.1 if first else 0.7, 1.0 if first else 0.55, label

    def entries(self) -> list[tuple[str, str, str, float, float]]:
        """(label, colour as #rrggbb, line style, opacity, width) of every run drawn, in order."""
        out = []
        for label, h in self.handles.items():
            out.append((label, to_hex(h.get_color()), "--" if h.get_linestyle() == "--" else "-",
                        float(h.get_alpha() or 1.0), float(h.get_linewidth())))
        return out


class _Panel:
    """Lines on one Axes whose y range follows the finished runs; a stopped run that leaves it is
    marked where it leaves (▲), and the panel says it is clipped."""

    def __init__(self, ax: Axes, style: _Style, unit: str, signed: bool = False,
                 zoom: Axes | None = None) -> None:
        self.ax, self.style, self.unit, self.signed, self.zoom = ax, style, unit, signed, zoom
        self.ok_max = 0.0
        self.ok_lo, self.ok_hi = math.inf, -math.inf  # the finished runs' range (signed panels)
        self.lines: list[tuple[Key, NDArray[np.float64], NDArray[np.float64]]] = []

    def line(self, key: Key, t: NDArray[np.float64], y: NDArray[np.float64],
             run_style: str | None = None) -> None:
        colour, lw, alpha, label = self.style.of(key)
        ls = run_style or _STYLE[key[1]]
        (h,) = self.ax.plot(*decimate(t, y), ls, color=colour, lw=lw, alpha=alpha, zorder=_z(key[0]))
        self.style.handles.setdefault(label, h)
        self.lines.append((key, t, y))
        finite = y[np.isfinite(y)]
        if key in self.style.stopped:
            if t.size and np.isfinite(y[-1]):
                self.ax.plot(t[-1:], y[-1:], "x", color=colour, ms=7, zorder=4)
        elif finite.size:
            self.ok_max = max(self.ok_max, float(np.abs(finite).max()))
            self.ok_lo = min(self.ok_lo, float(finite.min()))
            self.ok_hi = max(self.ok_hi, float(finite.max()))
        if self.zoom is not None:
            sel = t <= ZOOM_S + 1e-9
            z = np.abs(y[sel]) if not self.signed else y[sel]
            self.zoom.plot(*decimate(t[sel], z), ls, color=colour, lw=lw, alpha=alpha, zorder=_z(key[0]))
            if key in self.style.stopped and t.size and t[-1] <= ZOOM_S:
                self.zoom.plot(t[-1:], z[-1:], "x", color=colour, ms=6)

    def finish(self, ylabel: str) -> None:
        ax = self.ax
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        if self.zoom is not None:
            self._finish_zoom()
        if not self.ok_max > 0 or not any(k in self.style.stopped for k, _, _ in self.lines):
            return
        if self.signed:  # the finished runs' range, a tenth of it added at each end
            pad = 0.1 * max(self.ok_hi - self.ok_lo, 0.05 * self.ok_max)
            lo, hi = self.ok_lo - pad, self.ok_hi + pad
        else:
            hi = 1.25 * self.ok_max
            lo = -0.04 * hi
        ax.set_ylim(lo, hi)
        clipped = False
        for key, t, y in self.lines:
            if key not in self.style.stopped:
                continue
            for out, edge, marker in ((np.nonzero(y > hi)[0], hi, "^"), (np.nonzero(y < lo)[0], lo, "v")):
                if out.size:
                    clipped = True
                    colour = self.style.of(key)[0]
                    ax.plot([t[out[0]]], [edge], marker, color=colour, ms=8, clip_on=False, zorder=5)
        if clipped:
            where = ", whole in the 0–0.5 s panel" if self.zoom is not None else ""
            span = f"{lo:.3g} to {hi:.3g}" if self.signed else f"{hi:.3g}"
            marks = "▲▼" if self.signed else "▲"
            ax.set_title(f"clipped at {span} {self.unit} ({marks} where a stopped run leaves{where})",
                         loc="right", fontsize=7.5, color="0.3", pad=3)

    def _finish_zoom(self) -> None:
        z = self.zoom
        assert z is not None
        z.set_xlim(0.0, ZOOM_S)
        if self.signed:  # the finished runs in the linear part, what ran away in the logarithmic
            finite = [np.abs(y[np.isfinite(y)]) for _, _, y in self.lines]
            small = max((float(np.percentile(f, 90)) for f in finite if f.size), default=1.0)
            z.set_yscale("symlog", linthresh=max(self.ok_max or small, 1e-9), linscale=2.0)
            z.yaxis.set_major_formatter(FuncFormatter(_plain))
        else:
            z.set_yscale("log")
            z.yaxis.set_major_formatter(FuncFormatter(_plain))
            z.yaxis.set_minor_formatter(NullFormatter())
            lo = [float(np.nanmin(np.where(y > 0, y, np.nan))) for _, t, y in self.lines
                  if np.any((y > 0) & (t <= ZOOM_S))]
            if lo:
                peak = max(float(np.nanmax(np.abs(y[np.isfinite(y)]))) for _, _, y in self.lines
                           if np.isfinite(y).any())
                z.set_ylim(bottom=max(min(lo), 1e-6 * peak))
        z.grid(True, alpha=0.3, which="both")
        z.set_title(f"first {ZOOM_S:g} s, {'symlog' if self.signed else 'log'} scale", fontsize=8)


#: Fixed margins [in]: left (y-labels), right, top (the title), bottom (the t axis).
_LEFT, _RIGHT, _TOP, _BOTTOM = 0.9, 0.15, 0.45, 0.5


def _figure(n: int, title: str, zoom: bool, height: float = 2.0, cols: int = 1
            ) -> tuple[Figure, list[Axes], list[Axes | None]]:
    """A figure of ``n`` rows (× ``cols``) sharing the time axis, with a 0–0.5 s panel per row
    (``zoom``). The layout is fixed (no constrained layout: it costs as much as the drawing)."""
    bottom = _BOTTOM + 0.1
    total = height * n + _TOP + bottom
    fig = Figure(figsize=(WIDTH_IN, total), dpi=DPI)
    ncols = cols + (1 if zoom else 0)
    ratios = [3.0] * cols + ([1.15] if zoom else [])
    grid = fig.add_gridspec(n, ncols, width_ratios=ratios, left=_LEFT / WIDTH_IN, right=1 - _RIGHT / WIDTH_IN,
                            top=1 - _TOP / total, bottom=bottom / total, hspace=0.32,
                            wspace=0.28 if zoom else 0.3)
    main: list[Axes] = []
    zooms: list[Axes | None] = []
    for i in range(n):
        for j in range(cols):
            ax = fig.add_subplot(grid[i, j], sharex=main[0] if main else None)
            main.append(ax)
            if i == n - 1:
                ax.set_xlabel("t [s]")
            else:
                ax.tick_params(labelbottom=False)
        if zoom:
            z = fig.add_subplot(grid[i, cols])
            zooms.append(z)
            if i == n - 1:
                z.set_xlabel("t [s]")
        else:
            zooms.append(None)
    fig.suptitle(title, y=1 - 0.12 / total, va="top")
    return fig, main, zooms


def _done(fig: Figure) -> None:
    """Every symlog axis of ``fig`` with its tick labels thinned (:func:`thin_ticks`)."""
    for ax in fig.axes:
        if ax.get_yscale() == "symlog":
            thin_ticks(ax)


def thin_ticks(ax: Axes, gap: float = 1.4) -> None:
    """Keep only the y ticks of ``ax`` whose labels stand ``gap`` label heights apart (greedy from
    the bottom; 0 always kept where it is a tick): a symlog axis puts decades of its linear and its
    logarithmic part close together, and their labels overprinted one another."""
    lo, hi = ax.get_ylim()
    ticks = [float(t) for t in ax.yaxis.get_major_locator()() if lo <= t <= hi]
    if not ticks:
        return
    labels = ax.yaxis.get_ticklabels()
    size = float(labels[0].get_fontsize()) if labels else 10.0
    need = gap * size / 72.0 * ax.figure.dpi  # [px]
    px = {t: float(ax.transData.transform((0.0, t))[1]) for t in ticks}
    kept: list[float] = []
    for t in sorted(ticks, key=lambda t: (t != 0.0, px[t])):  # 0 first, then bottom up
        if all(abs(px[t] - px[k]) >= need for k in kept):
            kept.append(t)
    ax.yaxis.set_major_locator(FixedLocator(sorted(kept)))
    ax.yaxis.set_minor_formatter(NullFormatter())


def _early(stopped: Mapping[Key, float], keys: Sequence[Key]) -> bool:
    return any(stopped.get(k, math.inf) <= ZOOM_S for k in keys)


def _norm_figure(runs: Runs, style: _Style, stem: str, value: str | Sequence[str],
                 panels: Sequence[tuple[str, str]], unit: str, scale: float, split_runs: bool,
                 only: str | None = None) -> Figure | None:
    """Norm of ``value`` (an (N, 2) array per run, or per arm ``P/…``), one panel per entry of
    ``panels`` (its array name or run, and its y-label)."""
    title = FIGURES[stem][0]
    keys = [k for k in runs if only is None or k[1] == only]
    fig, axes, zooms = _figure(len(panels), title, _early(style.stopped, keys))
    drawn = False
    for (which, ylabel), ax, z in zip(panels, axes, zooms):
        p = _Panel(ax, style, unit, zoom=z)
        for key in keys:
            name = value if isinstance(value, str) else which
            if split_runs and key[1] != which:
                continue
            s = runs[key]
            if name not in s:
                continue
            y = np.asarray(s[name], dtype=float)
            p.line(key, s["t"], _norm(y) * scale)
            drawn = True
        p.finish(ylabel)
    if not drawn:
        return None
    _done(fig)
    return fig


def _keys(runs: Runs, names: Sequence[str], only: str | None = None) -> list[Key]:
    """The runs (of run ``only``, if given) that hold any of the arrays ``names``."""
    return [k for k, s in runs.items() if (only is None or k[1] == only) and any(n in s for n in names)]


def _internal_force(runs: Runs, style: _Style) -> Figure | None:
    keys = _keys(runs, ["internal_force"])
    if not keys:
        return None
    fig, axes, zooms = _figure(2, FIGURES["internal_force"][0], _early(style.stopped, keys))
    for run, ax, z in zip(("sync", "nosync"), axes, zooms):
        p = _Panel(ax, style, "N", signed=True, zoom=z)
        for key in keys:
            if key[1] == run:
                p.line(key, runs[key]["t"], np.asarray(runs[key]["internal_force"], dtype=float))
        p.finish(f"internal force, {'with' if run == 'sync' else 'without'} sync [N]")
    _done(fig)
    return fig


def _velocity(runs: Runs, style: _Style, arms: Sequence[str]) -> Figure | None:
    keys = _keys(runs, [f"{P}/x_dot_error" for P in arms], "sync")
    if not keys:
        return None
    fig, axes, zooms = _figure(len(arms), FIGURES["velocity_estimate_error"][0], _early(style.stopped, keys))
    for P, ax, z in zip(arms, axes, zooms):
        p = _Panel(ax, style, "mm/s", zoom=z)
        for key in keys:
            s = runs[key]
            if f"{P}/x_dot_error" in s:
                p.line(key, s["t"], 1e3 * rolling_rms(s["t"], _norm(s[f"{P}/x_dot_error"]), VELOCITY_RMS_S))
        p.finish(f"‖ẋ̂ − ẋ‖, {P} [mm/s]")
    _done(fig)
    return fig


def _theta(runs: Runs, style: _Style, arms: Sequence[str]) -> Figure | None:
    keys = _keys(runs, [f"{P}/theta_hat" for P in arms], "sync")
    if not keys:
        return None
    n = max(np.asarray(runs[k][f"{P}/theta_hat"]).shape[1] for k in keys for P in arms
            if f"{P}/theta_hat" in runs[k])
    fig, axes, _ = _figure(n, FIGURES["theta_hat"][0], zoom=False, height=1.9, cols=len(arms))
    for j, P in enumerate(arms):
        for i in range(n):
            ax = axes[i * len(arms) + j]
            p = _Panel(ax, style, "kg m²", signed=True)
            true = None
            for key in keys:
                s = runs[key]
                th = s.get(f"{P}/theta_hat")
                if th is None or th.shape[1] <= i:
                    continue
                p.line(key, s["t"], np.asarray(th[:, i], dtype=float), "-")
                if true is None and f"{P}/theta_true" in s:
                    true = float(np.asarray(s[f"{P}/theta_true"])[i])
            unit = "kg m²" if i < 3 else "kg m"
            p.finish(f"Θ̂{_sub(i + 1)}, {P} [{unit}]")
            if true is not None:  # beside the axes: Θ̂ tracks, it need not come near Θ
                ax.text(0.01, 0.96, f"the arm alone: Θ{_sub(i + 1)} = {true:.3g} {unit}",
                        transform=ax.transAxes, ha="left", va="top", fontsize=7.5, color="0.3")
    _done(fig)
    return fig


def _sub(i: int) -> str:
    return str(i).translate(str.maketrans("0123456789", "₀₁₂₃₄₅₆₇₈₉"))


def _torque(runs: Runs, style: _Style, arms: Sequence[str]) -> Figure | None:
    keys = _keys(runs, [f"{P}/tau" for P in arms], "sync")
    if not keys:
        return None
    fig, axes, zooms = _figure(2 * len(arms), FIGURES["torque"][0], _early(style.stopped, keys), height=1.8)
    for i, P in enumerate(arms):
        for j in range(2):
            p = _Panel(axes[2 * i + j], style, "N m", signed=True, zoom=zooms[2 * i + j])
            for key in keys:
                if f"{P}/tau" in runs[key]:
                    p.line(key, runs[key]["t"], np.asarray(runs[key][f"{P}/tau"][:, j], dtype=float))
            p.finish(f"τ{_sub(j + 1)}, {P} [N m]")
    _done(fig)
    return fig


def _sync_figure(runs: Runs, style: _Style, transient_s: float | None) -> Figure | None:
    """‖ε₁₂‖ on a log scale, with and without synchronization: the start of the steady part
    dotted, each finished run's largest value before it (○) and after it (△)."""
    keys = _keys(runs, ["sync_error"])
    if not keys:
        return None
    fig, axes, _ = _figure(2, FIGURES["sync_error"][0], zoom=False, height=2.4)
    for run, ax in zip(("sync", "nosync"), axes):
        low, high = math.inf, 0.0
        for key in [k for k in keys if k[1] == run]:
            s = runs[key]
            t, y = s["t"], 1e3 * _norm(np.asarray(s["sync_error"], dtype=float))
            colour, lw, alpha, label = style.of(key)
            (h,) = ax.plot(*decimate(t, y), _STYLE[run], color=colour, lw=lw, alpha=alpha, zorder=_z(key[0]))
            style.handles.setdefault(label, h)
            ok = np.isfinite(y) & (y > 0)
            later = ok & (t >= 0.02 * float(t[-1])) if t.size else ok  # not the zero it starts from
            if later.any():
                low = min(low, float(y[later].min()))
            if ok.any():
                high = max(high, float(y[ok].max()))
            if key in style.stopped:
                if t.size and np.isfinite(y[-1]):
                    ax.plot(t[-1:], y[-1:], "x", color=colour, ms=7, zorder=4)
                continue
            for sel, marker in _windows(t, transient_s):
                if sel.any() and np.isfinite(y[sel]).any():
                    i = int(np.nanargmax(np.where(sel, y, np.nan)))
                    ax.plot([t[i]], [y[i]], marker, color=colour, ms=6, mfc="none", mew=1.3, zorder=5)
        ax.set_yscale("log")
        ax.yaxis.set_major_formatter(FuncFormatter(_plain))
        ax.yaxis.set_minor_formatter(NullFormatter())
        if high > 0:
            ax.set_ylim(max(0.5 * low, 1e-6 * high) if math.isfinite(low) else 1e-6 * high, 2.0 * high)
        if transient_s is not None:
            ax.axvline(transient_s, color="0.35", ls=":", lw=1.0, zorder=1)
            ax.text(transient_s, 1.0, f" steady part from {transient_s:g} s",
                    transform=ax.get_xaxis_transform(), ha="left", va="bottom", fontsize=7.5, color="0.3")
        ax.grid(True, alpha=0.3, which="both")
        ax.set_ylabel(f"‖ε₁₂‖, {'with' if run == 'sync' else 'without'} sync [mm]")
    _done(fig)
    return fig


def _windows(t: NDArray[np.float64], transient_s: float | None) -> list[tuple[NDArray[np.bool_], str]]:
    if transient_s is None:
        return [(np.ones(t.shape, dtype=bool), "^")]
    return [(t < transient_s - 1e-9, "o"), (t >= transient_s - 1e-9, "^")]


def _integral_figure(runs: Runs, style: _Style, arms: Sequence[str]) -> Figure | None:
    """Each axis of the first arm's β∫ε, signed (the other arm's ε is its negative): both how large
    it grows and which way it pushes."""
    P = arms[0]
    keys = _keys(runs, [f"{P}/beta_eps_int"], "sync")
    if not keys:
        return None
    fig, axes, _ = _figure(2, FIGURES["sync_integral"][0], zoom=False)
    for j, ax in enumerate(axes):
        p = _Panel(ax, style, "mm", signed=True)
        for key in keys:
            y = np.asarray(runs[key][f"{P}/beta_eps_int"], dtype=float)
            p.line(key, runs[key]["t"], 1e3 * y[:, j])
        ax.axhline(0.0, color="0.5", lw=0.6, zorder=1)
        p.finish(f"β∫ε, {P}, {'xy'[j]} [mm]")
    _done(fig)
    return fig


def legend_entries(keys: Sequence[Key], names: Mapping[str, str] | None = None,
                   stopped: Mapping[Key, float] | None = None) -> list[tuple[str, str, str, float, float]]:
    """The page's one legend for every figure of the runs ``keys``: (label, colour #rrggbb, line
    style ``-`` or ``--``, opacity, width) per run, as the figures draw them."""
    style = _Style(dict(names or {}), dict(stopped or {}))
    out = []
    for key in keys:
        colour, lw, alpha, label = style.of(key)
        out.append((label, to_hex(colour), _STYLE.get(key[1], "-"), alpha, lw))
    return out


def compare_figures(runs: Runs, arms: Sequence[str], stopped: Mapping[Key, float] | None = None,
                    names: Mapping[str, str] | None = None, transient_s: float | None = None
                    ) -> dict[str, Figure]:
    """The overlaid figures, by file stem (:data:`FIGURES`; a figure no run has data for is left out).

    Args:
        runs: by (column, run): arrays of the run (``t``, ``sync_error``, ``P/error``, ``P/tau``,
            ``P/theta_hat``, ``object``, ``object_d``, ``internal_force``), ``P/x_dot_error``
            (ẋ̂ − ẋ, (N, 2) [m/s]), ``P/x_est_error`` (x̂ − x, (N, 2) [m]), ``P/theta_true`` and
            ``P/beta_eps_int`` (β ∫ε, (N, 2) [m]).
        arms: the arm names.
        stopped: when each run that did not finish stopped [s]: drawn up to there (marked ×).
        names: each column's name in the legend (default: the column).
        transient_s: the start of the steady part [s], marked on the synchronization error.
    """
    stopped = dict(stopped or {})
    names = dict(names or {})
    figs: dict[str, Figure | None] = {}
    with np.errstate(over="ignore", invalid="ignore"):
        figs["sync_error"] = _sync_figure(runs, _Style(names, stopped), transient_s)
        pot = {k: dict(s) | {"pot_error": np.asarray(s["object"]) - np.asarray(s["object_d"])}
               for k, s in runs.items() if "object" in s and "object_d" in s}
        figs["pot_error"] = _norm_figure(pot, _Style(names, stopped), "pot_error", "pot_error",
                                         [("", "‖p − p_d‖ [mm]")], "mm", 1e3, split_runs=False)
        figs["internal_force"] = _internal_force(runs, _Style(names, stopped))
        figs["sync_integral"] = _integral_figure(runs, _Style(names, stopped), arms)
        figs["tracking_error"] = _norm_figure(runs, _Style(names, stopped), "tracking_error",
                                              [f"{P}/error" for P in arms],
                                              [(f"{P}/error", f"‖x̃‖, {P} [mm]") for P in arms], "mm", 1e3,
                                              split_runs=False)
        cams = {k: s for k, s in runs.items() if any(f"{P}/x_est_error" in s for P in arms)}
        figs["estimate_error"] = _norm_figure(cams, _Style(names, stopped), "estimate_error",
                                              [f"{P}/x_est_error" for P in arms],
                                              [(f"{P}/x_est_error", f"‖x̂ − x‖, {P} [mm]") for P in arms],
                                              "mm", 1e3, split_runs=False) if cams else None
        figs["velocity_estimate_error"] = _velocity(runs, _Style(names, stopped), arms)
        figs["theta_hat"] = _theta(runs, _Style(names, stopped), arms)
        figs["torque"] = _torque(runs, _Style(names, stopped), arms)
    return {k: f for k, f in figs.items() if f is not None}


#: Colours of a saved figure's palette: lines, their anti-aliased edges and the text fit in it
#: (quantized without dithering, a figure is a third of its 24-bit size, which keeps the page
#: with its video under 1.5 MB).
PALETTE_COLOURS = 128


def save_figure_png(fig: Figure, path: Path) -> bytes:
    """Save ``fig`` as PNG at ``path`` (atomically, :data:`DPI`, a :data:`PALETTE_COLOURS`-colour
    palette); returns the PNG bytes."""
    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, dpi=DPI, format="png", pil_kwargs={"compress_level": 1})
    image = Image.open(io.BytesIO(buf.getvalue())).convert("RGB")
    small = image.quantize(colors=PALETTE_COLOURS, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
    out = io.BytesIO()
    small.save(out, format="PNG", optimize=True)
    data = out.getvalue()
    write_bytes(path, data)
    return data
