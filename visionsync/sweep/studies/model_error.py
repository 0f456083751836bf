"""Study: how wrong may the dynamics filter's model be? Sync error against its model error.

The pot carry closed through the 60 Hz `side` camera alone (``vision_only``, one frame late,
thesis gains) with the dynamics-model filter (``estimator.kind = "dynamics"``), rendered frames
(as the camera loop's targets), on both pot scenes: the lumped one
(``pot_carry_vertical``) and the welded one (``pot_carry_coupled_vertical``). Every inertial
parameter of the filter's nominal model is off by ``estimator.model_error`` (−50 % … +100 %), and
the model includes the plane's gravity (``estimator.gravity = true``) or not. Without gravity the
disturbance d must carry the whole gravity torque (~26 N m at the shoulder at the start), so
those lines start d's prior 1-σ at ``torque_sigma0 = 30`` N m (the modeller knows what the model
leaves out, if not its value); with gravity the default prior holds (``torque_sigma0`` = 0.2 N m).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from visionsync.config import EstimatorConfig
from visionsync.plots.run import save_figure
from visionsync.sweep.run import SweepResult
from visionsync.sweep.spec import SweepSpec
from visionsync.sweep.studies.analysis import curve, draw_curve, mm, select
from visionsync.sweep.studies.base import SENSORS, Study, StudyReport, cameras_only, study_spec

__all__ = ["STUDY", "spec", "report", "paragraph", "MODEL_ERRORS", "SCENES", "GRAVITY_SIGMA0"]

METRIC = "max_abs_sync_error_m"
ERR, GRAV, SIGMA0 = "estimator.model_error", "estimator.gravity", "estimator.torque_sigma0"
#: Relative errors of every inertial parameter of the nominal model.
MODEL_ERRORS = (-0.5, -0.25, 0.0, 0.1, 0.25, 0.5, 1.0)
#: The two pot scenes: name -> label.
SCENES = {"pot_carry_vertical": "lumped pot", "pot_carry_coupled_vertical": "welded pot"}
#: d's prior 1-σ when the model leaves gravity out [N m].
GRAVITY_SIGMA0 = 30.0
_DEFAULT = EstimatorConfig()
QUICK: dict[str, Any] = {"model_errors": (0.0, 0.5), "scenes": ("pot_carry_vertical",), "duration": 1.0}


def spec(quick: bool = False) -> SweepSpec:
    """The sweep: each scene, gravity in and out, over the model errors; one seed (the rendered
    camera has no noise to draw)."""
    errors = QUICK["model_errors"] if quick else MODEL_ERRORS
    scenes = QUICK["scenes"] if quick else tuple(SCENES)
    fixed: dict[str, Any] = {
        SENSORS: cameras_only(sensing="rendered"), "estimator.kind": "dynamics", "estimator.fallback": "hold",
    }
    if quick:
        fixed["duration"] = QUICK["duration"]
    cases = [{"scene": sc, GRAV: g, **({} if g else {SIGMA0: GRAVITY_SIGMA0}), ERR: e}
             for sc in scenes for g in (True, False) for e in errors]
    return study_spec(
        "model_error",
        quick,
        description="max sync error of the camera-only dynamics filter vs its model error, gravity in, out",
        base="pot_carry_vision",
        seeds=1,
        metrics=[METRIC],
        fixed=fixed,
        cases=cases,
    )


def _clean(v: float) -> float | None:
    return None if not math.isfinite(v) else float(v)


def report(result: SweepResult, folder: Path) -> StudyReport:
    """Figure, findings and the paragraph of the model-error study."""
    rows = result.ordered_rows()
    folder.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(7.0, 4.4), layout="constrained")
    ax = fig.subplots()
    lines: dict[str, dict[str, Any]] = {}
    n = 0
    for scene, label in SCENES.items():
        for grav in (True, False):
            rs = select(select(rows, scene=scene), estimator__gravity=grav)
            if not rs:
                continue
            c = curve(rs, ERR, METRIC)
            name = f"{scene}_{'gravity' if grav else 'no_gravity'}"
            text = f"{label}, gravity {'in' if grav else 'out of'} the model"
            draw_curve(ax, c, color=f"C{n // 2}", label=text, style="o-" if grav else "s--", x_scale=100.0,
                       bad_y=0.97 - 0.03 * n, bad_marker="x" if grav else "+")
            lines[name] = {
                "label": text,
                "model_errors": c.x.tolist(),
                "max_sync_error_m": [_clean(v) for v in c.mean],
                "stopped": c.bad.tolist(),
            }
            n += 1
    ax.set_yscale("log")
    ax.set_xlabel("model error of every mass and inertia [%]")
    ax.set_ylabel("max |sync error| [mm]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")  # the stops at -50 % sit top left
    ax.set_title("camera-only pot carry, dynamics filter, rendered 60 Hz frames (x, +: stopped)", fontsize=9)
    fig_path = save_figure(fig, folder / "model_error.png")
    findings = {"metric": METRIC, "lines": lines, "gravity_sigma0_Nm": GRAVITY_SIGMA0,
                "cases": len(result.cases), "counts": result.counts}
    return StudyReport(findings, paragraph(findings), [fig_path])


def paragraph(f: dict[str, Any]) -> str:
    """The study's section text, every number from ``f``."""
    out = []
    for line in f["lines"].values():
        pts = [
            f"{mm(v)} at {100 * e:+.0f} %" if not bad and v is not None else f"stops at {100 * e:+.0f} %"
            for e, v, bad in zip(line["model_errors"], line["max_sync_error_m"], line["stopped"])
        ]
        held = [e for e, bad in zip(line["model_errors"], line["stopped"]) if not bad]
        span = (f"; it holds from {100 * min(held):+.0f} % to {100 * max(held):+.0f} %" if held
                else "; it stops at every error")
        out.append(f"**{line['label']}**: " + ", ".join(pts) + span + ".")
    return (
        "The pot carry closed through the 60 Hz `side` camera alone (`vision_only`, one frame late, the "
        "thesis's gains) with the dynamics filter, rendered frames, every inertial parameter of its "
        "nominal model off by the model error; max synchronization error:\n\n"
        + "\n".join(f"- {s}" for s in out)
        + f"\n\nThe disturbance state d (a random walk, `q_torque` = {_DEFAULT.q_torque:g} N² m²/s) "
        "absorbs what the model lacks where that changes slowly: a gravity left out entirely is "
        "carried. A scale error of every mass and inertia is not an offset: the model then "
        "mispredicts the response to each torque the controller applies, an error that changes with "
        "the torque at the loop's own rate; the likely reason, not measured apart here, why the runs "
        "stop beyond ±25 % to 50 %. Without gravity the filter starts d's prior at "
        f"{f['gravity_sigma0_Nm']:g} N m (the gravity torque it must carry), with it at "
        f"{_DEFAULT.torque_sigma0:g} N m."
    )


STUDY = Study(
    name="model_error",
    title="Synchronization vs the dynamics filter's model error",
    summary="camera-only pot carry (rendered, dynamics filter): max sync error vs model error -50..+100 %, "
    "gravity in and out of the model, both pot scenes",
    spec=spec,
    report=report,
)
