"""The results figures of chapters 3–5, ours, numbered as in the thesis (Figs. 3.3–5.8)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from visionsync.experiment.runner import RunResult
from visionsync.plots.run import plot_pair, plot_theta, save_figure, signal_axes
from visionsync.trajectories import sample

__all__ = ["thesis_figures", "FIGURES"]

DEG = 180.0 / math.pi
_XY = ("x", "y")


def _theta(fig_no: str, title: str, res: dict[str, RunResult], arms: list[str]) -> Figure:
    fig, axes = signal_axes(len(arms), f"Fig. {fig_no} (ours): {title}", height=3.0)
    r = next(iter(res.values()))
    for ax, P in zip(axes, arms):
        plot_theta(
            ax, r.arrays["t"], r.arrays[f"{P}/theta_hat"], r.info["arms"][P]["theta_true"], f"{P}: estimate"
        )
    return fig


def _joint_tracking(fig_no: str, j: int, r: RunResult) -> Figure:
    fig, (ax,) = signal_axes(
        1, f"Fig. {fig_no} (ours): joint {j + 1}, actual and desired (joint space)", height=3.2
    )
    t = r.arrays["t"]
    plot_pair(ax, t, r.arrays["arm/q"][:, j] * DEG, r.arrays["arm/ref"][:, j] * DEG, f"q{j + 1} [deg]")
    return fig


def _desired(fig_no: str, r: RunResult, P: str, what: str) -> Figure:
    """Desired task-space path (``what = "task"``) or its joint angles by IK (``"joint"``)."""
    from visionsync.dynamics.arm import PlanarKinematics
    from visionsync.experiment.setup import build_experiment

    t = r.arrays["t"]
    exp = build_experiment(r.config)
    arm = next(a for a in exp.arms if a.config.name == P)
    p, v, _ = sample(arm.trajectory, t)
    label = "desired end-effector path" if what == "task" else "desired joint angles (inverse kinematics)"
    fig, axes = signal_axes(2, f"Fig. {fig_no} (ours): {P}, {label}")
    if what == "task":
        for j in range(2):
            axes[0].plot(t, p[:, j], label=f"{_XY[j]}_d")
            axes[1].plot(t, v[:, j], label=f"{_XY[j]}̇_d")
        axes[0].set_ylabel("position [m]")
        axes[1].set_ylabel("velocity [m/s]")
    else:
        kin = PlanarKinematics(arm.kinematics.l1, arm.kinematics.l2)
        q = np.array([kin.ik(pi, arm.sign_q2) for pi in p])
        q[:, 0] = np.unwrap(q[:, 0])
        qd = np.array([np.linalg.solve(kin.jacobian(qi), vi) for qi, vi in zip(q, v)])
        for j in range(2):
            axes[0].plot(t, q[:, j] * DEG, label=f"q{j + 1}_d")
            axes[1].plot(t, qd[:, j] * DEG, label=f"q̇{j + 1}_d")
        axes[0].set_ylabel("angle [deg]")
        axes[1].set_ylabel("rate [deg/s]")
    for ax in axes:
        ax.legend(fontsize=8)
    return fig


def _task_error(fig_no: str, j: int, r: RunResult) -> Figure:
    fig, (ax,) = signal_axes(
        1, f"Fig. {fig_no} (ours): end-effector error in {_XY[j]} (task space)", height=3.2
    )
    ax.plot(r.arrays["t"], r.arrays["arm/error"][:, j] * 1e3)
    ax.set_ylabel(f"x̃{j + 1} [mm]")
    return fig


def _torques(fig_no: str, title: str, r: RunResult, arms: list[str]) -> Figure:
    fig, axes = signal_axes(len(arms), f"Fig. {fig_no} (ours): {title}", height=3.0)
    for ax, P in zip(axes, arms):
        for j in range(2):
            ax.plot(r.arrays["t"], r.arrays[f"{P}/tau"][:, j], label=f"τ{j + 1}")
        ax.set_ylabel(f"{P}: τ [N m]")
        ax.legend(fontsize=8)
    return fig


def _ee_tracking(fig_no: str, r: RunResult, P: str) -> Figure:
    fig, axes = signal_axes(2, f"Fig. {fig_no} (ours): {P}, end effector actual and desired")
    t = r.arrays["t"]
    for j, ax in enumerate(axes):
        plot_pair(ax, t, r.arrays[f"{P}/x"][:, j], r.arrays[f"{P}/ref"][:, j], f"{_XY[j]} [m]")
    return fig


def _sync(fig_no: str, title: str, r: RunResult) -> Figure:
    fig, axes = signal_axes(2, f"Fig. {fig_no} (ours): {title}")
    for j, ax in enumerate(axes):
        ax.plot(r.arrays["t"], r.arrays["sync_error"][:, j] * 1e3)
        ax.set_ylabel(f"ε {_XY[j]} [mm]")
    return fig


def _pot_error(fig_no: str, j: int, res: dict[str, RunResult]) -> Figure:
    fig, (ax,) = signal_axes(1, f"Fig. {fig_no} (ours): pot position error in {_XY[j]}", height=3.2)
    for run, r in res.items():
        e = (r.arrays["object"] - r.arrays["object_d"])[:, j]
        ax.plot(r.arrays["t"], e * 1e3, label="synchronous" if run == "sync" else "task space (no sync)")
    ax.set_ylabel(f"{_XY[j]} error [mm]")
    ax.legend(fontsize=8)
    return fig


#: Figure number → (study id, builder of a Figure from that study's runs).
FIGURES: dict[str, tuple[str, Any]] = {
    "3.3": ("joint_space", lambda res: _joint_tracking("3.3", 0, res["main"])),
    "3.4": ("joint_space", lambda res: _joint_tracking("3.4", 1, res["main"])),
    "3.5": ("joint_space", lambda res: _theta("3.5", "parameter estimates (joint space)", res, ["arm"])),
    "3.6": ("task_space", lambda res: _desired("3.6", res["main"], "arm", "task")),
    "3.7": ("task_space", lambda res: _task_error("3.7", 0, res["main"])),
    "3.8": ("task_space", lambda res: _task_error("3.8", 1, res["main"])),
    "3.9": ("task_space", lambda res: _theta("3.9", "parameter estimates (task space)", res, ["arm"])),
    "3.10": (
        "task_space",
        lambda res: _torques("3.10", "applied torques (task space)", res["main"], ["arm"]),
    ),
    "4.3": ("dual_arm", lambda res: _desired("4.3", res["sync"], "left", "task")),
    "4.4": ("dual_arm", lambda res: _desired("4.4", res["sync"], "left", "joint")),
    "4.5": ("dual_arm", lambda res: _desired("4.5", res["sync"], "right", "task")),
    "4.6": ("dual_arm", lambda res: _desired("4.6", res["sync"], "right", "joint")),
    "4.7": ("dual_arm", lambda res: _ee_tracking("4.7", res["sync"], "left")),
    "4.8": ("dual_arm", lambda res: _ee_tracking("4.8", res["sync"], "right")),
    "4.9": (
        "dual_arm",
        lambda res: _theta(
            "4.9", "parameter estimates (synchronous)", {"sync": res["sync"]}, ["left", "right"]
        ),
    ),
    "4.10": (
        "dual_arm",
        lambda res: _torques("4.10", "applied torques (synchronous)", res["sync"], ["left", "right"]),
    ),
    "4.11": (
        "dual_arm",
        lambda res: _sync("4.11", "synchronization error, adaptive synchronous", res["sync"]),
    ),
    "4.12": (
        "dual_arm",
        lambda res: _sync("4.12", "synchronization error, adaptive task space", res["nosync"]),
    ),
    "5.5": (
        "pot_carry",
        lambda res: _sync("5.5", "pot: synchronization error, adaptive task space", res["nosync"]),
    ),
    "5.6": (
        "pot_carry",
        lambda res: _sync("5.6", "pot: synchronization error, adaptive synchronous", res["sync"]),
    ),
    "5.7": ("pot_carry", lambda res: _pot_error("5.7", 0, res)),
    "5.8": ("pot_carry", lambda res: _pot_error("5.8", 1, res)),
}


def thesis_figures(results: dict[tuple[str, str], RunResult], directory: Path) -> list[Path]:
    """Write every figure of :data:`FIGURES` as ``fig_3_3.png`` … into ``directory``."""
    by_study: dict[str, dict[str, RunResult]] = {}
    for (sid, run), r in results.items():
        by_study.setdefault(sid, {})[run] = r
    written = []
    for number, (sid, build) in FIGURES.items():
        fig = build(by_study[sid])
        written.append(save_figure(fig, Path(directory) / f"fig_{number.replace('.', '_')}.png"))
    return written
