"""The camera loop's targets, measured: every case run, its metrics written as JSON.

    .venv/bin/python scripts/camera_targets.py --out results/camera_targets.json [--workers 2]

Each case is the ``pot_carry_vision`` preset (the case study's vertical plane, thesis gains,
the ``side`` camera 640x480 at 60 Hz one frame late, the right base hand-measured 5 mm off)
with the changes listed in :func:`cases`, run with and without synchronization. The numbers in
docs/camera_loop.md come from this script's output. The ``dyn_`` cases are the dynamics-model
filter's (``estimator.kind = "dynamics"``), on rendered frames like every case here.
"""

from __future__ import annotations

import argparse
import dataclasses as dc
import json
import sys
import time
from pathlib import Path
from typing import Any

from visionsync.config import ExperimentConfig, LoopCameraConfig
from visionsync.presets import load_preset

LUMPED = "pot_carry_vertical"  # the case study's scene (the pot's centre is the grasp points' mean)
COUPLED = "pot_carry_coupled_vertical"  # the pot a body welded to both grippers
#: Gains for a 60 Hz camera, from the delay margin (docs/camera_loop.md, "Gains for a 60 Hz camera").
SLOW = {"lam": (10.0, 10.0), "k_d": (80.0, 80.0), "k_eps": (2.0, 2.0), "beta": (5.0, 5.0)}
SIDE_HIGH = {"name": "side_high"}


def _with(
    cfg: ExperimentConfig,
    *,
    mode: str | None = None,
    scene: str | None = None,
    cam: dict[str, Any] | None = None,
    est: dict[str, Any] | None = None,
    gains: dict[str, Any] | None = None,
    robust: dict[str, Any] | None = None,
    extra_camera: dict[str, Any] | None = None,
    occluder: dict[str, Any] | None = None,
    base_error: bool = True,
    adaptation: dict[str, Any] | None = None,
) -> ExperimentConfig:
    from visionsync.config import OccluderConfig, config_feedback, replace_config

    if scene:
        cfg = dc.replace(cfg, scene=scene)
    if mode:
        kind = "kalman" if mode in ("vision", "vision_only", "fused") else "passthrough"
        cfg = replace_config(
            cfg,
            feedback=dc.replace(config_feedback(cfg), kind=mode),
            estimator=dc.replace(
                cfg.estimator, kind=kind, fallback="hold" if mode == "vision_only" else "encoder"
            ),
        )
    if est:
        cfg = dc.replace(cfg, estimator=dc.replace(cfg.estimator, **est))
    if cam:
        cfg = replace_config(cfg, cameras=tuple(dc.replace(c, **cam) for c in cfg.cameras))
    if extra_camera:
        first = cfg.cameras[0]
        cfg = replace_config(
            cfg, cameras=(*cfg.cameras, LoopCameraConfig(**{**dc.asdict(first), **extra_camera}))
        )
    if gains:
        c = cfg.controller
        cfg = dc.replace(
            cfg,
            controller=dc.replace(
                c,
                lam=gains["lam"],
                k_d=gains["k_d"],
                coupling=dc.replace(c.coupling, k_eps=gains["k_eps"], beta=gains["beta"]),
            ),
        )
    if robust:
        cfg = dc.replace(
            cfg, controller=dc.replace(cfg.controller, robust=dc.replace(cfg.controller.robust, **robust))
        )
    if adaptation:
        c = cfg.controller
        cfg = dc.replace(cfg, controller=dc.replace(c, adaptation=dc.replace(c.adaptation, **adaptation)))
    if occluder:
        cfg = dc.replace(cfg, occluder=OccluderConfig(**occluder))
    if not base_error:
        cfg = dc.replace(cfg, arms=tuple(dc.replace(a, base_error=(0.0, 0.0, 0.0)) for a in cfg.arms))
    return cfg


DYN = {"kind": "dynamics"}


