"""Benchmarks measured side by side in one run (never in unit tests: machines are shared).

* control loop: the encoder-feedback two-arm pot-carry loop at 1 kHz control (physics at the
  same 1 ms step, one ``mj_step`` per tick) against a bare ``mj_step`` loop of the same scene;
* reproduce: wall time of ``visionsync reproduce`` (all four studies);
* sweep: cases per minute of the local spawn pool on 2 workers against 1, the same cases side by
  side in one run (:func:`bench_sweep`).

Each measurement is repeated and the fastest repeat is reported (the least disturbed one).
"""

from __future__ import annotations

import dataclasses as dc
import math
import os
import resource
import tempfile
import time
from pathlib import Path
from typing import Any

import mujoco

from visionsync.experiment.runner import simulate
from visionsync.experiment.setup import build_experiment
from visionsync.presets import load_preset

__all__ = ["bench_control_loop", "bench_reproduce", "bench_sweep", "SWEEP_BENCH_CASES"]




def bench_control_loop(
    ticks: int = 5000, repeats: int = 3, scene: str | None = None, physics_dt: float | None = None
) -> dict[str, Any]:
    """Per-tick cost of the closed loop and of a bare mj_step loop of the same scene [µs].

    The bare loop advances the same simulated time per tick: ``substeps`` mj_step calls when the
    physics step is finer than the control period.
    """
    cfg = load_preset("pot_carry_encoder")
    if scene:
        cfg = dc.replace(cfg, scene=scene)
    if physics_dt:
        cfg = dc.replace(cfg, timing=dc.replace(cfg.timing, physics_dt=physics_dt))
    cfg = dc.replace(cfg, duration=ticks * cfg.timing.control_dt)
    loop, bare = [], []
    for _ in range(repeats):
        exp = build_experiment(cfg)
        m, d = exp.plant.model, exp.plant.data
        t0 = time.perf_counter()
        for _ in range(ticks):
            mujoco.mj_step(m, d)
        bare.append((time.perf_counter() - t0) / ticks)
        exp = build_experiment(cfg)
        t0 = time.perf_counter()
        result = simulate(exp)
        loop.append((time.perf_counter() - t0) / (ticks + 1))
        if result.status != "ok":
            raise RuntimeError(f"benchmark run diverged: {result.message}")
    loop_us, bare_us = min(loop) * 1e6, min(bare) * 1e6
    return {
        "scene": cfg.scene,
        "control_hz": 1.0 / cfg.timing.control_dt,
        "physics_dt_s": cfg.timing.physics_dt,
        "feedback": cfg.feedback.kind,
        "ticks": ticks,
        "loop_us_per_tick": loop_us,
        "bare_mj_step_us_per_tick": bare_us * cfg.timing.substeps,
        "ratio": loop_us / (bare_us * cfg.timing.substeps),
        "real_time_factor": cfg.timing.control_dt / (loop_us * 1e-6),
    }


def bench_reproduce(workers: int = 2) -> dict[str, Any]:
    """Wall time of the full reproduction, without and with figures [s]."""
    from visionsync.reproduction.reproduce import reproduce

    out: dict[str, Any] = {"workers": workers}
    with tempfile.TemporaryDirectory() as tmp:
        for figures in (False, True):
            t0 = time.perf_counter()
            reproduce(Path(tmp) / f"r{int(figures)}", workers=workers, progress=False, figures=figures)
            out["seconds_with_figures" if figures else "seconds_without_figures"] = time.perf_counter() - t0
    return out


#: Case families of the sweep benchmark: name -> spec mapping. ``encoder``: the pot carry on
#: encoders, 5 s at 1 kHz (~0.2 s a case); ``fast``: the pot carry closed through the 60 Hz side
#: camera in the fast sensing mode, fused, on the lumped scene (~1 s a case).
SWEEP_BENCH_CASES: dict[str, dict[str, Any]] = {
    "encoder": {"base": "pot_carry_encoder", "seeds": [0]},
    "fast": {"base": "pot_carry_vision", "seeds": [0],
             "set": {"scene": "pot_carry_vertical", "cameras.0.sensing": "fast", "feedback.kind": "fused"}},
}


def _bench_jobs(kind: str, cases: int) -> list[Any]:
    from visionsync.config import to_dict
    from visionsync.sweep.spec import expand, parse_spec
    from visionsync.sweep.task import CaseJob

    # distinct stable cases of equal cost: one-way link delays 0, 1, 2, ... ms
    spec = parse_spec({**SWEEP_BENCH_CASES[kind], "name": f"bench_{kind}",
                       "grid": {"link.delay": [round(i * 1e-3, 6) for i in range(cases)]}}, "bench")
    return [CaseJob(c.key, to_dict(c.config)) for c in expand(spec)]


def bench_sweep(cases: int = 80, repeats: int = 1, workers: tuple[int, ...] = (1, 2),
                kind: str = "encoder") -> dict[str, Any]:
    """Cases per minute of :class:`~visionsync.sweep.backends.LocalBackend` for each worker count.

    The same jobs run on each pool in turn (repeated ``repeats`` times, alternating, the fastest
    kept). Two rates per pool: end to end (pool start-up included: spawned workers import numpy,
    MuJoCo, SciPy, ... before their first case) and steady (from the moment every worker has
    returned its first case to the last case: what a long sweep sees). Speed-ups are against the
    first worker count. ``cpus_used`` (the workers' CPU time over the wall time) and the load
    average before the run show when other processes took the cores the pool was given.
    """
    from visionsync.sweep.backends import LocalBackend

    jobs = _bench_jobs(kind, cases)
    load = os.getloadavg()[0]
    best: dict[int, dict[str, float]] = {}
    for _ in range(repeats):
        for w in workers:
            be = LocalBackend(w)
            stamps: list[float] = []
            statuses: list[str] = []

            def on_row(
                row: dict[str, Any], stamps: list[float] = stamps, statuses: list[str] = statuses
            ) -> None:
                stamps.append(time.perf_counter())
                statuses.append(row["status"])

            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            be.run(jobs, on_row)  # returns once the pool's workers have exited (their CPU time counted)
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            if any(s != "ok" for s in statuses):
                raise RuntimeError(f"sweep benchmark: {statuses.count('ok')} of {len(jobs)} cases ok")
            total = stamps[-1] - t0
            steady = (len(jobs) - w) / (stamps[-1] - stamps[w - 1]) * 60.0 if len(jobs) > w else math.nan
            cpu = (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime)
            run = {"wall_s": total, "cases_per_min": len(jobs) / total * 60.0, "steady_cases_per_min": steady,
                   "startup_s": stamps[w - 1] - t0, "cpus_used": cpu / (time.perf_counter() - t0)}
            if w not in best or run["steady_cases_per_min"] > best[w]["steady_cases_per_min"]:
                best[w] = run
    ref = best[workers[0]]
    return {
        "kind": kind, "cases": len(jobs), "repeats": repeats, "cpus": os.cpu_count(),
        "load_before": load,
        "pools": {str(w): best[w] for w in workers},
        "speedup": {str(w): best[w]["cases_per_min"] / ref["cases_per_min"] for w in workers},
        "steady_speedup": {
            str(w): best[w]["steady_cases_per_min"] / ref["steady_cases_per_min"] for w in workers
        },
    }
