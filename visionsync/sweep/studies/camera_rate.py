"""Study: synchronization error against the camera's frame rate and its resolution.

The pot carry closed through the `side` camera (preset ``pot_carry_vision``, thesis gains) on the
lumped scene (``pot_carry_vertical``), the camera one frame late at every rate (latency = 1/rate).

* Rate line: 15–240 Hz (rates whose frame period is a whole number of the 1/6000 s physics steps)
  with the fast sensing mode, for ``fused`` (``estimator.base_bias``) and for ``vision`` with the
  encoders carrying the camera position (``estimator.velocity = "encoder"``).
* Resolution line: 320×240, 640×480, 1280×720 at 60 Hz with the rendered pipeline
  (``sensors.side.sensing = "rendered"``, the frames rendered and their markers detected), ``fused``.
* The dynamics-model filter (``estimator.kind = "dynamics"``): ``vision_only`` (the camera alone:
  ``sensors`` without the encoder) and ``fused``, over :data:`DYNAMICS_RATES`, rendered (as the camera
  loop's targets are measured).

The default size (10 rates × 2 variants + 3 resolutions + 5 rates × 2 dynamics lines, 2 seeds:
66 runs, 26 of them rendered) runs in about a quarter of an hour on two cores.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import FixedLocator, NullFormatter, ScalarFormatter

from visionsync.plots.run import save_figure
from visionsync.sweep.run import SweepResult
from visionsync.sweep.spec import SweepSpec
from visionsync.sweep.studies.analysis import curve, draw_curve, mm, select
from visionsync.sweep.studies.base import BIAS, SENSORS, Study, StudyReport, cameras_only, matches, study_spec

__all__ = ["STUDY", "spec", "report", "paragraph", "RATES", "RESOLUTIONS"]

METRIC = "max_abs_sync_error_m"
RATE, LAT, SENS, W, H = (
    "sensors.side.rate",
    "sensors.side.latency",
    "sensors.side.sensing",
    "sensors.side.width",
    "sensors.side.height",
)
VEL, EST = "estimator.velocity", "estimator.kind"
#: Frame rates [Hz] (each a whole number of physics steps per frame).
RATES = (15.0, 20.0, 30.0, 40.0, 60.0, 100.0, 120.0, 150.0, 200.0, 240.0)
#: Rendered resolutions (width, height) [px], at 60 Hz.
RESOLUTIONS = ((320, 240), (640, 480), (1280, 720))
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "fused": ("fused", {BIAS: True, VEL: "filter", EST: "kalman"}),
    "vision_encoder": ("vision, encoder-carried", {BIAS: False, VEL: "encoder", EST: "kalman"}),
}
#: The dynamics filter's lines (rendered).
DYNAMICS_VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "vision_only_dynamics": (
        "vision_only, dynamics filter",
        {SENSORS: cameras_only(), BIAS: False, VEL: "filter", EST: "dynamics", "estimator.fallback": "hold"},
    ),
    "fused_dynamics": ("fused, dynamics filter", {BIAS: True, VEL: "filter", EST: "dynamics"}),
}
#: ... over these rates [Hz] (a rendered run costs its frames: 240 Hz renders 1200 in 5 s).
DYNAMICS_RATES = (15.0, 30.0, 60.0, 120.0, 240.0)
SEEDS = 2
QUICK: dict[str, Any] = {
    "rates": (30.0, 120.0),
    "variants": ("fused",),
    "resolutions": ((320, 240),),
    "dynamics": ("vision_only_dynamics",),
    "dynamics_rates": (60.0,),
    "seeds": 1,
    "duration": 1.0,
}


def spec(quick: bool = False) -> SweepSpec:
    """The sweep: the rate line (fast sensing) per variant, then the resolution line (rendered)."""
    rates = QUICK["rates"] if quick else RATES
    variants = QUICK["variants"] if quick else tuple(VARIANTS)
    resolutions = QUICK["resolutions"] if quick else RESOLUTIONS
    cases: list[dict[str, Any]] = [
        {**VARIANTS[v][1], SENS: "fast", RATE: r, LAT: 1.0 / r, W: 640, H: 480}
        for v in variants
        for r in rates
    ]
    cases += [
        {**VARIANTS["fused"][1], SENS: "rendered", RATE: 60.0, LAT: 1.0 / 60.0, W: w, H: h}
        for w, h in resolutions
    ]
    dyn = QUICK["dynamics"] if quick else tuple(DYNAMICS_VARIANTS)
    cases += [_camera(DYNAMICS_VARIANTS[v][1], sensing="rendered", rate=r, latency=1.0 / r, width=640,
                      height=480)
              for v in dyn for r in (QUICK["dynamics_rates"] if quick else DYNAMICS_RATES)]
    fixed: dict[str, Any] = {"scene": "pot_carry_vertical"}
    if quick:
        fixed["duration"] = QUICK["duration"]
    return study_spec(
        "camera_rate",
        quick,
        description="max sync error vs camera rate (fast sensing) and resolution (rendered)",
        base="pot_carry_vision",
        seeds=QUICK["seeds"] if quick else SEEDS,
        metrics=[METRIC],
        fixed=fixed,
        cases=cases,
    )


def _camera(keys: dict[str, Any], **camera: Any) -> dict[str, Any]:
    """A case: ``keys`` with the camera's options, inside the sensor list when the case gives it whole
    (``vision_only``), else as the camera's own keys."""
    if SENSORS in keys:
        return {**keys, SENSORS: [{**c, **camera} for c in keys[SENSORS]]}
    return {**keys, **{f"sensors.side.{k}": v for k, v in camera.items()}}


