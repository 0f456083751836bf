"""Figures of ``visionsync compare``, and the estimate overlay of its video.

Every mode's run is overlaid on the same axes (one colour per mode; with synchronization solid,
without dashed; a camera mode's second estimator, ``MODE:ESTIMATOR``, lighter and
thinner). Figures are built on :class:`matplotlib.figure.Figure` (no pyplot state), and
none is shown.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import NDArray

from visionsync.atomic import write_bytes
from visionsync.geometry.camera import CameraModel
from visionsync.plots.run import signal_axes

__all__ = ["MODE_COLOURS", "compare_figures", "save_figure_png", "ellipse_points", "draw_estimates",
           "ESTIMATE_BGR"]

#: Colour of each feedback mode in every figure (matplotlib's tab10).
MODE_COLOURS = {"ideal": "tab:gray", "encoder": "tab:blue", "vision": "tab:orange",
                "vision_only": "tab:green", "fused": "tab:purple"}
_STYLE = {"sync": "-", "nosync": "--"}
#: Colour of an estimate and its covariance ellipse in the video (BGR, cv2's order).
ESTIMATE_BGR = (255, 120, 0)

Series = Mapping[str, NDArray[np.float64]]
Runs = Mapping[tuple[str, str], Series]


def _z(mode: str) -> float:
    """The reference (``ideal``) is drawn over the others, so it stays visible under noise."""
    return 3.0 if mode == "ideal" else 2.0


def _norm(y: NDArray[np.float64]) -> NDArray[np.float64]:
    """Row norms without overflow (a diverged run's last samples may be near the float limit)."""
    return np.asarray(np.hypot(y[:, 0], y[:, 1]) if y.shape[1] == 2 else np.abs(y).max(axis=1))


class _Axes:
    """Lines on one Axes; the y range follows the runs that finished, so a run that diverged is
    drawn up to where it stopped (its end marked) without flattening the others."""

    def __init__(self, ax: Axes, stopped: frozenset[tuple[str, str]], signed: bool = False) -> None:
        self.ax, self.stopped, self.signed = ax, stopped, signed
        self.first_estimator: dict[str, str] = {}
        self.ok_max = 0.0
        self.any_stopped = False

    def line(self, key: tuple[str, str], t: NDArray[np.float64], y: NDArray[np.float64], label: str,
             style: str | None = None, lw: float = 1.0) -> None:
        column, run = key
        mode, _, est = column.partition(":")
        colour = MODE_COLOURS.get(mode, "k")
        stopped = key in self.stopped
        first = est in ("", self.first_estimator.setdefault(mode, est))
        self.ax.plot(t, y, style or _STYLE[run], color=colour, lw=lw if first else 0.6 * lw,
                     alpha=1.0 if first else 0.5, zorder=_z(mode),
                     label=f"{label} (stopped)" if stopped else label)
        finite = y[np.isfinite(y)]
        if stopped:
            self.any_stopped = True
            if t.size:
                self.ax.plot(t[-1:], np.clip(y[-1:], -self._top(), self._top()), "x", color=colour, ms=7)
        elif finite.size:
            self.ok_max = max(self.ok_max, float(np.abs(finite).max()))

    def _top(self) -> float:
        return 1.25 * self.ok_max if self.ok_max > 0 else 1.0

    def finish(self, ylabel: str, ncol: int = 2) -> None:
        if self.any_stopped and self.ok_max > 0:
            top = self._top()
            self.ax.set_ylim(-top if self.signed else -0.05 * top, top)
        self.ax.set_ylabel(ylabel)
        if self.ax.lines:
            self.ax.legend(loc="best", fontsize=7, ncol=ncol)


def _norm_lines(axes: _Axes, runs: Runs, value: str, scale: float, only: str | None = None) -> None:
    """One line per run of ‖``value``‖ (an (N, 2) array of the run)."""
    for (mode, run), s in runs.items():
        if (only is not None and run != only) or value not in s:
            continue
        axes.line((mode, run), s["t"], _norm(np.asarray(s[value], dtype=float)) * scale,
                  f"{mode} {run}" if only is None else mode)


def _sync_error(runs: Runs, stopped: frozenset[tuple[str, str]]) -> Figure:
    fig, (a, b) = signal_axes(2, "Synchronization error ‖ε₁₂‖ under each feedback")
    for ax, run, label in ((a, "sync", "with sync [mm]"), (b, "nosync", "without sync [mm]")):
        ax_ = _Axes(ax, stopped)
        _norm_lines(ax_, runs, "sync_error", 1e3, only=run)
        ax_.finish(label)
    return fig


def _per_arm(runs: Runs, stopped: frozenset[tuple[str, str]], arms: Sequence[str], value: str, title: str,
             ylabel: str, scale: float, only: str | None = None) -> Figure:
    fig, axes = signal_axes(len(arms), title)
    for ax, P in zip(axes, arms):
        ax_ = _Axes(ax, stopped)
        _norm_lines(ax_, runs, f"{P}/{value}", scale, only=only)
        ax_.finish(f"{P}: {ylabel}")
    return fig


def _torque(runs: Runs, stopped: frozenset[tuple[str, str]], arms: Sequence[str]) -> Figure:
    fig, axes = signal_axes(2 * len(arms), "Joint torques, with synchronization", height=1.9)
    for i, P in enumerate(arms):
        for j in range(2):
            ax_ = _Axes(axes[2 * i + j], stopped, signed=True)
            for (mode, run), s in runs.items():
                if run == "sync" and f"{P}/tau" in s:
                    ax_.line((mode, run), s["t"], np.asarray(s[f"{P}/tau"][:, j], dtype=float), mode,
                             style="-", lw=0.8)
            ax_.finish(f"{P} τ{j + 1} [N m]", ncol=3)
            if i or j:
                legend = ax_.ax.get_legend()
                if legend is not None:
                    legend.remove()
    return fig


def _pot_error(runs: Runs, stopped: frozenset[tuple[str, str]]) -> Figure:
    fig, (ax,) = signal_axes(1, "Pot position error ‖p − p_d‖")
    ax_ = _Axes(ax, stopped)
    for (mode, run), s in runs.items():
        if "object" in s:
            e = np.asarray(s["object"], dtype=float) - np.asarray(s["object_d"], dtype=float)
            ax_.line((mode, run), s["t"], 1e3 * _norm(e), f"{mode} {run}")
    ax_.finish("[mm]")
    return fig


def compare_figures(runs: Runs, arms: Sequence[str],
                    stopped: frozenset[tuple[str, str]] = frozenset()) -> dict[str, Figure]:
    """The overlaid figures, by file stem.

    Args:
        runs: by (mode, run): arrays of the run (``t``, ``sync_error``, ``P/error``, ``P/tau``,
            ``object``, ``object_d``) and ``P/x_dot_error`` (ẋ̂ − ẋ, (N, 2) [m/s]).
        arms: the arm names.
        stopped: the runs that did not finish: drawn up to their stop (marked ×, "(stopped)" in
            the legend), the y range set by the others.

    Returns:
        ``sync_error``, ``tracking_error``, ``torque``, ``velocity_estimate_error`` and, with a
        carried object, ``pot_error``.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        figs = {
            "sync_error": _sync_error(runs, stopped),
            "tracking_error": _per_arm(runs, stopped, arms, "error", "Tracking error ‖x̃‖", "[mm]", 1e3),
            "torque": _torque(runs, stopped, arms),
            "velocity_estimate_error": _per_arm(
                runs, stopped, arms, "x_dot_error",
                "Velocity-estimate error ‖ẋ̂ − ẋ‖ (lag included), with sync", "[mm/s]", 1e3, only="sync"),
        }
        if any("object" in s for s in runs.values()):
            figs["pot_error"] = _pot_error(runs, stopped)
    return figs


def save_figure_png(fig: Figure, path: Path) -> bytes:
    """Save ``fig`` as PNG at ``path`` (atomically); returns the PNG bytes."""
    buf = io.BytesIO()
    fig.savefig(buf, dpi=110, format="png")
    data = buf.getvalue()
    write_bytes(path, data)
    return data


# ------------------------------------------------------------------ the video's overlay
def ellipse_points(p: NDArray[np.float64], cov: NDArray[np.float64], n_sigma: float = 3.0,
                   n: int = 72) -> NDArray[np.float64]:
    """Points of the ``n_sigma`` ellipse of a position estimate, shape (n, 3), world [m].

    ``cov`` is the (3, 3) world covariance [m²] of ``p`` (rank 2 for a planar estimate: the
    ellipse lies in the plane of its two largest principal axes).
    """
    w, v = np.linalg.eigh(np.asarray(cov, dtype=float))
    w = np.clip(w, 0.0, None)
    a, b = v[:, 2] * math.sqrt(w[2]), v[:, 1] * math.sqrt(w[1])
    th = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    return np.asarray(p, dtype=float) + n_sigma * (np.outer(np.cos(th), a) + np.outer(np.sin(th), b))


def draw_estimates(img: NDArray[np.uint8], cam: CameraModel,
                   estimates: Mapping[str, tuple[NDArray[np.float64], NDArray[np.float64] | None]],
                   n_sigma: float = 3.0, magnify: float = 1.0, lines: Sequence[str] = ()
                   ) -> NDArray[np.uint8]:
    """``img`` (RGB) with each estimate drawn: a dot at the position and, with a covariance, its
    ``n_sigma`` ellipse magnified ``magnify`` times (:data:`ESTIMATE_BGR`), and ``lines`` of text.

    Args:
        img: the camera frame, RGB, shape (H, W, 3) (a copy is drawn on).
        cam: the model the frame is seen through (its pixels).
        estimates: point name → (position, shape (3,), world [m]; covariance, shape (3, 3),
            world [m²], or None).
        n_sigma: ellipse size in standard deviations.
        magnify: scale of the ellipse about the position (a 0.1 mm σ is a fraction of a pixel).
        lines: text written at the bottom left.
    """
    out = np.ascontiguousarray(img[:, :, ::-1])  # BGR for cv2 drawing
    for name, (p, cov) in estimates.items():
        p = np.asarray(p, dtype=float)
        if not np.all(np.isfinite(p)):
            continue
        uv = cam.project(p[None])[0]
        if not np.all(np.isfinite(uv)):
            continue
        if cov is not None and np.all(np.isfinite(cov)):
            pts = ellipse_points(p, np.asarray(cov) * magnify**2, n_sigma)
            px = cam.project(pts)
            if np.all(np.isfinite(px)):
                cv2.polylines(out, [np.round(px * 4).astype(np.int32)], True, ESTIMATE_BGR, 1,
                              cv2.LINE_AA, shift=2)
        cv2.circle(out, (int(round(uv[0] * 4)), int(round(uv[1] * 4))), 8, ESTIMATE_BGR, -1,
                   cv2.LINE_AA, shift=2)
        cv2.putText(out, name, (int(uv[0]) + 8, int(uv[1]) + 16), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                    ESTIMATE_BGR, 1, cv2.LINE_AA)
    h = out.shape[0]
    for i, text in enumerate(reversed(list(lines))):
        cv2.putText(out, text, (8, h - 10 - 18 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (20, 20, 20), 1,
                    cv2.LINE_AA)
    return out[:, :, ::-1].copy()
