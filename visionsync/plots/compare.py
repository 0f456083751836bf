"""Figures of ``visionsync compare``, and the estimate overlay of its video.

Every mode's run is overlaid on the same axes (one colour per mode; with synchronization solid,
without dashed). Figures are built on :class:`matplotlib.figure.Figure` (no pyplot state), and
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


def _lines(ax: Axes, runs: Runs, value: str, scale: float, only: str | None = None) -> None:
    """One line per run of ``value`` (an array name, its norm over axis 1 when 2-D)."""
    for (mode, run), s in runs.items():
        if only is not None and run != only or value not in s:
            continue
        y = np.asarray(s[value], dtype=float)
        if y.ndim == 2:
            y = np.linalg.norm(y, axis=1)
        ax.plot(s["t"], y * scale, _STYLE[run], color=MODE_COLOURS.get(mode, "k"), lw=1.0,
                label=f"{mode} {run}" if only is None else mode, zorder=_z(mode))
    if ax.lines:
        ax.legend(loc="best", fontsize=7, ncol=2)


def _sync_error(runs: Runs) -> Figure:
    fig, (a, b) = signal_axes(2, "Synchronization error ‖ε₁₂‖ under each feedback")
    _lines(a, runs, "sync_error", 1e3, only="sync")
    a.set_ylabel("with sync [mm]")
    _lines(b, runs, "sync_error", 1e3, only="nosync")
    b.set_ylabel("without sync [mm]")
    return fig


def _per_arm(runs: Runs, arms: Sequence[str], value: str, title: str, ylabel: str, scale: float,
             only: str | None = None) -> Figure:
    fig, axes = signal_axes(len(arms), title)
    for ax, P in zip(axes, arms):
        _lines(ax, runs, f"{P}/{value}", scale, only=only)
        ax.set_ylabel(f"{P}: {ylabel}")
    return fig


def _torque(runs: Runs, arms: Sequence[str]) -> Figure:
    fig, axes = signal_axes(2 * len(arms), "Joint torques, with synchronization", height=1.9)
    for i, P in enumerate(arms):
        for j in range(2):
            ax = axes[2 * i + j]
            for (mode, run), s in runs.items():
                if run == "sync" and f"{P}/tau" in s:
                    ax.plot(s["t"], s[f"{P}/tau"][:, j], color=MODE_COLOURS.get(mode, "k"), lw=0.8,
                            label=mode, zorder=_z(mode))
            ax.set_ylabel(f"{P} τ{j + 1} [N m]")
            if ax.lines and i == j == 0:
                ax.legend(loc="best", fontsize=7, ncol=3)
    return fig


def _pot_error(runs: Runs) -> Figure:
    fig, (ax,) = signal_axes(1, "Pot position error ‖p − p_d‖")
    for (mode, run), s in runs.items():
        if "object" in s:
            e = np.linalg.norm(s["object"] - s["object_d"], axis=1)
            ax.plot(s["t"], 1e3 * e, _STYLE[run], color=MODE_COLOURS.get(mode, "k"), lw=1.0,
                    label=f"{mode} {run}")
    ax.set_ylabel("[mm]")
    if ax.lines:
        ax.legend(loc="best", fontsize=7, ncol=2)
    return fig


def compare_figures(runs: Runs, arms: Sequence[str]) -> dict[str, Figure]:
    """The overlaid figures, by file stem.

    Args:
        runs: by (mode, run): arrays of the run (``t``, ``sync_error``, ``P/error``, ``P/tau``,
            ``object``, ``object_d``) and ``P/x_dot_error`` (ẋ̂ − ẋ, (N, 2) [m/s]).
        arms: the arm names.

    Returns:
        ``sync_error``, ``tracking_error``, ``torque``, ``velocity_estimate_error`` and, with a
        carried object, ``pot_error``.
    """
    figs = {
        "sync_error": _sync_error(runs),
        "tracking_error": _per_arm(runs, arms, "error", "Tracking error ‖x̃‖", "[mm]", 1e3),
        "torque": _torque(runs, arms),
        "velocity_estimate_error": _per_arm(
            runs, arms, "x_dot_error", "Velocity-estimate error ‖ẋ̂ − ẋ‖ (lag included), with sync",
            "[mm/s]", 1e3, only="sync"),
    }
    if any("object" in s for s in runs.values()):
        figs["pot_error"] = _pot_error(runs)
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
