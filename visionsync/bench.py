"""Benchmarks measured side by side in one run (never in unit tests: machines are shared).

* control loop: the encoder-feedback two-arm pot-carry loop at 1 kHz control (physics at the
  same 1 ms step, one ``mj_step`` per tick) against a bare ``mj_step`` loop of the same scene;
* reproduce: wall time of ``visionsync reproduce`` (all four studies).

Each measurement is repeated and the fastest repeat is reported (the least disturbed one).
"""

from __future__ import annotations

import dataclasses as dc
import tempfile
import time
from pathlib import Path
from typing import Any

import mujoco

from visionsync.experiment.runner import simulate
from visionsync.experiment.setup import build_experiment
from visionsync.presets import load_preset

__all__ = ["bench_control_loop", "bench_reproduce"]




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
