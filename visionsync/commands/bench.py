"""``visionsync bench``: speed ratios measured side by side in one run."""

from __future__ import annotations

import argparse
import json

from visionsync.commands.args import count
from visionsync.inputs import MAX_CASES, MAX_REPEATS, MAX_TICKS


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("bench", help="benchmark the control loop on both hot paths against bare mj_step "
                       "(and reproduce, sweeps, the camera loop)")
    p.add_argument("--ticks", type=count(1, MAX_TICKS), default=5000,
                   help=f"control ticks per repeat, 1..{MAX_TICKS:,}")
    p.add_argument("--repeats", type=count(1, MAX_REPEATS), default=3,
                   help=f"repeats, 1..{MAX_REPEATS:,} (the fastest is reported)")
    p.add_argument("--reproduce", action="store_true",
                   help="also time `visionsync reproduce --workers 1 --no-figures` on the Python and the "
                   "compiled hot path, side by side")
    p.add_argument("--sweep", action="store_true",
                   help="also measure sweep cases per minute on 2 workers against 1 "
                   "(ends with 'speed-up X.XX')")
    p.add_argument("--sweep-cases", type=count(4, MAX_CASES), default=80,
                   help="encoder cases per pool with --sweep (>= 4, default 80; fast-sensing cases: half "
                   "as many, each ~5x longer)")
    p.add_argument("--vision", action="store_true",
                   help="also time a camera-loop run against its frames (render + detect) + the encoder run")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from visionsync.experiment.bench import bench_control_loop
    from visionsync.reproduction.bench import bench_reproduce
    from visionsync.sweep.bench import bench_sweep

    report = {
        "control_loop": bench_control_loop(args.ticks, args.repeats),
        "control_loop_fine_physics": bench_control_loop(args.ticks, args.repeats, physics_dt=1e-4),
    }
    if args.reproduce:
        report["reproduce"] = bench_reproduce(workers=1)
    if args.sweep:
        report["sweep"] = {
            "encoder": bench_sweep(args.sweep_cases, repeats=1, kind="encoder"),
            "fast": bench_sweep(max(4, args.sweep_cases // 2), repeats=1, kind="fast"),
        }
    if args.vision:
        from visionsync.experiment.vision_bench import (
            bench_estimators,
            bench_optics,
            bench_vision_loop,
            dynamics_loop_config,
        )

        report["optics"] = bench_optics()
        report["vision_loop"] = bench_vision_loop()
        report["dynamics_loop"] = bench_vision_loop(cfg=dynamics_loop_config(2.0))
        report["estimators"] = bench_estimators()
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    for key in ("control_loop", "control_loop_fine_physics"):
        c = report[key]
        print(
            f"control loop ({c['scene']}, {c['sensors']} feedback, {c['control_hz']:.0f} Hz control, "
            f"physics step {c['physics_dt_s'] * 1e3:g} ms, {c['ticks']} ticks, fastest of {args.repeats}):"
        )
        rtf = c["real_time_factor"]
        print(f"  closed loop, Python hot path    {c['loop_us_per_tick']:8.2f} us/tick   "
              f"({rtf:.0f}x real time)")
        if c["compiled_us_per_tick"] is not None:
            print(f"  closed loop, compiled hot path  {c['compiled_us_per_tick']:8.2f} us/tick   "
                  f"({c['compiled_real_time_factor']:.0f}x real time)")
        print(f"  bare mj_step loop (Python)      {c['bare_mj_step_us_per_tick']:8.2f} us/tick   "
              "(same simulated time)")
        if c["bare_mj_step_from_c_us_per_tick"] is not None:
            print(f"  bare mj_step loop (C)           {c['bare_mj_step_from_c_us_per_tick']:8.2f} us/tick")
        print(f"  ratio, Python hot path          {c['ratio']:8.2f}")
        if c["compiled_ratio"] is not None:
            print(f"  ratio, compiled hot path        {c['compiled_ratio']:8.2f}   (target <= 3)")
        else:
            print(f"  compiled hot path: not available ({c['compiled_missing']})")
    if "reproduce" in report:
        r = report["reproduce"]
        print(f"reproduce --workers {r['workers']} --no-figures, fastest of {r['repeats']}:")
        print(f"  Python hot path    {r['python_s']:7.1f} s")
        if "compiled_s" in r:
            print(f"  compiled hot path  {r['compiled_s']:7.1f} s")
            print(f"  speed-up           {r['speedup']:7.2f}   (target >= 2)")
            print(f"  largest relative difference of the {r['numbers']} summary numbers between the paths: "
                  f"{r['largest_relative_difference']:.3g} (tolerance {r['tolerance']:g})")
        else:
            print(f"  compiled hot path: not available ({r['compiled_missing']})")
    if "optics" in report:
        o = report["optics"]
        print(f"loop frame of the side camera (640x480, rendered and measured, {o['frames']} frames of the "
              "carry, fastest of 3, alternating):")
        for label, ms in o["per_frame_ms"].items():
            print(f"  {label:<38s} {ms:6.2f} ms per frame   mean point error "
                  f"{o['mean_error_mm'][label]:.4f} mm")
        print(f"  ratio                                  {o['ratio']:6.2f}   (target <= 0.4)")
    for key, what in (("vision_loop", "vision, encoder-carried, point filter"),
                      ("dynamics_loop", "vision_only, dynamics filter")):
        if key not in report:
            continue
        v = report[key]
        print(f"camera loop ({what}; pot carry, side camera 60 Hz, {v['duration_s']:g} s, "
              f"{v['frames']} frames):")
        print(f"  camera-loop run                  {v['vision_run_s']:7.2f} s")
        print(f"  frames x (render + detect)       {v['frames_render_detect_s']:7.2f} s   "
              f"({v['per_frame_ms']:.1f} ms per frame)")
        print(f"  encoder run of the same task     {v['encoder_run_s']:7.2f} s")
        print(f"  its estimators' calls, replayed  {v['estimator_s']:7.2f} s")
        print(f"  ratio                            {v['ratio']:7.2f}   (target <= 1.15)")
    if "estimators" in report:
        print("estimator cost per arm per control tick (1 kHz), its calls of a run replayed, late frames' "
              "re-filtering included (process time):")
        for name, e in report["estimators"].items():
            print(f"  {name:<40s} {e['us_per_arm_tick']:7.1f} us   ({e['ticks']} ticks, {e['status']})")
        print("  (target for the dynamics filter: <= 50 us)")
    if "sweep" in report:
        label = {"encoder": "encoder", "fast": "fast-sensing camera"}
        for kind, s in report["sweep"].items():
            print(f"sweep ({label[kind]} cases, local spawn pool, {s['cases']} cases per pool, {s['cpus']} "
                  f"CPUs, load average {s['load_before']:.1f} before):")
            for w, r in s["pools"].items():
                print(f"  {w} worker{'s' if w != '1' else ' '}  {r['cases_per_min']:7.1f} cases/min end to "
                      f"end ({r['wall_s']:.1f} s, {r['startup_s']:.1f} s to the first case)   "
                      f"{r['steady_cases_per_min']:7.1f} cases/min steady   {r['cpus_used']:.2f} CPUs used   "
                      f"{r['tasks']} tasks (up to {r['largest_batch']} cases each)")
            print(f"  end to end (start-up included): speed-up {s['speedup']['2']:.2f}")
            print(f"  steady (after every worker's first case): speed-up {s['steady_speedup']['2']:.2f}")
            got = s["pools"]["2"]["cpus_used"]
            if got < 1.6:
                print(f"  note: the 2-worker pool got {got:.2f} CPUs (other processes were running): its "
                      "speed-up is bounded by that, not by the pool")
        steady = {k: s["steady_speedup"]["2"] for k, s in report["sweep"].items()}
        print("steady speed-up of 2 workers against 1, the smaller of "
              + " and ".join(f"{label[k]} {v:.2f}" for k, v in steady.items()) + " (target >= 1.8 for both):")
        print(f"speed-up {min(steady.values()):.2f}")
    return 0
