"""Is a dynamics filter tuned? Its NEES and NIS against their chi-square bounds over N runs.

For a filter whose model and noise densities are right, the normalized estimation error squared
(NEES) of an n-dimensional state, ε = (x̂ − x)ᵀ P⁻¹ (x̂ − x), is χ²(n) at every instant, and the
normalized innovation squared (NIS) of an m-dimensional measurement, ν = yᵀ S⁻¹ y, is χ²(m). Over
N independent runs (seeds) the average ε̄(t) = (1/N) Σ ε_i(t) times N is χ²(N n): its two-sided
95 % interval is [χ²_{0.025}(N n), χ²_{0.975}(N n)] / N. A filter is consistent where ε̄(t) stays
inside that interval (about 95 % of the time); above it the filter is overconfident (its process
noise too small), below it too cautious (Bar-Shalom, Li & Kirubarajan, *Estimation with
Applications to Tracking and Navigation*, sec. 5.4).

Here x = [q, q̇] of each arm (n = 4) against the simulator's true joint state, at the filter's
logged ticks (the ``estimates`` stream, every 10 ms); ν per camera point (m = 2, by capture time)
and per encoder reading (m = 2). The disturbance d has no recorded truth; its reference is what
the nominal model needs to explain the true motion over each control tick,
d = D̂(q) q̈ + Ĉ(q, q̇) q̇ + ĝ(q) − τ with q̈ the true rate's change over the tick.
"""

from __future__ import annotations

import dataclasses as dc
import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from visionsync.config import ExperimentConfig
from visionsync.errors import ConfigError
from visionsync.experiment.estimates import NEES_DOF, disturbance_reference
from visionsync.experiment.runner import run_experiment
from visionsync.kinds.dynamics import nominal_arm_model
from visionsync.sim.scene import Scene

__all__ = [
    "chi2_interval",
    "check_runs",
    "run_bytes",
    "not_ok",
    "consistency_runs",
    "summarize",
    "consistency_table",
]

def chi2_interval(runs: int, dof: int, probability: float = 0.95) -> tuple[float, float]:
    """Two-sided ``probability`` interval of the average of ``runs`` independent χ²(``dof``)
    values: [χ²_{(1-p)/2}(N dof), χ²_{(1+p)/2}(N dof)] / N."""
    if runs < 1 or dof < 1:
        raise ValueError(f"runs and dof must be >= 1, got {runs}, {dof}")
    a = (1.0 - probability) / 2.0
    lo, hi = chi2.ppf([a, 1.0 - a], runs * dof)
    return float(lo) / runs, float(hi) / runs


# ------------------------------------------------------------------ the runs
def _one(cfg: ExperimentConfig) -> dict[str, Any]:
    """One seed's run, reduced to what the statistics need (small arrays: it crosses processes)."""

    res = run_experiment(cfg)
    a = res.arrays
    names = [arm.name for arm in cfg.arms]
    out: dict[str, Any] = {"seed": cfg.seed, "status": res.status, "message": res.message}
    if "estimates/t" not in a:
        raise ConfigError(f"{cfg.name}: the run logged no estimates (estimator.kind must be 'dynamics')")
    out["est"] = {k: a[k] for k in ("estimates/t", "estimates/arm", "estimates/nees", "estimates/error")}
    out["nis"] = {k: a[k] for k in a if k.startswith("nis/")}
    plant = Scene(cfg.scene, tuple(names), timestep=cfg.timing.physics_dt)
    out["d"] = {}
    for P in names:
        model = nominal_arm_model(cfg, plant, P)
        td, d_ref = disturbance_reference(a, P, model, cfg.timing.control_dt)
        d_est = a[f"{P}/d_est"][:-1]
        out["d"][P] = (td, d_est - d_ref)
    return out


#: The filter's logged estimates: one row per arm every this often [s] (the ``estimates`` stream).
ESTIMATES_DT = 0.01
#: Bytes of a float as the statistics keep it (NumPy float64).
FLOAT_BYTES = 8


def run_bytes(cfg: ExperimentConfig) -> int:
    """About what one run keeps for the statistics [bytes] (what :func:`_one` returns): the
    disturbance error per control tick (t and 2 values), the estimates (7 values per row), the
    NIS of every encoder reading and camera point (5 values each), per arm."""
    ticks = cfg.duration / cfg.timing.control_dt
    readings = cfg.duration / max(cfg.estimator.encoder_period, cfg.timing.control_dt)
    points = sum(cfg.duration / cam.period for cam in cfg.cameras) * 2  # end effector and elbow
    per_arm = 3 * ticks + 7 * cfg.duration / ESTIMATES_DT + 5 * (readings + points)
    return int(FLOAT_BYTES * len(cfg.arms) * per_arm)


