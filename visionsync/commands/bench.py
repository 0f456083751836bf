"""``visionsync bench``: speed ratios measured side by side in one run."""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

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


class Row(NamedTuple):
    """A line of a bench section: ``label`` in the section's label column, the section's number
    ``key`` in format ``spec``, then ``tail`` (``label`` and ``tail`` are templates over the
    section's numbers). A row whose number is missing is left out, or replaced by ``otherwise``."""

    label: str
    key: str
    spec: str
    tail: str = ""
    otherwise: str | None = None


# Each section of the text: its head line and its rows, templates over the section's numbers.

#: In place of a compiled number when the compiled hot path is not built.
NOT_COMPILED = "compiled hot path: not available ({compiled_missing})"
CONTROL_HEAD = (
    "control loop ({scene}, {sensors} feedback, {control_hz:.0f} Hz control, physics step {physics_ms:g} ms, "
    "{ticks} ticks, fastest of {repeats}):"
)
CONTROL_ROWS = (
    Row("closed loop, Python hot path", "loop_us_per_tick", "8.2f",
        " us/tick   ({real_time_factor:.0f}x real time)"),
    Row("closed loop, compiled hot path", "compiled_us_per_tick", "8.2f",
        " us/tick   ({compiled_real_time_factor:.0f}x real time)"),
    Row("bare mj_step loop (Python)", "bare_mj_step_us_per_tick", "8.2f", " us/tick   (same simulated time)"),
    Row("bare mj_step loop (C)", "bare_mj_step_from_c_us_per_tick", "8.2f", " us/tick"),
    Row("ratio, Python hot path", "ratio", "8.2f"),
    Row("ratio, compiled hot path", "compiled_ratio", "8.2f", "   (target <= 3)", otherwise=NOT_COMPILED),
)
REPRODUCE_HEAD = "reproduce --workers {workers} --no-figures, fastest of {repeats}:"
REPRODUCE_ROWS = (
    Row("Python hot path", "python_s", "7.1f", " s"),
    Row("compiled hot path", "compiled_s", "7.1f", " s", otherwise=NOT_COMPILED),
    Row("speed-up", "speedup", "7.2f", "   (target >= 2)"),
    Row("largest relative difference of the {numbers} summary numbers between the paths:",
        "largest_relative_difference", ".3g", " (tolerance {tolerance:g})"),
)
OPTICS_HEAD = (
    "loop frame of the side camera (640x480, rendered and measured, {frames} frames of the carry, fastest "
    "of 3, alternating):"
)
#: One row per optics setting, then the ratio.
OPTICS_ROW = Row("{label}", "ms", "6.2f", " ms per frame   mean point error {error_mm:.4f} mm")
OPTICS_ROWS = (Row("ratio", "ratio", "6.2f", "   (target <= 0.4)"),)
#: The camera loops: report key -> what runs.
CAMERA_LOOPS = {"vision_loop": "vision, encoder-carried, point filter",
                "dynamics_loop": "vision_only, dynamics filter"}
CAMERA_HEAD = "camera loop ({what}; pot carry, side camera 60 Hz, {duration_s:g} s, {frames} frames):"
CAMERA_ROWS = (
    Row("camera-loop run", "vision_run_s", "7.2f", " s"),
    Row("frames x (render + detect)", "frames_render_detect_s", "7.2f",
        " s   ({per_frame_ms:.1f} ms per frame)"),
    Row("encoder run of the same task", "encoder_run_s", "7.2f", " s"),
    Row("its estimators' calls, replayed", "estimator_s", "7.2f", " s"),
    Row("ratio", "ratio", "7.2f", "   (target <= 1.15)"),
)
ESTIMATORS_HEAD = (
    "estimator cost per arm per control tick (1 kHz), its calls of a run replayed, late frames' "
    "re-filtering included (process time):"
)
ESTIMATOR_ROW = Row("{name}", "us_per_arm_tick", "7.1f", " us   ({ticks} ticks, {status})")
ESTIMATORS_TARGET = "  (target for the dynamics filter: <= 50 us)"
#: The sweep benchmark's case families: kind -> label.
SWEEP_KINDS = {"encoder": "encoder", "fast": "fast-sensing camera"}
SWEEP_HEAD = (
    "sweep ({what} cases, local spawn pool, {cases} cases per pool, {cpus} CPUs, load average "
    "{load_before:.1f} before):"
)
POOL_ROW = Row(
    "{pool}", "cases_per_min", "7.1f",
    " cases/min end to end ({wall_s:.1f} s, {startup_s:.1f} s to the first case)   "
    "{steady_cases_per_min:7.1f} cases/min steady   {cpus_used:.2f} CPUs used   {tasks} tasks (up to "
    "{largest_batch} cases each)",
)
SPEEDUP_ROWS = (
    Row("end to end (start-up included): speed-up", "speedup", ".2f"),
    Row("steady (after every worker's first case): speed-up", "steady_speedup", ".2f"),
    Row("note: the 2-worker pool got", "starved", ".2f",
        " CPUs (other processes were running): its speed-up is bounded by that, not by the pool"),
)
SWEEP_TARGET = "steady speed-up of 2 workers against 1, the smaller of {smaller} (target >= 1.8 for both):"
#: Below this many CPUs the 2-worker pool's speed-up is bounded by the CPUs it got.
STARVED_CPUS = 1.6


