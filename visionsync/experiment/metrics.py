"""Scalar metrics of a run: RMSE over the thesis's windows, synchronization, object, torques.

Names (``P`` is the arm name, omitted in single-arm runs; ``j`` the axis 1 or 2):

* ``rmse_q{j}[_P]_deg_{w}`` (joint space) or ``rmse_x{j}[_P]_m_{w}`` (task space), for the
  windows ``w`` = ``all``, ``after_1s``, ``after_2s``, ``after_6s`` (Tables 3.2, 3.3, 4.2);
* ``max_abs_sync_error_m``, ``max_abs_sync_error_x_m``, ``max_abs_sync_error_y_m``,
  ``rms_sync_error_m`` — true ε = x̃₁ − x̃₂ in the task frame (two-arm runs);
* ``max_abs_object_error_m`` (and ``_x_m``, ``_y_m``), ``rms_object_error_m`` — carried object;
* ``peak_torque[_P]_{j}_Nm``;
* ``max_abs_internal_force_N``, ``rms_internal_force_N`` — coupled pot scenes;
* ``theta_hat[_P]_{k}_final`` — final parameter estimates.

Joint-space errors are reported in degrees, task-space errors in metres.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

__all__ = ["WINDOWS", "compute_metrics", "rmse"]

#: RMSE windows of the thesis: (name, start time [s]).
WINDOWS: tuple[tuple[str, float], ...] = (
    ("all", 0.0),
    ("after_1s", 1.0),
    ("after_2s", 2.0),
    ("after_6s", 6.0),
)


def rmse(t: NDArray[np.float64], e: NDArray[np.float64], t0: float) -> NDArray[np.float64]:
    """Root mean square of ``e`` (shape (N, k)) over samples with t >= t0, shape (k,)."""
    sel = t >= t0 - 1e-9
    return np.sqrt(np.mean(e[sel] ** 2, axis=0))


def compute_metrics(
    arrays: dict[str, NDArray[np.float64]], arm_names: list[str], spaces: Mapping[str, str]
) -> dict[str, float]:
    """All metrics of a run from its recorded arrays (see :func:`visionsync.experiment.runner.simulate`)."""
    t = arrays["t"]
    out: dict[str, float] = {}
    if t.size == 0:
        return out
    duration = float(t[-1])
    single = len(arm_names) == 1
    for P in arm_names:
        tag = "" if single else f"_{P}"
        joint = spaces[P] == "joint"
        e = arrays[f"{P}/error"]
        scale = 180.0 / math.pi if joint else 1.0
        sym, unit = ("q", "deg") if joint else ("x", "m")
        for w, t0 in WINDOWS:
            if t0 > duration:
                continue
            r = rmse(t, e, t0) * scale
            for j in range(2):
                out[f"rmse_{sym}{j + 1}{tag}_{unit}_{w}"] = float(r[j])
        tau = arrays[f"{P}/tau"]
        for j in range(2):
            out[f"peak_torque{tag}_{j + 1}_Nm"] = float(np.abs(tau[:, j]).max())
        th = arrays[f"{P}/theta_hat"]
        for k in range(th.shape[1]):
            out[f"theta_hat{tag}_{k + 1}_final"] = float(th[-1, k])
    if "sync_error" in arrays:
        se = arrays["sync_error"]
        out["max_abs_sync_error_m"] = float(np.abs(se).max())
        out["max_abs_sync_error_x_m"] = float(np.abs(se[:, 0]).max())
        out["max_abs_sync_error_y_m"] = float(np.abs(se[:, 1]).max())
        out["rms_sync_error_m"] = float(np.sqrt(np.mean(np.sum(se**2, axis=1))))
    if "object" in arrays:
        oe = arrays["object"] - arrays["object_d"]
        out["max_abs_object_error_m"] = float(np.abs(oe).max())
        out["max_abs_object_error_x_m"] = float(np.abs(oe[:, 0]).max())
        out["max_abs_object_error_y_m"] = float(np.abs(oe[:, 1]).max())
        out["rms_object_error_m"] = float(np.sqrt(np.mean(np.sum(oe**2, axis=1))))
    if "internal_force" in arrays:
        f = arrays["internal_force"]
        out["max_abs_internal_force_N"] = float(np.abs(f).max())
        out["rms_internal_force_N"] = float(np.sqrt(np.mean(f**2)))
    return out
