"""`visionsync bench`: the control loop on both hot paths against a bare ``mj_step`` loop.

The encoder-feedback two-arm pot carry at 1 kHz control (physics at the same 1 ms step: one
``mj_step`` per tick, or at a finer step), run on the Python loop and on the compiled loop
(:mod:`visionsync.experiment.compiled`), beside a bare loop of ``mujoco.mj_step`` calls from Python
on the same scene that advances the same simulated time per tick (and, for scale, the same bare
loop from C). Each repeat measures all of them in turn; the fastest repeat of each is reported
(the least disturbed one). Never in unit tests: machines are shared.
"""

from __future__ import annotations

import dataclasses as dc
import time
from typing import Any

import mujoco

from visionsync.config import ExperimentConfig
from visionsync.experiment.compiled import available, bare_steps, with_hot_path
from visionsync.experiment.runner import simulate
from visionsync.experiment.setup import build_experiment
from visionsync.presets import load_preset

__all__ = ["bench_control_loop", "loop_config"]


def loop_config(ticks: int, scene: str | None = None, physics_dt: float | None = None) -> ExperimentConfig:
    """The benchmark's run: ``pot_carry_encoder`` for ``ticks`` control ticks."""
    cfg = load_preset("pot_carry_encoder")
    if scene:
        cfg = dc.replace(cfg, scene=scene)
    if physics_dt:
        cfg = dc.replace(cfg, timing=dc.replace(cfg.timing, physics_dt=physics_dt))
    return dc.replace(cfg, duration=ticks * cfg.timing.control_dt)


def _timed_run(cfg: ExperimentConfig, hot_path: str, ticks: int) -> float:
    exp = build_experiment(with_hot_path(cfg, hot_path))
    t0 = time.perf_counter()
    result = simulate(exp)
    dt = (time.perf_counter() - t0) / (ticks + 1)
    if result.status != "ok":
        raise RuntimeError(f"benchmark run diverged: {result.message}")
    return dt


def bench_control_loop(
    ticks: int = 5000, repeats: int = 3, scene: str | None = None, physics_dt: float | None = None
) -> dict[str, Any]:
    """Per-tick cost [µs] of the closed loop on each hot path and of bare mj_step loops.

    ``ratio`` is the Python loop's cost over the bare Python ``mj_step`` loop's, ``compiled_ratio``
    the compiled loop's over the same bare loop (None where the extension is not built; then
    ``compiled_missing`` says why).
    """
    cfg = loop_config(ticks, scene, physics_dt)
    substeps = cfg.timing.substeps
    missing = available()
    loop, comp, bare, bare_c = [], [], [], []
    for _ in range(repeats):
        exp = build_experiment(cfg)
        m, d = exp.scene.model, exp.scene.data
        t0 = time.perf_counter()
        for _ in range(ticks):
            mujoco.mj_step(m, d)
        bare.append((time.perf_counter() - t0) / ticks)
        loop.append(_timed_run(cfg, "python", ticks))
        if missing is None:
            exp = build_experiment(cfg)
            m, d = exp.scene.model, exp.scene.data
            t0 = time.perf_counter()
            bare_steps(m, d, ticks)
            bare_c.append((time.perf_counter() - t0) / ticks)
            comp.append(_timed_run(cfg, "compiled", ticks))
    loop_us, bare_us = min(loop) * 1e6, min(bare) * 1e6 * substeps
    comp_us = min(comp) * 1e6 if comp else None
    return {
        "scene": cfg.scene,
        "control_hz": 1.0 / cfg.timing.control_dt,
        "physics_dt_s": cfg.timing.physics_dt,
        "sensors": "+".join(s.kind for s in cfg.sensors),
        "ticks": ticks,
        "repeats": repeats,
        "loop_us_per_tick": loop_us,
        "compiled_us_per_tick": comp_us,
        "bare_mj_step_us_per_tick": bare_us,
        "bare_mj_step_from_c_us_per_tick": min(bare_c) * 1e6 * substeps if bare_c else None,
        "ratio": loop_us / bare_us,
        "compiled_ratio": comp_us / bare_us if comp_us is not None else None,
        "compiled_missing": missing,
        "real_time_factor": cfg.timing.control_dt / (loop_us * 1e-6),
        "compiled_real_time_factor": cfg.timing.control_dt / (comp_us * 1e-6) if comp_us else None,
    }