def render(width: int, table: Sequence[Row], numbers: Mapping[str, Any]) -> list[str]:
    """The lines of ``table`` over ``numbers``, each label padded to ``width`` and one space."""
    out = []
    for r in table:
        if numbers.get(r.key) is not None:
            out.append(f"  {r.label.format_map(numbers):<{width}} {numbers[r.key]:{r.spec}}"
                       + r.tail.format_map(numbers))
        elif r.otherwise is not None:
            out.append("  " + r.otherwise.format_map(numbers))
    return out


def section(head: str, width: int, table: Sequence[Row], numbers: Mapping[str, Any]) -> list[str]:
    """A bench section: its ``head`` line (a template over ``numbers``), then :func:`render`."""
    return [head.format_map(numbers), *render(width, table, numbers)]


def _optics(o: Mapping[str, Any]) -> list[str]:
    frames = [x for k, ms in o["per_frame_ms"].items()
              for x in render(38, (OPTICS_ROW,), {"label": k, "ms": ms, "error_mm": o["mean_error_mm"][k]})]
    return [OPTICS_HEAD.format_map(o), *frames, *render(38, OPTICS_ROWS, o)]


def _estimators(e: Mapping[str, Mapping[str, Any]]) -> list[str]:
    lines = [x for name, v in e.items() for x in render(40, (ESTIMATOR_ROW,), {**v, "name": name})]
    return [ESTIMATORS_HEAD, *lines, ESTIMATORS_TARGET]


def _sweep(sweeps: Mapping[str, Mapping[str, Any]]) -> list[str]:
    out = []
    for kind, s in sweeps.items():
        out.append(SWEEP_HEAD.format_map({**s, "what": SWEEP_KINDS[kind]}))
        for w, pool in s["pools"].items():
            out += render(10, (POOL_ROW,), {**pool, "pool": f"{w} worker{'s' if w != '1' else ''}"})
        got = s["pools"]["2"]["cpus_used"]
        speedups = {"speedup": s["speedup"]["2"], "steady_speedup": s["steady_speedup"]["2"],
                    "starved": got if got < STARVED_CPUS else None}
        out += render(0, SPEEDUP_ROWS, speedups)
    steady = {k: s["steady_speedup"]["2"] for k, s in sweeps.items()}
    smaller = " and ".join(f"{SWEEP_KINDS[k]} {v:.2f}" for k, v in steady.items())
    return out + [SWEEP_TARGET.format(smaller=smaller), f"speed-up {min(steady.values()):.2f}"]


def text(report: Mapping[str, Any], repeats: int) -> list[str]:
    """The lines ``visionsync bench`` prints for ``report`` (its ``--json`` document)."""
    out = []
    for key in ("control_loop", "control_loop_fine_physics"):
        c = report[key]
        out += section(CONTROL_HEAD, 31, CONTROL_ROWS, {**c, "physics_ms": c["physics_dt_s"] * 1e3,
                                                        "repeats": repeats})
    if "reproduce" in report:
        out += section(REPRODUCE_HEAD, 18, REPRODUCE_ROWS, report["reproduce"])
    if "optics" in report:
        out += _optics(report["optics"])
    for key, what in CAMERA_LOOPS.items():
        if key in report:
            out += section(CAMERA_HEAD, 32, CAMERA_ROWS, {**report[key], "what": what})
    if "estimators" in report:
        out += _estimators(report["estimators"])
    if "sweep" in report:
        out += _sweep(report["sweep"])
    return out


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
    print(json.dumps(report, indent=2) if args.json else "\n".join(text(report, args.repeats)))
    return 0
