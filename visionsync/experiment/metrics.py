"""Scalar metrics of a run: RMSE over the thesis's windows, synchronization, object, torques,
chatter, velocity estimates, frames and grasp.

Names (``P`` is the arm name, omitted in single-arm runs; ``j`` the axis 1 or 2):

* ``rmse_q{j}[_P]_deg_{w}`` (joint space) or ``rmse_x{j}[_P]_m_{w}`` (task space), for the
  windows ``w`` = ``all``, ``after_1s``, ``after_2s``, ``after_6s`` (Tables 3.2, 3.3, 4.2);
* ``rms_tracking_error[_P]_{m,deg}``, ``max_abs_tracking_error[_P]_{m,deg}`` — the norm of the
  true tracking error over the whole run;
* ``max_abs_sync_error_m``, ``max_abs_sync_error_x_m``, ``max_abs_sync_error_y_m``,
  ``rms_sync_error_m`` — true ε = x̃₁ − x̃₂ in the task frame (two-arm runs);
* ``max_abs_object_error_m`` (and ``_x_m``, ``_y_m``), ``rms_object_error_m`` — carried object;
* ``peak_torque[_P]_{j}_Nm``;
* ``max_abs_internal_force_N``, ``rms_internal_force_N`` — coupled pot scenes;
* ``theta_hat[_P]_{k}_final`` — final parameter estimates;
* chatter (issue 8, part 4), over the steady window (:func:`steady_window`: t >= 1 s):
  ``chatter_tv[_P]_Nm_per_s`` — total variation of τ per second, Σ_j Σ_k |τ_j[k+1] − τ_j[k]| / T;
  ``chatter_hf_share[_P]_pct`` — share of the power of τ (linearly detrended, Welch, both
  joints) above :data:`CHATTER_CUTOFF_HZ`; ``s_zero_crossings[_P]_per_s`` — sign changes of
  s = q̇ − q̇_r per second, summed over its two components;
* ``rms_velocity_estimate_error[_P]_m_per_s`` — RMS of ‖ẋ̂ − ẋ‖ over the steady window: ẋ̂ is
  the estimator's ``P/x_dot_est`` where it gives one, else J(q_meas) q̇_meas (what the
  controller computes from joint feedback, eq. 3.5); ẋ = J(q) q̇ of the true joint state, in the
  arm's base frame (lag included); needs the link lengths of ``info``;
* ``frames_lost`` — camera frames that never reached an estimator, in frames (sensor counters,
  :func:`frames_lost`; 0 without cameras);
* ``points_rejected``, ``points_downweighted`` — camera points the estimators' gate refused or
  weighted down (``estimator.robust``), summed over the arms' points (0 without cameras);
* ``base_error[_P]_mm``, ``base_heading_error[_P]_mrad`` — how far the base pose the controller
  believes (measured by the cameras at start-up, or hand-measured) is from the true one, and
  ``base_error_q1[_P]_mrad``, ``base_error_q2[_P]_mrad`` — what that error does to the joint angles
  the camera's points imply at the start-up pose (:func:`~visionsync.sensors.startup.base_error_in_q`);
* ``grasp_held`` (1 or 0) and ``max_abs_grasp_distance_change_m`` — two arms with an object:
  the distance between the two grasp points (the end effectors) stays within
  :data:`GRASP_TOLERANCE_M` of its start value, and the run did not stop.

The unsuffixed chatter and velocity names of a two-arm run are the largest over the arms (the
worst arm); in a single-arm run they are the arm's own. Joint-space errors are reported in
degrees, task-space errors in metres. The chatter metrics read the recorded samples
(``timing.record_dt``): variation faster than the recording is not seen.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.signal import welch

from visionsync.dynamics.arm import jacobian_from_trig, trig_array

__all__ = [
    "WINDOWS",
    "TRANSIENT_S",
    "CHATTER_CUTOFF_HZ",
    "GRASP_TOLERANCE_M",
    "compute_metrics",
    "possible_metrics",
    "rmse",
    "steady_window",
    "total_variation_rate",
    "high_frequency_share",
    "zero_crossing_rate",
    "end_effector_velocity",
    "velocity_estimate_error",
    "grasp_distance",
    "frames_lost",
    "WINDOW_NAMES",
    "STEADY_TIME_CONSTANTS",
    "steady_start",
    "window_metrics",
    "integral_metrics",
]

#: RMSE windows of the thesis: (name, start time [s]).
WINDOWS: tuple[tuple[str, float], ...] = (
    ("all", 0.0),
    ("after_1s", 1.0),
    ("after_2s", 2.0),
    ("after_6s", 6.0),
)

#: Start of the steady window of the chatter and velocity metrics [s]: the adaptation's start-up
#: transient (Θ̂ from zero, the error's 1/Λ = 0.1 s decay of the case-study gains) is over.
TRANSIENT_S = 1.0
#: Cutoff of ``chatter_hf_share`` [Hz]: an order above the task (the pot path is a 5 s cubic, the
#: tracking loop's Λ = 10 rad/s is 1.6 Hz), below a 60 Hz camera's frame steps.
CHATTER_CUTOFF_HZ = 20.0
#: How far the distance between the grasp points may move from its start value [m].
GRASP_TOLERANCE_M = 0.010
#: Welch segment length [samples] of ``chatter_hf_share`` (about 1 Hz bins at a 1 ms record).
_WELCH_SEGMENT = 1024


#: The comparison's two windows: the start-up transient (t < t₀) and the steady part (t >= t₀).
WINDOW_NAMES = ("transient", "steady")
#: The steady part starts this many time constants of the slowest tracking mode into the run
#: (1 / λ_min(Λ): e^-5 < 1 % of a start-up error is left), :func:`steady_start`.
STEADY_TIME_CONSTANTS = 5.0


def rmse(t: NDArray[np.float64], e: NDArray[np.float64], t0: float) -> NDArray[np.float64]:
    """Root mean square of ``e`` (shape (N, k)) over samples with t >= t0, shape (k,)."""
    sel = t >= t0 - 1e-9
    return np.sqrt(np.mean(e[sel] ** 2, axis=0))


def steady_window(t: NDArray[np.float64], t0: float = TRANSIENT_S) -> NDArray[np.bool_]:
    """Samples of the steady window: t >= ``t0`` [s]; the second half of a run shorter than 2 t0."""
    if t.size == 0:
        return np.zeros(0, dtype=bool)
    start = t0 if t[-1] >= 2.0 * t0 else 0.5 * (t[0] + t[-1])
    return t >= start - 1e-9


def _columns(x: NDArray[np.float64]) -> NDArray[np.float64]:
    a = np.asarray(x, dtype=float)
    return a.reshape(len(a), -1)


def _finite_rows(t: NDArray[np.float64], x: NDArray[np.float64]
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    a = _columns(x)
    keep = np.isfinite(a).all(axis=1) & np.isfinite(t)
    return t[keep], a[keep]


def total_variation_rate(t: NDArray[np.float64], x: NDArray[np.float64]) -> float:
    """Total variation of ``x`` (shape (N,) or (N, k)) per second: Σ_j Σ_k |x_j[k+1] − x_j[k]|
    divided by the time spanned [unit/s]; NaN with fewer than two finite samples.

    A square wave of amplitude A (±A) at f Hz gives 4 A f.
    """
    t, a = _finite_rows(np.asarray(t, dtype=float), x)
    if t.size < 2 or not t[-1] > t[0]:
        return math.nan
    return float(np.abs(np.diff(a, axis=0)).sum() / (t[-1] - t[0]))


def high_frequency_share(t: NDArray[np.float64], x: NDArray[np.float64],
                         cutoff_hz: float = CHATTER_CUTOFF_HZ) -> float:
    """Share of the power of ``x`` above ``cutoff_hz`` [%] (all columns together).

    Welch's estimate (Hann window, segments of up to 1024 samples, half overlap, each segment
    linearly detrended, so a slow trend such as gravity's torque is not counted as power) of
    uniformly sampled ``x``. A pure tone below the cutoff gives about 0 %, above about 100 %;
    a constant gives 0. NaN with fewer than 8 finite samples or a cutoff at or above Nyquist.
    """
    t, a = _finite_rows(np.asarray(t, dtype=float), x)
    if t.size < 8:
        return math.nan
    fs = 1.0 / float(np.median(np.diff(t)))
    if not cutoff_hz < 0.5 * fs:
        return math.nan
    f, p = welch(a, fs=fs, window="hann", nperseg=min(t.size, _WELCH_SEGMENT), detrend="linear",
                 axis=0)
    total = float(p.sum())
    rms = float(np.sqrt(np.mean(a**2)))
    if not total * (f[1] - f[0]) > (1e-12 * rms) ** 2:  # round-off of the detrend: no power
        return 0.0
    return float(100.0 * p[f > cutoff_hz].sum() / total)


def zero_crossing_rate(t: NDArray[np.float64], x: NDArray[np.float64]) -> float:
    """Sign changes of ``x`` per second, summed over its columns [1/s] (exact zeros are skipped,
    so a signal that touches zero and turns back does not cross). A sine at f Hz gives 2 f."""
    t = np.asarray(t, dtype=float)
    a = _columns(x)
    if t.size < 2 or not t[-1] > t[0]:
        return math.nan
    count = 0
    for col in a.T:
        s = np.sign(col[np.isfinite(col)])
        s = s[s != 0]
        count += int(np.count_nonzero(s[1:] != s[:-1]))
    return float(count / (t[-1] - t[0]))


def end_effector_velocity(q: NDArray[np.float64], q_dot: NDArray[np.float64], l1: float, l2: float
                          ) -> NDArray[np.float64]:
    """ẋ = J(q) q̇ of a planar two-link arm in its base frame (eq. 3.5), shape (N, 2), [m/s]."""
    j11, j12, j21, j22 = jacobian_from_trig(l1, l2, *trig_array(q))
    w1, w2 = q_dot[:, 0], q_dot[:, 1]
    return np.stack([j11 * w1 + j12 * w2, j21 * w1 + j22 * w2], axis=-1)


def velocity_estimate_error(arrays: Mapping[str, NDArray[np.float64]], arm: str, l1: float, l2: float
                            ) -> NDArray[np.float64]:
    """ẋ̂ − ẋ of ``arm``, shape (N, 2), [m/s]: the estimator's ``P/x_dot_est`` where finite, else
    J(q_meas) q̇_meas; against J(q) q̇ of the true state (NaN where nothing was measured)."""
    truth = end_effector_velocity(arrays[f"{arm}/q"], arrays[f"{arm}/q_dot"], l1, l2)
    est = end_effector_velocity(arrays[f"{arm}/q_meas"], arrays[f"{arm}/q_dot_meas"], l1, l2)
    x_dot_est = arrays.get(f"{arm}/x_dot_est")
    if x_dot_est is not None:
        given = np.isfinite(x_dot_est).all(axis=1)
        est[given] = x_dot_est[given]
    return est - truth


def grasp_distance(arrays: Mapping[str, NDArray[np.float64]], arms: list[str]) -> NDArray[np.float64]:
    """Distance between the two arms' grasp points (their end effectors, task frame), (N,), [m]."""
    a, b = (arrays[f"{P}/x_task"] for P in arms)
    return np.asarray(np.linalg.norm(b - a, axis=1))