def check_runs(cfg: ExperimentConfig, runs: int) -> None:
    """Refuse ``runs`` runs whose statistics (every run's, kept at once) would not fit in half of
    the machine's memory, before the first.

    Raises:
        ConfigError: with the estimate and what to change.
    """
    need = runs * run_bytes(cfg)
    try:
        avail = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not on Linux
        return
    if need > avail // 2:
        raise ConfigError(
            f"--seeds {runs:,}: every run's statistics are kept at once, ~{run_bytes(cfg) / 2**20:.2f} MiB "
            f"each, ~{need / 2**30:.1f} GiB in all, more than half the {avail / 2**30:.1f} GiB available; "
            "lower --seeds or shorten the run")


def not_ok(runs: Sequence[Mapping[str, Any]]) -> str:
    """What went wrong in the runs that did not finish ok (empty when every one did), naming the
    seeds and the first one's cause."""
    bad = [r for r in runs if r["status"] != "ok"]
    if not bad:
        return ""
    seeds = ", ".join(str(r["seed"]) for r in bad[:10]) + (" ..." if len(bad) > 10 else "")
    every = "every run" if len(bad) == len(runs) else f"{len(bad)} of {len(runs)} runs"
    return (f"{every} did not finish ok (seed {seeds}; seed {bad[0]['seed']}: {bad[0]['message']}); "
            "the statistics are over what they recorded")


def consistency_runs(cfg: ExperimentConfig, seeds: Sequence[int], workers: int = 2) -> list[dict[str, Any]]:
    """Run ``cfg`` once per seed (recorded at the control rate) on ``workers`` processes.

    Raises:
        ConfigError: fewer than 2 seeds, or a config whose estimator is not ``dynamics``.
    """
    if len(seeds) < 2:
        raise ConfigError(
            f"consistency needs at least 2 seeds (the chi-square bounds of an average over N runs), "
            f"got {len(seeds)}"
        )
    if cfg.estimator.kind != "dynamics":
        raise ConfigError(
            f"consistency measures the dynamics filter: estimator.kind must be 'dynamics', got "
            f"{cfg.estimator.kind!r}"
        )
    timing = dc.replace(cfg.timing, record_dt=cfg.timing.control_dt)
    configs = [dc.replace(cfg, seed=int(s), timing=timing, name=f"{cfg.name}_seed{s}") for s in seeds]
    if workers <= 1:
        return [_one(c) for c in configs]
    from visionsync.signals import worker_pool

    with worker_pool(min(workers, len(configs))) as pool:
        return list(pool.map(_one, configs))


# ------------------------------------------------------------------ the statistics
def _averaged(times: list[NDArray[np.float64]], values: list[NDArray[np.float64]]
              ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[Any]]:
    """The average over the runs at every time some run has a value (times rounded to 1 µs),
    and how many runs contributed."""
    keys = [np.round(t * 1e6).astype(np.int64) for t in times]
    allk = np.unique(np.concatenate(keys)) if keys else np.zeros(0, np.int64)
    s, c = np.zeros(allk.size), np.zeros(allk.size, dtype=int)
    for k, v in zip(keys, values):
        ok = np.isfinite(v)
        idx = np.searchsorted(allk, k[ok])
        np.add.at(s, idx, v[ok])
        np.add.at(c, idx, 1)
    return np.asarray(allk * 1e-6, dtype=float), s / np.maximum(c, 1), c


def _stat(times: list[NDArray[np.float64]], values: list[NDArray[np.float64]], dof: int, skip: float,
          runs: int) -> dict[str, Any]:
    t, avg, count = _averaged(times, values)
    keep = (t >= skip) & (count == runs)
    lo, hi = chi2_interval(runs, dof)
    inside = (avg[keep] >= lo) & (avg[keep] <= hi)
    n = int(keep.sum())
    samples = sum(int(np.isfinite(v[tt >= skip]).sum()) for tt, v in zip(times, values))
    mean = float(np.mean(avg[keep])) if n else math.nan
    tlo, thi = chi2_interval(max(samples, 1), dof)
    return {
        "dof": dof, "runs": runs, "instants": n, "mean": mean,
        "bounds": [lo, hi], "fraction_inside": float(inside.mean()) if n else math.nan,
        "fraction_above": float((avg[keep] > hi).mean()) if n else math.nan,
        "fraction_below": float((avg[keep] < lo).mean()) if n else math.nan,
        "time_average_bounds": [tlo, thi],
        "series": {"t": t[keep].tolist(), "average": avg[keep].tolist()},
    }


