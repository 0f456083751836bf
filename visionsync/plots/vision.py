"""Figures of ``vision-check``: marker position error against position in the table and image."""

from __future__ import annotations

from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

__all__ = ["error_vs_position"]


def error_vs_position(arrays: dict[str, NDArray[Any]], report: dict[str, Any]) -> Figure:
    """Per camera: error [mm] at each true point (table x, y) and against image radius.

    ``arrays["rows"]`` holds (camera index, marker id, x [m], y [m], error [m], u, v) rows.
    """
    rows = arrays["rows"]
    names = list(arrays["cameras"])
    fig, axes = plt.subplots(len(names), 2, figsize=(11, 3.6 * len(names)), squeeze=False)
    vmax = float(np.percentile(rows[:, 4] * 1e3, 99)) if len(rows) else 1.0
    for i, c in enumerate(names):
        r = rows[rows[:, 0] == i]
        ax = axes[i, 0]
        sc = ax.scatter(r[:, 2], r[:, 3], c=r[:, 4] * 1e3, s=10, cmap="viridis", vmin=0,
                        vmax=vmax)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(f"{c}: plane-intersection error at the true point")
        fig.colorbar(sc, ax=ax, label="error [mm]")
        ax = axes[i, 1]
        w, h = report.get("camera_setup", {}).get(c, {}).get("resolution", report["resolution"])
        radius = np.hypot(r[:, 5] - (w - 1) / 2, r[:, 6] - (h - 1) / 2)
        ax.scatter(radius, r[:, 4] * 1e3, s=8)
        ax.set_xlabel("distance of the marker centre from the image centre [px]")
        ax.set_ylabel("error [mm]")
        ax.set_title(f"{c}: error vs image position")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig
