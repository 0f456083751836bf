"""What closing the loop through a camera costs beyond the camera itself (``bench --vision``).

The vision run's wall time against what it cannot avoid: its frames, each rendered and measured
(the camera sensor's own ``sample`` on a fixed state, outside any loop), plus the same run with
encoders, plus its estimators' own work. Measured side by side in one process; the fastest of
``repeats``.

An estimator's cost is measured on the calls it received in a real run, replayed: the run logs
every call to each arm's estimator (``update`` with what was delivered, ``predict``, ``state``,
``command`` with the torque), then a fresh estimator of the same experiment (built again: the same
start-up frames) receives the same calls outside the loop, timed (:func:`estimator_cost`). So the
per-tick cost includes every replay of a late frame, and nothing of the loop around it.
"""

from __future__ import annotations

import dataclasses as dc
import time
from collections.abc import Callable
from typing import Any

from visionsync.config import ExperimentConfig, LoopCameraConfig, replace_config
from visionsync.experiment.runner import simulate
from visionsync.experiment.setup import build_experiment
from visionsync.presets import load_preset
from visionsync.sensors.camera import CameraSensor

__all__ = ["bench_vision_loop", "vision_bench_config", "dynamics_loop_config", "estimator_cost",
           "estimator_bench_configs", "bench_estimators", "bench_optics", "OPTICS"]


def vision_bench_config(duration: float) -> ExperimentConfig:
    """The pot carry through the 60 Hz ``side`` camera (the camera position carried to the
    control time by the encoders, so the run completes with the thesis gains)."""
    cfg = load_preset("pot_carry_vision")
    return dc.replace(cfg, scene="pot_carry_vertical", duration=duration,
                      estimator=dc.replace(cfg.estimator, velocity="encoder"))


def dynamics_loop_config(duration: float) -> ExperimentConfig:
    """The pot carry closed through the 60 Hz ``side`` camera alone (``vision_only``), the dynamics
    filter, rendered frames, the lumped scene, thesis gains."""
    cfg = load_preset("pot_carry_vision")
    return dc.replace(
        cfg, scene="pot_carry_vertical", duration=duration, sensors=cfg.cameras,
        estimator=dc.replace(cfg.estimator, kind="dynamics", fallback="hold", base_bias=False),
        arms=tuple(dc.replace(a, base_error=(0.0, 0.0, 0.0)) for a in cfg.arms),
    )


class _CallLog:
    """An arm's estimator whose every call is logged (and passed on): the runner sees the
    estimator itself (its flags and channels through ``__getattr__``)."""

    def __init__(self, est: Any) -> None:
        self._est = est
        self.calls: list[tuple[int, Any, Any]] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self._est, name)

    def predict(self, t: float) -> None:
        self.calls.append((0, t, None))
        self._est.predict(t)

    def update(self, m: Any) -> None:
        self.calls.append((1, m, None))
        self._est.update(m)

    def state(self, t: float) -> Any:
        self.calls.append((2, t, None))
        return self._est.state(t)

    def command(self, t: float, tau: tuple[float, float]) -> None:
        self.calls.append((3, t, tau))
        self._est.command(t, tau)


def _replay(est: Any, calls: list[tuple[int, Any, Any]]) -> float:
    """The seconds ``est`` takes for ``calls`` (process time: the other processes of a loaded
    machine are not counted)."""
    noop: Callable[..., None] = lambda *a: None  # noqa: E731 - an estimator without an input
    fns: list[Callable[..., Any]] = [est.predict, est.update, est.state, getattr(est, "command", noop)]
    t0 = time.process_time()
    for kind, a, b in calls:
        if kind == 3:
            fns[3](a, b)
        else:
            fns[kind](a)
    return time.process_time() - t0


def estimator_cost(cfg: ExperimentConfig, repeats: int = 3) -> dict[str, Any]:
    """Per arm per control tick, what ``cfg``'s estimators cost [µs]: their calls of one run,
    replayed into fresh estimators (the fastest of ``repeats``)."""
    exp = build_experiment(cfg)
    try:
        logs = [_CallLog(a.estimator) for a in exp.arms]
        for a, log in zip(exp.arms, logs):
            a.estimator = log
        r = simulate(exp)
    finally:
        exp.close()
    ticks = r.info["ticks"] + 1
    best = float("inf")
    for _ in range(repeats):
        fresh = build_experiment(cfg)
        try:
            best = min(best, sum(_replay(a.estimator, log.calls) for a, log in zip(fresh.arms, logs)))
        finally:
            fresh.close()
    return {"sensors": "+".join(s.kind for s in cfg.sensors), "estimator": cfg.estimator.kind,
            "base_bias": cfg.estimator.base_bias, "status": r.status,
            "ticks": ticks, "arms": len(exp.arms), "calls": sum(len(x.calls) for x in logs),
            "us_per_arm_tick": 1e6 * best / (ticks * len(exp.arms))}


def estimator_bench_configs(duration: float) -> dict[str, ExperimentConfig]:
    """The estimators ``bench --vision`` times, on the lumped pot carry through the 60 Hz camera
    (one frame late) in the fast sensing mode (the measurements' values do not change the cost):
    the point filter as it closes the loop (``vision``, encoder-carried), the dynamics filter
    camera-only (``vision_only``) and with the encoders (``fused``, the right base 5 mm off)."""
    cfg = vision_bench_config(duration)
    point = dc.replace(cfg, sensors=cfg.replace_entries(LoopCameraConfig, sensing="fast"))
    dyn = dc.replace(point, estimator=dc.replace(point.estimator, kind="dynamics", velocity="filter"))
    zero = tuple(dc.replace(a, base_error=(0.0, 0.0, 0.0)) for a in cfg.arms)
    return {
        "point filter (vision, encoder-carried)": point,
        "dynamics filter (vision_only)": dc.replace(
            dyn, sensors=dyn.cameras, estimator=dc.replace(dyn.estimator, fallback="hold", base_bias=False),
            arms=zero),
        "dynamics filter (fused)": dc.replace(dyn, estimator=dc.replace(dyn.estimator, base_bias=True)),
    }


def bench_estimators(duration: float = 2.0, repeats: int = 3) -> dict[str, Any]:
    """:func:`estimator_cost` of each of :func:`estimator_bench_configs`."""
    return {name: estimator_cost(c, repeats) for name, c in estimator_bench_configs(duration).items()}


def bench_vision_loop(duration: float = 2.0, repeats: int = 2,
                      cfg: ExperimentConfig | None = None) -> dict[str, Any]:
    """Wall time of a camera-loop run against frames x (render + detect) + the encoder run + its
    estimators' replayed calls [s] (``cfg`` None: :func:`vision_bench_config`)."""
    cfg = vision_bench_config(duration) if cfg is None else dc.replace(cfg, duration=duration)
    joint = cfg.joint_sensor
    assert joint is not None, "the vision bench's config reads encoders"
    enc = dc.replace(cfg, sensors=(joint,), estimator=dc.replace(cfg.estimator, kind="passthrough",
                                                                 base_bias=False))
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
    est = estimator_cost(cfg, repeats=repeats)
    est_s = est["us_per_arm_tick"] * 1e-6 * est["ticks"] * est["arms"]
    floor = min(frames_s) + min(encoder) + est_s
    return {
        "duration_s": duration,
        "sensors": "+".join(s.kind for s in cfg.sensors),
        "estimator": cfg.estimator.kind,
        "frames": n_frames,
        "vision_run_s": min(loop),
        "frames_render_detect_s": min(frames_s),
        "per_frame_ms": 1e3 * min(frames_s) / max(n_frames, 1),
        "encoder_run_s": min(encoder),
        "estimator_s": est_s,
        "ratio": min(loop) / floor,
    }


#: The optics ``bench --vision`` compares: the loop cameras' before this option existed (the scenes'
#: 4x multisampling, no lens blur) and their default now.
OPTICS = {"multisample 4, no blur (before)": (4, 0.0), "multisample 0, blur 0.5 px (default)": (0, 0.5)}


def _frame_cost(cam: CameraSensor, exp: Any, states: Any, times: Any) -> tuple[float, list[float]]:
    """Seconds per frame of ``cam`` over the plant ``states`` (qpos rows) at ``times``, and the
    world error of every tracked arm point it measured [m]."""
    import mujoco
    import numpy as np

    plant, spent, errors = exp.scene, 0.0, []
    for qpos, t in zip(states, times):
        plant.data.qpos[:] = qpos
        mujoco.mj_forward(plant.model, plant.data)
        exp.view.refresh()
        t0 = time.perf_counter()
        meas = cam.sample(float(t), exp.view)
        spent += time.perf_counter() - t0
        for m in meas:
            if m.p is not None and m.point != "pot":
                truth = plant.data.site_xpos[cam.layout.by_point[m.point].point_site]
                errors.append(float(np.linalg.norm(np.array(m.p) - truth)))
    return spent / max(len(times), 1), errors


def bench_optics(frames: int = 120, repeats: int = 3) -> dict[str, Any]:
    """Per loop frame of the ``side`` camera (640x480), rendered and measured, and the detector's
    mean error of the tracked arm points, for each of :data:`OPTICS`, on the states of the
    true-state carry at the camera's frame times (the same frames for both, alternating, the
    fastest of ``repeats``) [ms, mm]; ``ratio``: the default's cost over the one before."""
    import numpy as np

    from visionsync.config import IdealSensorConfig
    from visionsync.experiment.runner import run_experiment

    cfg = dynamics_loop_config(frames / 60.0 + 0.05)
    cam_cfg = cfg.cameras[0]
    timing = dc.replace(cfg.timing, record_dt=cfg.timing.control_dt)
    ref = replace_config(cfg, sensors=(IdealSensorConfig(),), timing=timing,
                         estimator=dc.replace(cfg.estimator, kind="passthrough"))
    run = run_experiment(ref)
    rows = np.searchsorted(run.arrays["t"], np.arange(frames) / 60.0 - 1e-9)
    states, times = run.arrays["qpos"][rows], run.arrays["t"][rows]
    exp = build_experiment(ref)
    cams = {k: CameraSensor(dc.replace(cam_cfg, multisample=ms, blur=b), exp.view, scene=cfg.scene)
            for k, (ms, b) in OPTICS.items()}
    best, errors = dict.fromkeys(OPTICS, float("inf")), {}
    try:
        for _ in range(repeats):
            for label, cam in cams.items():
                per_frame, errors[label] = _frame_cost(cam, exp, states, times)
                best[label] = min(best[label], per_frame)
    finally:
        for cam in cams.values():
            cam.close()
        exp.close()
    before, now = (best[k] for k in OPTICS)
    return {"frames": len(rows), "per_frame_ms": {k: 1e3 * v for k, v in best.items()},
            "mean_error_mm": {k: 1e3 * float(np.mean(v)) for k, v in errors.items()}, "ratio": now / before}
