"""Figures of a calibration: where in the image the corners fell, and the per-view errors."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402

from visionsync.calibration.charuco import BoardDetection  # noqa: E402
from visionsync.calibration.intrinsics import IntrinsicCalibration  # noqa: E402
from visionsync.plots.run import save_figure  # noqa: E402

__all__ = ["plot_coverage", "plot_view_errors", "coverage_figure"]


def plot_coverage(
    ax: Axes,
    detections: Sequence[BoardDetection],
    intrinsics: IntrinsicCalibration,
    image_size: tuple[int, int],
) -> Axes:
    """Scatter of every detected corner over the image, coloured by view; rejected views grey."""
    w, h = image_size
    used = set(int(i) for i in intrinsics.used)
    cmap = plt.get_cmap("viridis")
    n = max(len(detections), 1)
    for i, det in enumerate(detections):
        if det.count == 0:
            continue
        if i in used:
            ax.scatter(det.pixels[:, 0], det.pixels[:, 1], color=cmap(i / n), s=6)
        else:
            ax.scatter(det.pixels[:, 0], det.pixels[:, 1], color="0.6", s=6, marker="x")
    ax.add_patch(plt.Rectangle((-0.5, -0.5), w, h, fill=False, color="k", lw=1))
    ax.set_xlim(-0.5 - 0.02 * w, w - 0.5 + 0.02 * w)
    ax.set_ylim(h - 0.5 + 0.02 * h, -0.5 - 0.02 * h)
    ax.set_aspect("equal")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    total = sum(d.count for i, d in enumerate(detections) if i in used)
    ax.set_title(f"corner coverage: {total} corners in {len(used)} views (x: rejected)")
    return ax


def plot_view_errors(ax: Axes, intrinsics: IntrinsicCalibration) -> Axes:
    """Bar chart of each used view's RMS reprojection error [px]."""
    x = np.arange(intrinsics.used.size)
    ax.bar(x, intrinsics.per_view_rms_px, color="tab:blue")
    ax.set_xticks(x, [str(int(i)) for i in intrinsics.used])
    ax.axhline(intrinsics.rms_px, color="k", lw=1, ls="--", label=f"all: {intrinsics.rms_px:.3f} px")
    ax.set_xlabel("view")
    ax.set_ylabel("RMS reprojection error [px]")
    ax.tick_params(axis="x", labelsize=6)
    ax.legend()
    return ax


def coverage_figure(
    detections: Sequence[BoardDetection],
    intrinsics: IntrinsicCalibration,
    image_size: tuple[int, int],
    path: Path,
    title: str = "",
) -> Path:
    """Write the coverage and per-view error figure to ``path`` (PNG); returns the path."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5), gridspec_kw={"width_ratios": [1.3, 1]})
    plot_coverage(a, detections, intrinsics, image_size)
    plot_view_errors(b, intrinsics)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    try:
        return save_figure(fig, Path(path))  # atomically, like every output
    finally:
        plt.close(fig)
