"""What closing the loop through a camera costs beyond the camera itself (``bench --vision``).

The vision run's wall time against what it cannot avoid: its frames, each rendered and measured
(the camera sensor's own ``sample`` on a fixed state, outside any loop), plus the same run with
encoders. Measured side by side in one process; the fastest of ``repeats``.
"""

from __future__ import annotations

import dataclasses as dc
import time
from typing import Any

from visionsync.config import ExperimentConfig
from visionsync.experiment.runner import simulate
from visionsync.experiment.setup import build_experiment
from visionsync.presets import load_preset
from visionsync.sensors.camera import CameraSensor

__all__ = ["bench_vision_loop", "vision_bench_config"]


def vision_bench_config(duration: float) -> ExperimentConfig:
    """The pot carry through the 60 Hz ``side`` camera (the camera position carried to the
    control time by the encoders, so the run completes with the thesis gains)."""
    cfg = load_preset("pot_carry_vision")
    return dc.replace(cfg, scene="pot_carry_vertical", duration=duration,
                      estimator=dc.replace(cfg.estimator, velocity="encoder"))


def bench_vision_loop(duration: float = 2.0, repeats: int = 2) -> dict[str, Any]:
    """Wall time of a vision run against frames x (render + detect) + the encoder run [s]."""
    cfg = vision_bench_config(duration)
    enc = dc.replace(cfg, feedback=dc.replace(cfg.feedback, kind="encoder"),
                     estimator=dc.replace(cfg.estimator, kind="passthrough"))
    loop, frames_s, encoder = [], [], []
    n_frames = 0
    for _ in range(repeats):
        exp = build_experiment(cfg)
        try:
            t0 = time.perf_counter()
            r = simulate(exp)
            loop.append(time.perf_counter() - t0)
        finally:
            exp.close()
        if r.status != "ok":
            raise RuntimeError(f"benchmark run stopped: {r.message}")
        n_frames = len(r.arrays["frames/t"])
        exp = build_experiment(enc)
        t0 = time.perf_counter()
        simulate(exp)
        encoder.append(time.perf_counter() - t0)
        exp2 = build_experiment(cfg)
        try:
            cam = CameraSensor(cfg.cameras[0], exp2.view, seed=cfg.seed, scene=cfg.scene)
            cam.sample(0.0, exp2.view)  # warm up the GL context
            t0 = time.perf_counter()
            for k in range(n_frames):
                cam.sample(k * cam.period, exp2.view)
            frames_s.append(time.perf_counter() - t0)
            cam.close()
        finally:
            exp2.close()
    floor = min(frames_s) + min(encoder)
    return {
        "duration_s": duration,
        "frames": n_frames,
        "vision_run_s": min(loop),
        "frames_render_detect_s": min(frames_s),
        "per_frame_ms": 1e3 * min(frames_s) / max(n_frames, 1),
        "encoder_run_s": min(encoder),
        "ratio": min(loop) / floor,
    }