def dynamics_cases(b: ExperimentConfig) -> dict[str, ExperimentConfig]:
    """The dynamics filter's targets: camera only (``vision_only``) on both pot scenes, a model 10 %
    heavy, 33 ms of latency, the 240 Hz / 4 ms camera; ``fused`` with the right base 5 mm off; and
    at 33 ms with 8 grey levels of pixel noise, five seeds."""
    lumped = dict(scene=LUMPED)
    fast_cam = {"rate": 240.0, "latency": 0.004}
    return {
        "dyn_vision_only_60hz": _with(b, mode="vision_only", est=DYN, base_error=False, **lumped),
        "dyn_vision_only_60hz_model_error_0.1": _with(
            b, mode="vision_only", est={**DYN, "model_error": 0.1}, base_error=False, **lumped
        ),
        "dyn_vision_only_60hz_33ms": _with(
            b, mode="vision_only", est=DYN, cam={"latency": 0.033}, base_error=False, **lumped
        ),
        "dyn_vision_only_coupled": _with(b, mode="vision_only", est=DYN, base_error=False),
        "dyn_fused_coupled": _with(b, mode="fused", est=DYN),
        "dyn_vision_only_240hz": _with(
            b, mode="vision_only", est=DYN, cam=fast_cam, base_error=False, **lumped
        ),
        "dyn_vision_240hz": _with(b, mode="vision", est=DYN, cam=fast_cam, base_error=False, **lumped),
    } | {  # the outliers of 8 grey levels of pixel noise at 33 ms, five seeds (the seed draws the noise)
        f"dyn_vision_only_33ms_noise8_seed{s}": dc.replace(_with(
            b, mode="vision_only", est=DYN, cam={"latency": 0.033, "pixel_noise": 8.0}, base_error=False,
            **lumped), seed=s)
        for s in range(5)
    }


def cases() -> dict[str, ExperimentConfig]:
    """Every case of the targets, by name."""
    b = load_preset("pot_carry_vision")
    lumped = dict(scene=LUMPED)
    return dynamics_cases(b) | {
        "encoder": _with(b, mode="encoder", **lumped),
        "encoder_coupled": _with(b, mode="encoder"),
        "vision_60hz_thesis": _with(b, mode="vision", **lumped),
        "vision_60hz_slow_gains": _with(b, mode="vision", gains=SLOW, **lumped),
        "vision_60hz_thesis_encoder_carry": _with(b, mode="vision", est={"velocity": "encoder"}, **lumped),
        "vision_240hz_thesis": _with(b, mode="vision", cam={"rate": 240.0, "latency": 0.004}, **lumped),
        "vision_240hz_thesis_encoder_carry": _with(
            b, mode="vision", cam={"rate": 240.0, "latency": 0.004}, est={"velocity": "encoder"}, **lumped
        ),
        "fused_60hz_33ms": _with(b, mode="fused", cam={"latency": 0.033}, **lumped),
        "fused_60hz_33ms_coupled": _with(b, mode="fused", cam={"latency": 0.033}),
        "vision_60hz_beta10": _with(
            b, mode="vision", gains={**SLOW, "beta": (10.0, 10.0), "k_eps": (5.0, 5.0)}, **lumped
        ),
        "vision_60hz_beta3": _with(
            b, mode="vision", gains={**SLOW, "beta": (3.0, 3.0), "k_eps": (1.0, 1.0)}, **lumped
        ),
        "velocity_kalman_q0.01": _with(b, mode="vision", gains=SLOW, est={"q": 0.01}, **lumped),
        "velocity_kalman_q0.001": _with(b, mode="vision", gains=SLOW, est={"q": 0.001}, **lumped),
        "velocity_kalman_q0.003": _with(b, mode="vision", gains=SLOW, est={"q": 0.003}, **lumped),
        "velocity_kalman_q0.1": _with(b, mode="vision", gains=SLOW, est={"q": 0.1}, **lumped),
        "chatter_saturation_phi0.5": _with(
            b,
            mode="vision",
            est={"velocity": "encoder"},
            robust={"kind": "saturation", "k": (20.0, 20.0), "phi": (0.5, 0.5)},
            cam={"pixel_noise": 8.0},
            **lumped,
        ),
        "velocity_kalman": _with(b, mode="vision", gains=SLOW, **lumped),
        "velocity_finite_difference": _with(
            b, mode="vision", gains=SLOW, est={"kind": "finite_difference"}, **lumped
        ),
        "chatter_sign": _with(
            b,
            mode="vision",
            est={"velocity": "encoder"},
            robust={"kind": "sign", "k": (20.0, 20.0)},
            cam={"pixel_noise": 8.0},
            **lumped,
        ),
        "chatter_saturation": _with(
            b,
            mode="vision",
            est={"velocity": "encoder"},
            robust={"kind": "saturation", "k": (20.0, 20.0), "phi": (0.2, 0.2)},
            cam={"pixel_noise": 8.0},
            **lumped,
        ),
        "drift_clean": _with(b, mode="vision", est={"velocity": "encoder"}, **lumped),
        "drift_noisy": _with(
            b, mode="vision", est={"velocity": "encoder"}, cam={"pixel_noise": 8.0}, **lumped
        ),
        "drift_noisy_dead_zone": _with(
            b,
            mode="vision",
            est={"velocity": "encoder"},
            cam={"pixel_noise": 8.0},
            adaptation={"dead_zone": 0.05},
            **lumped,
        ),
        "occlusion_one_camera": _with(
            b,
            mode="vision",
            est={"velocity": "encoder", "max_coast": 0.25},
            occluder={"camera": "side", "start": 2.0, "duration": 0.5},
            **lumped,
        ),
        "occlusion_two_cameras": _with(
            b,
            mode="vision",
            est={"velocity": "encoder"},
            extra_camera=SIDE_HIGH,
            occluder={"camera": "side", "start": 2.0, "duration": 0.5},
            **lumped,
        ),
    }