def frames_lost(arrays: Mapping[str, NDArray[np.float64]], info: Mapping[str, Any] | None) -> float:
    """Camera frames that never reached an estimator, in frames.

    From the sensor counters of ``info["sensors"]``: a sensor's own ``frames_lost`` count where it
    gives one; else the measurements its delay line ``dropped``, divided by the measurements one
    frame sends (``sent`` over the frames of the ``frames`` stream) — a line drops each point's
    measurement on its own, so a frame may be lost in part. Joint sensors (named ``kind/arm``)
    never drop. 0 without counters.
    """
    sensors = (info or {}).get("sensors") or {}
    counters = [c for c in sensors.values() if isinstance(c, Mapping)]
    explicit = [c["frames_lost"] for c in counters if "frames_lost" in c]
    if explicit:
        return float(sum(explicit))
    dropped = sum(int(c.get("dropped", 0) or 0) for c in counters)
    if not dropped:
        return 0.0
    sent = sum(int(c.get("sent", 0) or 0) for n, c in sensors.items() if "/" not in str(n))
    frames = len(arrays.get("frames/t", ()))
    return float(dropped * frames / sent) if frames and sent >= frames else float(dropped)


def _chatter(t: NDArray[np.float64], tau: NDArray[np.float64], s: NDArray[np.float64],
             cutoff_hz: float) -> dict[str, float]:
    return {
        "tv": total_variation_rate(t, tau),
        "hf": high_frequency_share(t, tau, cutoff_hz),
        "zc": zero_crossing_rate(t, s),
    }


