"""Figures of a run. Every function draws on Axes it is given or returns a Figure; none shows.

Figures are built on :class:`matplotlib.figure.Figure` directly (no pyplot state, no GUI
backend), so they work headless and in worker processes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import NDArray

from visionsync.atomic import atomic_write

__all__ = ["signal_axes", "plot_pair", "plot_theta", "save_figure", "run_figures"]

_AXIS = ("x", "y")


def signal_axes(n: int, title: str, width: float = 7.0, height: float = 2.4) -> tuple[Figure, list[Axes]]:
    """A Figure with ``n`` stacked Axes sharing the time axis."""
    fig = Figure(figsize=(width, height * n), layout="constrained")
    axes = list(fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0])
    fig.suptitle(title)
    axes[-1].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    return fig, axes


def plot_pair(
    ax: Axes,
    t: NDArray[np.float64],
    actual: NDArray[np.float64] | None,
    desired: NDArray[np.float64] | None,
    ylabel: str,
    label: str = "",
) -> Axes:
    """Actual (solid) and desired (dashed) of one signal."""
    if desired is not None:
        ax.plot(t, desired, "--", color="k", lw=1.2, label=f"desired {label}".strip())
    if actual is not None:
        ax.plot(t, actual, lw=1.2, label=f"actual {label}".strip())
    ax.set_ylabel(ylabel)
    ax.legend(loc="best", fontsize=8)
    return ax


def save_figure(fig: Figure, path: Path) -> Path:
    """Save a Figure as PNG atomically."""

    def write(p: Path) -> None:
        fig.savefig(p, dpi=110, format="png")

    atomic_write(Path(path), write)
    return Path(path)


def plot_theta(
    ax: Axes,
    t: NDArray[np.float64],
    theta_hat: NDArray[np.float64],
    theta_true: Sequence[float] | None,
    ylabel: str = "estimate",
) -> Axes:
    """Θ̂(t) on its own scale, the true Θ in the legend (the law tracks; it need not identify)."""
    for k in range(theta_hat.shape[1]):
        true = f" (true Θ{k + 1} = {theta_true[k]:.3g})" if theta_true is not None else ""
        ax.plot(t, theta_hat[:, k], label=f"Θ̂{k + 1}{true}")
    ax.set_ylabel(ylabel)
    ax.legend(loc="best", fontsize=8)
    return ax


def run_figures(
    arrays: dict[str, NDArray[np.float64]],
    arm_names: list[str],
    spaces: Mapping[str, str],
    info: dict,
    title: str,
) -> dict[str, Figure]:
    """The standard figures of a run, by file stem."""
    t = arrays["t"]
    figs: dict[str, Figure] = {}
    for P in arm_names:
        joint = spaces[P] == "joint"
        scale = 180.0 / math.pi if joint else 1.0
        unit = "deg" if joint else "m"
        sym = "q" if joint else "x"
        fig, axes = signal_axes(2, f"{title}: {P} tracking")
        ref = arrays[f"{P}/ref"] * scale
        act = ref + arrays[f"{P}/error"] * scale
        for j, ax in enumerate(axes):
            plot_pair(ax, t, act[:, j], ref[:, j], f"{sym}{j + 1} [{unit}]")
        figs[f"{P}_tracking"] = fig
        fig, axes = signal_axes(2, f"{title}: {P} tracking error")
        for j, ax in enumerate(axes):
            ax.plot(t, arrays[f"{P}/error"][:, j] * scale)
            ax.set_ylabel(f"{sym}̃{j + 1} [{unit}]")
        figs[f"{P}_error"] = fig
        fig, axes = signal_axes(1, f"{title}: {P} torques", height=3.0)
        for j in range(2):
            axes[0].plot(t, arrays[f"{P}/tau"][:, j], label=f"τ{j + 1}")
        axes[0].set_ylabel("τ [N m]")
        axes[0].legend(fontsize=8)
        figs[f"{P}_torque"] = fig
        fig, (ax,) = signal_axes(1, f"{title}: {P} parameter estimates", height=3.2)
        plot_theta(ax, t, arrays[f"{P}/theta_hat"], info.get("arms", {}).get(P, {}).get("theta_true"))
        figs[f"{P}_theta_hat"] = fig
    if "sync_error" in arrays:
        fig, axes = signal_axes(2, f"{title}: synchronization error ε = x̃₁ − x̃₂")
        for j, ax in enumerate(axes):
            ax.plot(t, arrays["sync_error"][:, j] * 1e3)
            ax.set_ylabel(f"ε {_AXIS[j]} [mm]")
        figs["sync_error"] = fig
    if "object" in arrays:
        fig, axes = signal_axes(2, f"{title}: object position error")
        oe = arrays["object"] - arrays["object_d"]
        for j, ax in enumerate(axes):
            ax.plot(t, oe[:, j] * 1e3)
            ax.set_ylabel(f"{_AXIS[j]} error [mm]")
        figs["object_error"] = fig
    if "internal_force" in arrays:
        fig, axes = signal_axes(1, f"{title}: internal force along the pot (tension > 0)", height=3.0)
        axes[0].plot(t, arrays["internal_force"])
        axes[0].set_ylabel("F [N]")
        figs["internal_force"] = fig
    return figs