def _run(item: tuple[str, str, ExperimentConfig]) -> tuple[str, str, dict[str, Any]]:
    from visionsync.experiment.runner import run_experiment
    from visionsync.experiment.store import result_metrics

    name, sync, cfg = item
    t0 = time.perf_counter()
    r = run_experiment(cfg)
    m = result_metrics(r)
    keep = {
        k: v
        for k, v in m.items()
        if k.startswith(
            (
                "max_abs_sync",
                "rms_sync",
                "max_abs_object",
                "max_abs_internal",
                "rms_velocity",
                "chatter",
                "rms_tracking",
                "max_abs_tracking",
                "grasp",
                "frames_lost",
                "theta_hat",
                "s_zero",
                "peak_torque",
            )
        )
    }
    for P in ("left", "right"):  # the dynamics filter's bias estimate at the end (fused)
        if f"{P}/b_est" in r.arrays and len(r.arrays[f"{P}/b_est"]):
            keep[f"bias_est_{P}_m"] = [float(v) for v in r.arrays[f"{P}/b_est"][-1]]
    return name, sync, {"status": r.status, "message": r.message, "wall_s": time.perf_counter() - t0, **keep}


def _is_targets(path: Path) -> str | None:
    """Whether ``path`` is a file this script wrote (a JSON object of cases, each with its sync and
    nosync runs), which it may replace; why not, otherwise."""
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
    except (OSError, ValueError):
        return "it is not JSON"
    runs = {"sync", "nosync"}
    if not isinstance(doc, dict) or not all(isinstance(v, dict) and set(v) <= runs for v in doc.values()):
        return "it is not a file of this script's cases"
    return None


def main() -> int:
    from visionsync.atomic import OutputTarget, atomic_files, to_json
    from visionsync.commands.args import add_workers
    from visionsync.errors import ConfigError
    from visionsync.signals import worker_pool

    p = argparse.ArgumentParser(prog="camera_targets.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, required=True, metavar="FILE",
                   help="the JSON file written (one this script wrote is replaced; nothing else is)")
    add_workers(p)
    p.add_argument("--only", nargs="*", metavar="CASE", help="run only these cases")
    a = p.parse_args()
    known = cases()
    unknown = [n for n in a.only or () if n not in known]
    if unknown:
        raise ConfigError(f"--only {unknown[0]!r}: no such case; cases: {', '.join(known)}")
    target = OutputTarget(a.out, "file", force=True, label="--out", ours=_is_targets).check()  # first

    items = []
    for name, cfg in known.items():
        if a.only and name not in a.only:
            continue
        items.append((name, "sync", cfg))
        if not name.startswith(("velocity", "chatter", "occlusion", "drift")):
            nosync = dc.replace(
                cfg,
                controller=dc.replace(
                    cfg.controller, coupling=dc.replace(cfg.controller.coupling, kind="none")
                ),
            )
            items.append((name, "nosync", nosync))
    out: dict[str, dict[str, Any]] = {}
    with worker_pool(a.workers) as pool:
        for name, sync, res in pool.map(_run, items):
            out.setdefault(name, {})[sync] = res
            print(
                name,
                sync,
                res["status"],
                f"{res.get('max_abs_sync_error_m', float('nan')) * 1e3:.3f} mm",
                f"{res['wall_s']:.1f} s",
                file=sys.stderr,
            )
    with atomic_files([target]) as (tmp,):
        tmp.write_text(json.dumps(to_json(out), indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    from visionsync.cli import run_script

    run_script("camera_targets.py", main)
