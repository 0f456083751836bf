"""Rows of a comparison built by hand, for the tests of what the comparison concludes.

:data:`MEASURED` has the shape of the default comparison as measured before the windows and the
seeds (docs/camera_loop.md): the steady RMS sync error of the finished synchronized runs, their
transient peaks, the peak internal force, and who stops how. :func:`row` builds one run; its
``seeds`` give each seed's values, whose mean becomes the row's metrics.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from visionsync.comparison.causes import variant_config
from visionsync.comparison.compare import mode_config
from visionsync.comparison.rows import BASE_EXACT, RunRow
from visionsync.comparison.seeds import mean_metrics
from visionsync.experiment.stops import Stop, runaway_torque, singular_jacobian
from visionsync.presets import load_preset

BASE = load_preset("pot_carry_vision")
TORQUE = "runaway torque on arm 'right': |tau| = 1.13e+07 N m > torque_limit 1e+06"
SINGULAR = "Jacobian is singular: |sin q2| = 0.00404 <= 0.05 at q = (2.0263, -0.0040) rad"


def torque_stop(t: float) -> tuple[str, Stop]:
    """The message and the record of a runaway torque on the right arm at ``t``."""
    return TORQUE, runaway_torque(t, "right", (1.13e7, 2.0), 1e6)


def singular_stop(t: float) -> tuple[str, Stop]:
    """The message and the record of the right arm's singular Jacobian at ``t``."""
    return SINGULAR, singular_jacobian(t, "right", 0.00404, 0.05)


#: (column, run) → (status, stop time [s] and kind or None, steady RMS sync error [m],
#: transient peak [m], peak internal force [N]).
MEASURED: dict[tuple[str, str], tuple[str, tuple[float, str] | None, float, float, float]] = {
    ("ideal", "sync"): ("ok", None, 0.035e-3, 0.19e-3, 39.0),
    ("ideal", "nosync"): ("ok", None, 15.0e-3, 15.89e-3, 40.1),
    ("encoder", "sync"): ("diverged", (1.011, "singular"), 20.0e-3, 28.43e-3, 1.3e5),
    ("encoder", "nosync"): ("ok", None, 13.0e-3, 13.97e-3, 53.0),
    ("vision:dynamics", "sync"): ("ok", None, 0.070e-3, 0.15e-3, 79.0),
    ("vision:dynamics", "nosync"): ("ok", None, 15.2e-3, 16.0e-3, 54.6),
    ("vision:kalman", "sync"): ("diverged", (0.166, "torque"), 150e-3, 176.6e-3, 2.0e5),
    ("vision:kalman", "nosync"): ("ok", None, 15.1e-3, 16.01e-3, 54.6),
    ("vision_only:dynamics", "sync"): ("ok", None, 0.90e-3, 1.09e-3, 100.0),
    ("vision_only:dynamics", "nosync"): ("ok", None, 15.8e-3, 16.7e-3, 60.0),
    ("vision_only:kalman", "sync"): ("diverged", (0.367, "torque"), 600e-3, 687.6e-3, 1.6e7),
    ("vision_only:kalman", "nosync"): ("diverged", (0.295, "singular"), 400e-3, 401.0e-3, 2.2e5),
    ("fused:dynamics", "sync"): ("ok", None, 0.12e-3, 0.28e-3, 53.0),
    ("fused:dynamics", "nosync"): ("ok", None, 15.0e-3, 15.9e-3, 41.7),
    ("fused:kalman", "sync"): ("ok", None, 0.11e-3, 0.27e-3, 58.4),
    ("fused:kalman", "nosync"): ("ok", None, 15.0e-3, 15.91e-3, 41.7),
}


def metrics(rms: float, peak: float, force: float, held: bool = True, **extra: float) -> dict[str, float]:
    """A run's metrics around its steady RMS sync error ``rms`` [m], transient peak [m] and force [N]."""
    return {
        "max_abs_sync_error_m": peak, "max_abs_sync_error_transient_m": peak,
        "max_abs_sync_error_steady_m": 1.5 * rms, "rms_sync_error_steady_m": rms, "rms_sync_error_m": rms,
        "max_abs_pot_error_m": 9e-3, "max_abs_pot_error_steady_m": 9e-3, "rms_pot_error_steady_m": 6e-3,
        "max_abs_internal_force_N": force, "max_abs_internal_force_steady_N": force,
        "grasp_held": float(held), "chatter_tv_Nm_per_s": 400.0,
        "rms_tracking_error_left_m": 8e-3, "rms_tracking_error_right_m": 7e-3,
        "rms_tracking_error_left_steady_m": 8e-3, "rms_tracking_error_right_steady_m": 7e-3,
        "rms_torque_left_steady_Nm": 10.0, "rms_torque_right_steady_Nm": 10.0,
        "final_beta_eps_int_left_m": 1e-3, "final_beta_eps_int_right_m": 1e-3, "final_beta_eps_int_m": 1e-3,
        "frames_lost": 0.0, "max_abs_grasp_distance_change_m": 1e-5,
    } | extra


def row(column: str, run: str, status: str = "ok", stop: tuple[float, str] | None = None, rms: float = 1e-3,
        peak: float = 3e-3, force: float = 40.0, base: Any = BASE, variant: str = "",
        seeds: Sequence[Mapping[str, float]] = (), **extra: float) -> RunRow:
    """One run: ``column`` is ``MODE`` or ``MODE:ESTIMATOR``; ``stop`` (time, ``"torque"`` or
    ``"singular"``); ``seeds`` each seed's metrics that differ from the row's (their mean is the
    row's)."""
    mode, _, est = column.partition(":")
    m = metrics(rms, peak, force, status == "ok", **extra)
    samples = tuple(m | s for s in seeds)
    message, record = "", None
    if stop is not None:
        cause, record = (torque_stop if stop[1] == "torque" else singular_stop)(stop[0])
        message = f"stopped at t = {stop[0]:.4f} s: {cause}"
    lost = ({"arm": "left", "point": "left/elbow", "t_lost": 0.317, "t_regained": None, "fallback": "hold"},
            {"arm": "right", "point": "right/elbow", "t_lost": 0.351, "t_regained": None, "fallback": "hold"}
            ) if column == "vision_only:kalman" and run == "sync" else ()
    cfg = mode_config(base, mode, run, est or "kalman")
    if variant:
        cfg = variant_config(cfg, variant)
    return RunRow(mode, est or None, run, status, message, mean_metrics(samples) if samples else m, cfg,
                  t_end=stop[0] if stop else base.duration, wall_s=1.0, lost_points=lost, stop=record,
                  samples=samples, seed_status=(status,) * len(samples) if samples else (), variant=variant)


def measured_rows(**changes: tuple[str, tuple[float, str] | None, float, float, float]) -> list[RunRow]:
    """The rows of :data:`MEASURED`, with ``changes`` keyed ``COLUMN_RUN``, the column's ``:`` written
    ``__`` (``fused__kalman_sync``)."""
    table = dict(MEASURED)
    for key, value in changes.items():
        col, _, run = key.rpartition("_")
        table[(col.replace("__", ":"), run)] = value
    return [row(c, r, status, stop, rms, peak, force)
            for (c, r), (status, stop, rms, peak, force) in table.items()]


def base_exact(run: str = "sync", status: str = "ok", rms: float = 0.05e-3) -> RunRow:
    """The encoder run with its base error removed, as the comparison adds it."""
    stop = None if status == "ok" else (0.8, "singular")
    return row("encoder", run, status, stop, rms=rms, peak=0.2e-3, force=40.0, variant=BASE_EXACT)