def _clean(a: Any) -> list[float | None]:
    return [None if not math.isfinite(v) else float(v) for v in a]


def report(result: SweepResult, folder: Path) -> StudyReport:
    """Figure, findings and the paragraph of the camera-rate study."""
    rows = result.ordered_rows()
    folder.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(10.0, 4.2), layout="constrained")
    a1, a2 = fig.subplots(1, 2)
    rate_lines: dict[str, dict[str, Any]] = {}
    lines = [(name, label, keys, "fast") for name, (label, keys) in VARIANTS.items()]
    lines += [(name, label, keys, "rendered") for name, (label, keys) in DYNAMICS_VARIANTS.items()]
    for n, (name, label, keys, sensing) in enumerate(lines):
        rs = [r for r in select(rows, **{SENS.replace(".", "__"): sensing}) if matches(r["params"], keys)]
        if not rs:
            continue
        c = curve(rs, RATE, METRIC)
        draw_curve(a1, c, color=f"C{n}", label=label)
        rate_lines[name] = {
            "label": label,
            "sensing": sensing,
            "rates_hz": c.x.tolist(),
            "max_sync_error_m": _clean(c.mean),
            "min_m": _clean(c.lo),
            "max_m": _clean(c.hi),
            "stopped": c.bad.tolist(),
        }
    a1.set_xscale("log")
    a1.xaxis.set_major_locator(FixedLocator([15, 30, 60, 120, 240]))
    a1.xaxis.set_major_formatter(ScalarFormatter())
    a1.xaxis.set_minor_formatter(NullFormatter())
    a1.set_xlabel("camera rate [Hz] (latency one frame)")
    a1.set_ylabel("max |sync error| [mm]")
    a1.set_title("fast sensing (point filters), rendered (dynamics filter)", fontsize=9)
    a1.grid(True, which="both", alpha=0.3)
    a1.legend(fontsize=7)
    rend = select(rows, **{SENS.replace(".", "__"): "rendered"}, estimator__kind="kalman")
    c = curve(rend, lambda r: float(r["params"][W]) * float(r["params"][H]), METRIC)
    res_by_px = {w * h: (w, h) for r in rend for w, h in [(int(r["params"][W]), int(r["params"][H]))]}
    res_line = {
        "resolutions": [list(res_by_px[int(round(px))]) for px in c.x],
        "max_sync_error_m": _clean(c.mean),
        "min_m": _clean(c.lo),
        "max_m": _clean(c.hi),
        "stopped": c.bad.tolist(),
        "wall_s": [
            float(
                np.mean(
                    [
                        r.get("wall_s", math.nan)
                        for r in rend
                        if int(r["params"][W]) * int(r["params"][H]) == int(round(px))
                    ]
                )
            )
            for px in c.x
        ],
    }
    labels = [f"{w}x{h}" for w, h in res_line["resolutions"]]
    a2.plot(range(len(labels)), c.mean * 1e3, "o-", color="C2", label="fused, rendered, 60 Hz")
    a2.set_xticks(range(len(labels)), labels)
    a2.set_xlabel("resolution [px]")
    a2.set_title("rendered pipeline, 60 Hz", fontsize=9)
    a2.grid(True, alpha=0.3)
    a2.legend(fontsize=7)
    fig.suptitle("pot carry through the side camera: max sync error vs rate and resolution", fontsize=9)
    fig_path = save_figure(fig, folder / "camera_rate.png")
    findings = {
        "metric": METRIC,
        "seeds": len(result.spec.seeds),
        "rate_lines": rate_lines,
        "resolution_line": res_line,
        "cases": len(result.cases),
        "counts": result.counts,
    }
    return StudyReport(findings, paragraph(findings), [fig_path])


def paragraph(f: dict[str, Any]) -> str:
    """The study's section text, every number from ``f``."""
    n = f["seeds"]
    out = [
        "The pot carry through the `side` camera on the lumped scene with the thesis's gains, the camera "
        f"one frame late at every rate; max synchronization error, mean over {n} seed{'s' if n != 1 else ''}."
    ]
    for line in f["rate_lines"].values():
        pts = [
            f"{mm(v)} at {r:g} Hz" if not bad else f"stops at {r:g} Hz"
            for r, v, bad in zip(line["rates_hz"], line["max_sync_error_m"], line["stopped"])
        ]
        if pts:
            sensing = "Rendered" if line.get("sensing") == "rendered" else "Fast sensing"
            out.append(f"{sensing}, {line['label']}: " + ", ".join(pts) + ".")
    rl = f["resolution_line"]
    if rl["resolutions"]:
        out.append(
            "Rendered pipeline, fused, 60 Hz: "
            + ", ".join(
                (f"{mm(v)} at {w}×{h}" if not bad else f"stops at {w}×{h}")
                + (f" ({t:.0f} s a run)" if t is not None and math.isfinite(t) else "")
                for (w, h), v, bad, t in zip(
                    rl["resolutions"], rl["max_sync_error_m"], rl["stopped"], rl["wall_s"]
                )
            )
            + "."
        )
    if any(line.get("sensing") == "rendered" for line in f["rate_lines"].values()):
        out.append("The dynamics filter's lines run on rendered frames, as the camera loop's targets; the "
                   "fast sensing mode's agreement with rendering is measured by `visionsync validate-fast`.")
    return " ".join(out)


STUDY = Study(
    name="camera_rate",
    title="Synchronization vs camera rate and resolution",
    summary="pot carry through the side camera: max sync error vs rate 15-240 Hz (fast sensing; fused and "
    "encoder-carried vision; rendered: the dynamics filter camera-only and fused) and vs resolution "
    "320x240-1280x720 (rendered, 60 Hz)",
    spec=spec,
    report=report,
)
