"""Study: synchronization error against the camera's latency, with and without its compensation.

The pot carry closed through the `side` camera (preset ``pot_carry_vision``, 60 Hz) on the lumped
scene (``pot_carry_vertical``) with the fast sensing mode (``sensors.side.sensing = "fast"``: the
analytic camera with the errors of the camera's measured model, validated line by line against the
rendered pipeline by ``visionsync validate-fast``). The
camera's latency (capture to arrival) runs over 0–100 ms. Variants:

* ``fused`` — encoders and camera in one filter that estimates the bias between them
  (``estimator.base_bias``, thesis gains);
* ``vision, encoder-carried`` — ``estimator.velocity = "encoder"``: the camera position at its
  capture time, carried to the control time by the encoders (thesis gains);
* ``vision, camera-only Kalman`` — the camera-only Kalman filter predicted to the control time
  (``estimator.velocity = "filter"``), with the gains suited to the camera (β = 5, K_ε = 2, from
  ``docs/camera_loop.md``: with the thesis's gains it stops within 0.2 s at any latency);

each with its latency compensation (the frames filtered at their capture time) and without it
(``estimator.compensate_latency = false``: every frame stamped when it arrives, as by a receiver
that cannot know the capture time); and the dynamics-model filter (``estimator.kind =
"dynamics"``, thesis gains, compensated), camera only (``vision_only``: ``sensors`` without the
encoder) and with the encoders (``fused``), on rendered frames (``sensors.side.sensing =
"rendered"``: the camera loop's targets are measured on them), over fewer latencies
(:data:`DYNAMICS_LATENCIES_MS`).
Measured: the latency at which each line first exceeds 3 mm of max sync error or stops.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from visionsync.plots.run import save_figure
from visionsync.sweep.keys import display_value
from visionsync.sweep.run import SweepResult
from visionsync.sweep.spec import SweepSpec
from visionsync.sweep.studies.analysis import Curve, crossing, curve, draw_curve, first_bad, mm
from visionsync.sweep.studies.base import BIAS, SENSORS, Study, StudyReport, cameras_only, study_spec

__all__ = ["STUDY", "spec", "report", "paragraph", "VARIANTS", "LATENCIES_MS", "THRESHOLD_M"]

METRIC = "max_abs_sync_error_m"
LAT = "sensors.side.latency"
SENS = "sensors.side.sensing"
VEL, EST, FALLBACK = "estimator.velocity", "estimator.kind", "estimator.fallback"
K, B = "controller.coupling.k_eps", "controller.coupling.beta"
#: The bound the latency is measured against [m].
THRESHOLD_M = 3e-3
COMP = "estimator.compensate_latency"
def _camera(keys: dict[str, Any], **camera: Any) -> dict[str, Any]:
    """``keys`` with the side camera's options: inside the sensor list where the keys give it whole
    (``vision_only``), else as its own keys (``sensors.side.latency``)."""
    if SENSORS in keys:
        return {**keys, SENSORS: [{**c, **camera} for c in keys[SENSORS]]}
    return {**keys, **{f"sensors.side.{k}": v for k, v in camera.items()}}


def sensing_of(keys: dict[str, Any]) -> str:
    """The sensing mode a variant's keys give the camera."""
    if SENSORS in keys:
        return str(keys[SENSORS][0].get("sensing", "rendered"))
    return str(keys[SENS])


#: The estimators: name -> (label, the keys that make it).
_ESTIMATORS: dict[str, tuple[str, dict[str, Any]]] = {
    "fused": ("fused", {BIAS: True, VEL: "filter", EST: "kalman", K: 10.0, B: 75.0}),
    "vision_encoder": (
        "vision, encoder-carried",
        {BIAS: False, VEL: "encoder", EST: "kalman", K: 10.0, B: 75.0},
    ),
    "vision_kalman": (
        "vision, camera-only Kalman (beta 5, K_eps 2)",
        {BIAS: False, VEL: "filter", EST: "kalman", K: 2.0, B: 5.0},
    ),
}
#: The dynamics-model filter's lines, rendered: name -> (label, keys).
_DYNAMICS: dict[str, tuple[str, dict[str, Any]]] = {
    "vision_only_dynamics": (
        "vision_only, dynamics filter (rendered)",
        {SENSORS: cameras_only(), BIAS: False, VEL: "filter", EST: "dynamics", FALLBACK: "hold", K: 10.0,
         B: 75.0},
    ),
    "fused_dynamics": (
        "fused, dynamics filter (rendered)",
        {BIAS: True, VEL: "filter", EST: "dynamics", K: 10.0, B: 75.0},
    ),
}
#: name -> (label, the keys that make it): each kinematic estimator with and without its
#: compensation (fast sensing), then the dynamics filter's lines (rendered, compensated).
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    f"{name}{'' if comp else '_uncompensated'}": (
        f"{label}{'' if comp else ', uncompensated'}",
        {**keys, COMP: comp, SENS: "fast"},
    )
    for name, (label, keys) in _ESTIMATORS.items()
    for comp in (True, False)
} | {name: (label, _camera({**keys, COMP: True}, sensing="rendered"))
     for name, (label, keys) in _DYNAMICS.items()}