_CHATTER_NAMES = {"tv": "chatter_tv{tag}_Nm_per_s", "hf": "chatter_hf_share{tag}_pct",
                  "zc": "s_zero_crossings{tag}_per_s"}


def _worst(values: list[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return max(finite) if finite else math.nan


def possible_metrics(arm_names: list[str], spaces: Mapping[str, str], n_params: int, duration: float,
                     has_object: bool) -> set[str]:
    """Every metric name a run of this shape may report (the names of :func:`compute_metrics`),
    without running it: a spec's metric names are checked against these before a sweep runs.

    Args:
        arm_names: the arms, in config order.
        spaces: each arm's controller space.
        n_params: entries of Θ̂ (3 for ``planar3``, 5 for ``planar5``).
        duration: the run's length [s] (the RMSE windows that start later are left out).
        has_object: the config carries an object (its errors, and with two arms the grasp's and
            the internal force's, which only coupled scenes record).
    """
    single = len(arm_names) == 1
    out = {"frames_lost", "rms_velocity_estimate_error_m_per_s", "points_rejected", "points_downweighted"}
    out |= {name.format(tag="") for name in _CHATTER_NAMES.values()}
    for P in arm_names:
        tag = "" if single else f"_{P}"
        sym, unit = ("q", "deg") if spaces[P] == "joint" else ("x", "m")
        out |= {f"rmse_{sym}{j}{tag}_{unit}_{w}" for w, t0 in WINDOWS if t0 <= duration for j in (1, 2)}
        out |= {f"peak_torque{tag}_{j}_Nm" for j in (1, 2)}
        out |= {f"theta_hat{tag}_{k}_final" for k in range(1, n_params + 1)}
        out |= {f"rms_tracking_error{tag}_{unit}", f"max_abs_tracking_error{tag}_{unit}"}
        out |= {f"base_error{tag}_mm", f"base_heading_error{tag}_mrad", f"base_error_q1{tag}_mrad",
                f"base_error_q2{tag}_mrad"}
        if not single:
            out |= {name.format(tag=tag) for name in _CHATTER_NAMES.values()}
            out.add(f"rms_velocity_estimate_error{tag}_m_per_s")
    if len(arm_names) == 2:
        out |= {"max_abs_sync_error_m", "max_abs_sync_error_x_m", "max_abs_sync_error_y_m",
                "rms_sync_error_m"}
    if has_object:
        out |= {"max_abs_object_error_m", "max_abs_object_error_x_m", "max_abs_object_error_y_m",
                "rms_object_error_m"}
        if len(arm_names) == 2:
            out |= {"max_abs_grasp_distance_change_m", "grasp_held", "max_abs_internal_force_N",
                    "rms_internal_force_N"}
    return out


def compute_metrics(
    arrays: dict[str, NDArray[np.float64]],
    arm_names: list[str],
    spaces: Mapping[str, str],
    info: Mapping[str, Any] | None = None,
    status: str | None = None,
    cutoff_hz: float = CHATTER_CUTOFF_HZ,
    grasp_tolerance: float = GRASP_TOLERANCE_M,
) -> dict[str, float]:
    """All metrics of a run from its recorded arrays (see :func:`visionsync.experiment.runner.simulate`).

    Args:
        arrays: the recorded arrays.
        arm_names: the arms, in config order.
        spaces: each arm's controller space (``"joint"`` or ``"task"``).
        info: the run's ``info`` (link lengths for the velocity metrics, sensor counters for
            ``frames_lost``); without it those metrics are left out (``frames_lost``: 0).
        status: the run's status; ``grasp_held`` is 0 unless it is ``"ok"`` (None: unknown, the
            distance alone decides).
        cutoff_hz: cutoff of ``chatter_hf_share`` [Hz].
        grasp_tolerance: tolerance of ``grasp_held`` [m].

    A diverged run's last samples may be huge: a metric that overflows is inf (JSON null), not a
    warning.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        return _metrics(arrays, arm_names, spaces, info, status, cutoff_hz, grasp_tolerance)


def _metrics(
    arrays: dict[str, NDArray[np.float64]],
    arm_names: list[str],
    spaces: Mapping[str, str],
    info: Mapping[str, Any] | None,
    status: str | None,
    cutoff_hz: float,
    grasp_tolerance: float,
) -> dict[str, float]:
    t = arrays["t"]
    out: dict[str, float] = {}
    if t.size == 0:
        return out
    duration = float(t[-1])
    single = len(arm_names) == 1
    steady = steady_window(t)
    t_s = t[steady]
    chatter: dict[str, list[float]] = {k: [] for k in _CHATTER_NAMES}
    velocity: list[float] = []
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
        norm = np.linalg.norm(e, axis=1) * scale
        out[f"rms_tracking_error{tag}_{unit}"] = float(np.sqrt(np.mean(norm**2)))
        out[f"max_abs_tracking_error{tag}_{unit}"] = float(norm.max())
        for key, value in _chatter(t_s, tau[steady], arrays[f"{P}/s"][steady], cutoff_hz).items():
            chatter[key].append(value)
            if not single:
                out[_CHATTER_NAMES[key].format(tag=tag)] = value
        arm_info = ((info or {}).get("arms") or {}).get(P)
        if arm_info is not None and f"{P}/q_meas" in arrays:
            params = arm_info["params"]
            err = velocity_estimate_error(arrays, P, float(params["l1"]), float(params["l2"]))[steady]
            err = err[np.isfinite(err).all(axis=1)]
            v = float(np.sqrt(np.mean(np.sum(err**2, axis=1)))) if len(err) else math.nan
            velocity.append(v)
            if not single:
                out[f"rms_velocity_estimate_error{tag}_m_per_s"] = v
    for key, values in chatter.items():
        out[_CHATTER_NAMES[key].format(tag="")] = _worst(values)
    if velocity:
        out["rms_velocity_estimate_error_m_per_s"] = _worst(velocity)
    out.update(_pair_metrics(arrays, arm_names, status, grasp_tolerance))
    out["frames_lost"] = frames_lost(arrays, info)
    out.update(_belief_metrics(info or {}, arm_names))
    return out


def _belief_metrics(info: Mapping[str, Any], arm_names: list[str]) -> dict[str, float]:
    """What the estimators made of the cameras: the points gated, and each believed base's error and
    its effect on the joint angles (see the module)."""
    from visionsync.sensors.startup import base_error_in_q

    counts = [c for arm in (info.get("estimators") or {}).values() for c in arm.values()]
    out = {"points_rejected": float(sum(int(c.get("rejected", 0)) for c in counts)),
           "points_downweighted": float(sum(int(c.get("downweighted", 0)) for c in counts))}
    single = len(arm_names) == 1
    for P in arm_names:
        a = (info.get("arms") or {}).get(P)
        if a is None or "q0" not in a:
            continue
        tag = "" if single else f"_{P}"
        true, believed = a["base_in_task"], a["believed_base_in_task"]
        out[f"base_error{tag}_mm"] = 1e3 * math.hypot(believed[0] - true[0], believed[1] - true[1])
        out[f"base_heading_error{tag}_mrad"] = 1e3 * abs(believed[2] - true[2])
        dq = base_error_in_q(tuple(true), tuple(believed), tuple(a["q0"]),
                             (float(a["params"]["l1"]), float(a["params"]["l2"])))
        out[f"base_error_q1{tag}_mrad"], out[f"base_error_q2{tag}_mrad"] = 1e3 * abs(dq[0]), 1e3 * abs(dq[1])
    return out


def _pair_metrics(arrays: dict[str, NDArray[np.float64]], arm_names: list[str], status: str | None,
                  grasp_tolerance: float) -> dict[str, float]:
    """What the arms do together: the synchronization error, the carried object, its forces."""
    out: dict[str, float] = {}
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
        if len(arm_names) == 2:
            dist = grasp_distance(arrays, arm_names)
            change = float(np.max(np.abs(dist - dist[0])))
            out["max_abs_grasp_distance_change_m"] = change
            held = change <= grasp_tolerance and status in (None, "ok")
            out["grasp_held"] = float(held)
    if "internal_force" in arrays:
        f = arrays["internal_force"]
        out["max_abs_internal_force_N"] = float(np.abs(f).max())
        out["rms_internal_force_N"] = float(np.sqrt(np.mean(f**2)))
    return out


# ------------------------------------------------------------------ the comparison's windows
def steady_start(lam: object) -> float:
    """Start of the steady part [s]: :data:`STEADY_TIME_CONSTANTS` time constants 1 / λ_min(Λ)
    of the tracking loop (Λ diagonal (2,) or 2×2 [1/s]; 0.5 s for the case study's Λ = 10)."""
    a = np.asarray(lam, dtype=float)
    m = np.diag(a) if a.size == 2 else a.reshape(2, 2)
    low = float(np.min(np.linalg.eigvalsh(0.5 * (m + m.T))))
    return STEADY_TIME_CONSTANTS / low


def _split(t: NDArray[np.float64], t0: float) -> dict[str, NDArray[np.bool_]]:
    return {"transient": t < t0 - 1e-9, "steady": t >= t0 - 1e-9}


def _max_abs(x: NDArray[np.float64]) -> float:
    return float(np.abs(x).max())


def _rms_norm(x: NDArray[np.float64]) -> float:
    a = _columns(x)
    return float(np.sqrt(np.mean(np.sum(a**2, axis=1))))


def window_metrics(arrays: Mapping[str, NDArray[np.float64]], arm_names: list[str],
                   spaces: Mapping[str, str], t0: float) -> dict[str, float]:
    """The synchronization, tracking, object, internal-force and torque metrics over the start-up
    transient (``t < t0``) and the steady part (``t >= t0`` [s]), each named with its window
    before its unit (``w`` = ``transient`` or ``steady``; ``P`` the arm):

    * ``max_abs_sync_error_{w}_m`` (largest |ε| of either axis), ``rms_sync_error_{w}_m`` (of ‖ε‖);
    * ``max_abs_object_error_{w}_m``, ``rms_object_error_{w}_m``;
    * ``max_abs_tracking_error_{P}_{w}_{u}``, ``rms_tracking_error_{P}_{w}_{u}`` (of ‖x̃‖; ``u`` m
      or deg by the controller's space);
    * ``max_abs_internal_force_{w}_N`` (coupled scenes);
    * ``peak_torque_{P}_{w}_Nm`` (largest |τ_j| of either joint), ``rms_torque_{P}_{w}_Nm`` (of ‖τ‖).

    A window with no sample (a run that stopped before ``t0``) gives no metric of its own.
    """
    t = np.asarray(arrays["t"], dtype=float)
    out: dict[str, float] = {}
    with np.errstate(over="ignore", invalid="ignore"):
        for w, sel in _split(t, t0).items():
            if not sel.any():
                continue
            if "sync_error" in arrays:
                se = arrays["sync_error"][sel]
                out[f"max_abs_sync_error_{w}_m"] = _max_abs(se)
                out[f"rms_sync_error_{w}_m"] = _rms_norm(se)
            if "object" in arrays and "object_d" in arrays:
                oe = (arrays["object"] - arrays["object_d"])[sel]
                out[f"max_abs_object_error_{w}_m"] = _max_abs(oe)
                out[f"rms_object_error_{w}_m"] = _rms_norm(oe)
            if "internal_force" in arrays:
                out[f"max_abs_internal_force_{w}_N"] = _max_abs(arrays["internal_force"][sel])
            for P in arm_names:
                joint = spaces[P] == "joint"
                scale, unit = (180.0 / math.pi, "deg") if joint else (1.0, "m")
                norm = np.linalg.norm(arrays[f"{P}/error"][sel], axis=1) * scale
                out[f"max_abs_tracking_error_{P}_{w}_{unit}"] = float(norm.max())
                out[f"rms_tracking_error_{P}_{w}_{unit}"] = float(np.sqrt(np.mean(norm**2)))
                tau = arrays[f"{P}/tau"][sel]
                out[f"peak_torque_{P}_{w}_Nm"] = _max_abs(tau)
                out[f"rms_torque_{P}_{w}_Nm"] = _rms_norm(tau)
    return out


def integral_metrics(arrays: Mapping[str, NDArray[np.float64]], arm_names: list[str],
                     beta: Mapping[str, object], spaces: Mapping[str, str]) -> dict[str, float]:
    """What the synchronization term's integral adds to each arm's reference, β ∫ε (eq. 4.2):
    ``max_beta_eps_int_{P}_{u}`` its largest norm over the run, ``final_beta_eps_int_{P}_{u}``
    its norm at the end and ``final_beta_eps_int_{P}_{x,y}_{u}`` its components there (the arm's
    base frame; ``u`` m in task space, rad in joint space; ``P/eps_int`` recorded by the
    controller, β the arm's gain, diagonal (2,) or 2×2 [1/s])."""
    out: dict[str, float] = {}
    with np.errstate(over="ignore", invalid="ignore"):
        for P in arm_names:
            ei = arrays.get(f"{P}/eps_int")
            if ei is None or not len(ei):
                continue
            b = np.asarray(beta[P], dtype=float)
            m = np.diag(b) if b.size == 2 else b.reshape(2, 2)
            b_ei = ei @ m.T
            b_ei = b_ei[np.isfinite(b_ei).all(axis=1)]
            if not len(b_ei):
                continue
            v = np.linalg.norm(b_ei, axis=1)
            unit = "rad" if spaces[P] == "joint" else "m"
            out[f"max_beta_eps_int_{P}_{unit}"] = float(v.max())
            out[f"final_beta_eps_int_{P}_{unit}"] = float(v[-1])
            out[f"final_beta_eps_int_{P}_x_{unit}"] = float(b_ei[-1, 0])
            out[f"final_beta_eps_int_{P}_y_{unit}"] = float(b_ei[-1, 1])
    return out