def summarize(runs: list[dict[str, Any]], arms: Sequence[str], skip: float = 0.5) -> dict[str, Any]:
    """NEES per arm, NIS per arm and sensor (camera points, encoders), the RMS errors of q, q̇, d
    over the runs after ``skip`` [s]; each statistic with its bounds and its fraction inside."""
    n = len(runs)
    out: dict[str, Any] = {"runs": n, "skip_s": skip, "status": [r["status"] for r in runs],
                           "arms": {}}
    for i, P in enumerate(arms):
        e_t, e_v, errs = [], [], []
        for r in runs:
            est = r["est"]
            rows = est["estimates/arm"].astype(int) == i
            e_t.append(est["estimates/t"][rows])
            e_v.append(est["estimates/nees"][rows])
            errs.append(est["estimates/error"][rows][est["estimates/t"][rows] >= skip])
        err = np.concatenate(errs) if errs else np.zeros((0, NEES_DOF))
        d_err = np.concatenate([r["d"][P][1][r["d"][P][0] >= skip] for r in runs])
        per_run = [float(np.nanmean(v[tt >= skip])) if np.any(tt >= skip) else math.nan
                   for tt, v in zip(e_t, e_v)]
        arm: dict[str, Any] = {
            "nees": _stat(e_t, e_v, NEES_DOF, skip, n),
            "nees_per_run": per_run,
            "rms_q_rad": np.sqrt(np.nanmean(err[:, :2] ** 2, axis=0)).tolist(),
            "rms_q_dot_rad_per_s": np.sqrt(np.nanmean(err[:, 2:4] ** 2, axis=0)).tolist(),
            "rms_d_Nm": np.sqrt(np.nanmean(d_err**2, axis=0)).tolist(),
            "nis": {},
        }
        for sensor, label in ((0, "camera"), (1, "encoder")):
            n_t, n_v = [], []
            for r in runs:
                nis = r["nis"]
                if "nis/arm" not in nis:
                    continue
                rows = (nis["nis/arm"].astype(int) == i) & (nis["nis/sensor"].astype(int) == sensor)
                # one value per capture time: the points of a frame are folded one after the other,
                # each χ²(2) on its own; key them apart by their point
                tt = nis["nis/t"][rows] + 1e-5 * (nis["nis/point"][rows] + 2)
                n_t.append(tt)
                n_v.append(nis["nis/value"][rows])
            if n_t and any(v.size for v in n_v):
                arm["nis"][label] = _stat(n_t, n_v, 2, skip, n)
        out["arms"][P] = arm
    return out


def consistency_table(summary: Mapping[str, Any]) -> str:
    """The summary as the terminal shows it."""
    lines = [f"{summary['runs']} runs, statistics after t = {summary['skip_s']:g} s; "
             "bounds: two-sided 95 % chi-square of the average over the runs"]
    head = (f"{'arm':<6} {'statistic':<14} {'dof':>3} {'mean':>8} {'bounds':>17} {'inside':>7} {'above':>6} "
            f"{'below':>6}")
    lines += [head, "-" * len(head)]
    for P, arm in summary["arms"].items():
        stats = [("NEES [q, q_dot]", arm["nees"])] + [(f"NIS {k}", v) for k, v in arm["nis"].items()]
        for label, s in stats:
            lo, hi = s["bounds"]
            lines.append(f"{P:<6} {label:<14} {s['dof']:>3} {s['mean']:>8.3f} {f'[{lo:.3f}, {hi:.3f}]':>17} "
                         f"{100 * s['fraction_inside']:>6.1f}% {100 * s['fraction_above']:>5.1f}% "
                         f"{100 * s['fraction_below']:>5.1f}%")
    for P, arm in summary["arms"].items():
        runs = [v for v in arm.get("nees_per_run", []) if math.isfinite(v)]
        if runs:
            lines.append(f"{P:<6} NEES of each run, time-averaged: {min(runs):.3f} .. {max(runs):.3f} "
                         f"(largest {max(runs) / NEES_DOF:.2f}x its dimension {NEES_DOF})")
    lines.append("")
    lines.append(f"{'arm':<6} {'RMS q [mrad]':>22} {'RMS q_dot [mrad/s]':>22} {'RMS d [N m]':>18}")
    for P, arm in summary["arms"].items():
        q, qd, d = arm["rms_q_rad"], arm["rms_q_dot_rad_per_s"], arm["rms_d_Nm"]
        lines.append(f"{P:<6} {1e3 * q[0]:>10.4f} {1e3 * q[1]:>10.4f} {1e3 * qd[0]:>10.3f} "
                     f"{1e3 * qd[1]:>10.3f} {d[0]:>8.4f} {d[1]:>8.4f}")
    bad = [f"seed run {i}: {s}" for i, s in enumerate(summary["status"]) if s != "ok"]
    if bad:
        lines.append("not ok: " + "; ".join(bad))
    return "\n".join(lines)