#: Camera latencies [ms] of the fast-sensing lines.
LATENCIES_MS = tuple(range(0, 101, 5))
#: ... and of the rendered dynamics lines (a rendered run costs ~5x a fast one).
DYNAMICS_LATENCIES_MS = (0, 17, 33, 50, 67, 83, 100)
SEEDS = 3
QUICK: dict[str, Any] = {"latencies_ms": (0, 50), "dynamics_latencies_ms": (17,), "seeds": 1, "duration": 1.0}


def latencies_ms(variant: str, quick: bool = False) -> tuple[int, ...]:
    """The latencies [ms] a variant runs at."""
    dyn = variant in _DYNAMICS
    if quick:
        return tuple(QUICK["dynamics_latencies_ms" if dyn else "latencies_ms"])
    return DYNAMICS_LATENCIES_MS if dyn else LATENCIES_MS


def spec(quick: bool = False) -> SweepSpec:
    """The sweep: each variant over its latencies on the lumped scene."""
    fixed: dict[str, Any] = {"scene": "pot_carry_vertical"}
    if quick:
        fixed["duration"] = QUICK["duration"]
    return study_spec(
        "camera_latency",
        quick,
        description="max synchronization error vs camera latency, with and without its compensation",
        base="pot_carry_vision",
        seeds=QUICK["seeds"] if quick else SEEDS,
        metrics=[METRIC],
        fixed=fixed,
        cases=[_camera(keys, latency=round(d * 1e-3, 6)) for name, (_, keys) in VARIANTS.items()
               for d in latencies_ms(name, quick)],
    )


def variant_of(params: dict[str, Any]) -> str | None:
    """The variant a row's params belong to."""
    for name, (_, keys) in VARIANTS.items():
        if all(_eq(params.get(k), display_value(v) if k == SENSORS else v) for k, v in keys.items()):
            return name
    return None


def _eq(a: Any, b: Any) -> bool:
    if isinstance(b, float):
        vals = a if isinstance(a, (list, tuple)) else [a]
        return all(isinstance(v, (int, float)) and math.isclose(float(v), b) for v in vals)
    return bool(a == b)


def limit(c: Curve, threshold: float = THRESHOLD_M) -> dict[str, Any]:
    """Where a line stops holding ``threshold``: the first latency it exceeds it (linear between grid
    points) or stops; ``how`` says which; None for both when it holds over the whole grid."""
    stop = first_bad(c)
    ok = np.where(c.bad, np.nan, c.mean)  # a point with a stopped seed ends the search
    over = crossing(c.x, ok, np.full(c.x.size, threshold))
    if over is not None and (stop is None or over <= stop):
        return {"latency_s": over, "how": "exceeds"}
    if stop is not None:
        return {"latency_s": stop, "how": "stops"}
    return {"latency_s": None, "how": None}


def report(result: SweepResult, folder: Path) -> StudyReport:
    """Figure, findings and the paragraph of the camera-latency study."""
    rows = result.ordered_rows()
    folder.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(7.0, 4.4), layout="constrained")
    ax = fig.subplots()
    lines: dict[str, dict[str, Any]] = {}
    for n, (name, (label, _)) in enumerate(VARIANTS.items()):
        rs = [r for r in rows if variant_of(r["params"]) == name]
        if not rs:
            continue
        c = curve(rs, LAT, METRIC)
        dyn = name in _DYNAMICS
        color = f"C{n // 2}" if not dyn else f"C{3 + n - 2 * len(_ESTIMATORS)}"  # dashed: uncompensated
        draw_curve(ax, c, color=color, label=label, style="o-" if n % 2 == 0 or dyn else "s--",
                   x_scale=1e3, bad_y=0.97 - 0.03 * n, bad_marker="x" if n % 2 == 0 or dyn else "+")
        lim = limit(c)
        lines[name] = {
            "label": label,
            "latencies_s": c.x.tolist(),
            "max_sync_error_m": [None if not math.isfinite(v) else float(v) for v in c.mean],
            "min_m": [None if not math.isfinite(v) else float(v) for v in c.lo],
            "max_m": [None if not math.isfinite(v) else float(v) for v in c.hi],
            "stopped": c.bad.tolist(),
            "limit_latency_s": lim["latency_s"],
            "limit_how": lim["how"],
        }
    ax.axhline(THRESHOLD_M * 1e3, color="k", ls="--", lw=1.0, label=f"{THRESHOLD_M * 1e3:g} mm")
    ax.set_yscale("log")
    ax.set_xlabel("camera latency (capture to arrival) [ms]")
    ax.set_ylabel("max |sync error| [mm] (mean, band min-max over seeds)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(  # x: a compensated line stopped, +: an uncompensated one
        "pot carry through a 60 Hz camera: sync error vs latency (x, +: a seed stopped)", fontsize=9
    )
    fig_path = save_figure(fig, folder / "camera_latency.png")
    findings = {
        "sensing": findings_sensing(result),
        "sensing_by_line": {name: sensing_of(keys) for name, (_, keys) in VARIANTS.items() if name in lines},
        "metric": METRIC,
        "threshold_m": THRESHOLD_M,
        "seeds": len(result.spec.seeds),
        "lines": lines,
        "cases": len(result.cases),
        "counts": result.counts,
    }
    return StudyReport(findings, paragraph(findings), [fig_path])


def findings_sensing(result: SweepResult) -> str:
    """The sensing mode of the kinematic lines (``fast``, or ``rendered`` with ``--set
    sensors.side.sensing=rendered``)."""
    return str(result.spec.fixed.get(SENS, "fast"))


def _at(line: dict[str, Any], lat: float) -> float | None:
    for x, v, bad in zip(line["latencies_s"], line["max_sync_error_m"], line["stopped"]):
        if math.isclose(x, lat, abs_tol=1e-9) and v is not None and not bad:
            return float(v)
    return None


def paragraph(f: dict[str, Any]) -> str:
    """The study's section text, every number from ``f``."""
    thr = f"{f['threshold_m'] * 1e3:g} mm"
    out = []
    for line in f["lines"].values():
        xs = line["latencies_s"]
        if not xs:
            continue
        lo, hi = min(xs), max(xs)
        head = f"**{line['label']}**: {mm(_at(line, lo))} at {lo * 1e3:.0f} ms"
        if _at(line, hi) is not None:
            head += f", {mm(_at(line, hi))} at {hi * 1e3:.0f} ms"
        if line["limit_how"] is None:
            head += f"; it stays within {thr} up to {hi * 1e3:.0f} ms."
        elif line["limit_how"] == "exceeds":
            at = line["limit_latency_s"]
            head += (
                f"; it is above {thr} already at {lo * 1e3:.0f} ms"
                if math.isclose(at, lo)
                else f"; it exceeds {thr} from {at * 1e3:.1f} ms"
            )
            stops = [x for x, bad in zip(xs, line["stopped"]) if bad]
            head += f", and stops from {min(stops) * 1e3:.0f} ms." if stops else "."
        else:
            head += f"; it stops (the run diverges) from {line['limit_latency_s'] * 1e3:.0f} ms."
        out.append(head)
    n = f["seeds"]
    kinematic = "fast sensing mode" if f.get("sensing", "fast") == "fast" else "rendered pipeline"
    dynamics = [line for name, line in f["lines"].items() if name in _DYNAMICS]
    text = (
        "The pot carry through the 60 Hz `side` camera on the lumped scene, "
        f"max synchronization error (mean over {n} seed{'s' if n != 1 else ''}) against the camera's "
        f"latency, and the latency at which each line exceeds {thr} or stops; the point filters' lines "
        f"on the {kinematic}"
        + (", the dynamics filter's on rendered frames, as the camera loop's targets" if dynamics else "")
        + ":\n\n"
        + "\n".join(f"- {s}" for s in out)
        + "\n\nWith its compensation an estimator filters each frame at its capture time and carries it "
        "to the control time (the encoders do for `fused` and the encoder-carried line, the filter's "
        "own prediction for the camera-only lines); uncompensated (`estimator.compensate_latency = "
        "false`) it stamps each frame when it arrives and takes it for a current one. The camera-only "
        "point filter runs with the gains suited to the camera (β = 5, K_ε = 2), since with the "
        "thesis's gains it stops within 0.2 s at any latency"
        + ("; the dynamics filter, whose model carries each frame across its latency with the torques "
           "applied since, closes the camera-only loop (`vision_only`) with the thesis's gains"
           if dynamics else "")
        + "."
        + (
            " The fast sensing mode's agreement with rendering on these lines is measured by "
            "`visionsync validate-fast` (docs/studies.md, 'The fast sensing mode')."
            if f.get("sensing", "fast") == "fast"
            else ""
        )
    )
    return text


STUDY = Study(
    name="camera_latency",
    title="Synchronization vs camera latency, with and without its compensation",
    summary="pot carry through the 60 Hz camera: max sync error vs latency 0-100 ms, "
    "3 seeds; fused, encoder-carried and camera-only Kalman, each with and without its latency "
    "compensation (fast sensing); the dynamics filter camera-only and fused (rendered)",
    spec=spec,
    report=report,
)
