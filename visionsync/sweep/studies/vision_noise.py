"""Study: tracking and synchronization error against the camera's pixel noise and lens distortion.

The pot carry closed through the 60 Hz `side` camera (preset ``pot_carry_vision``, thesis gains,
one frame late) on the lumped scene (``pot_carry_vertical``), two estimators that hold with the
thesis's gains: ``fused`` and ``vision`` with the encoders carrying the camera position
(``estimator.velocity = "encoder"``).

* **Pixel noise**: Gaussian noise of σ grey levels on every pixel. Rendered frames
  (``sensors.side.sensing = "rendered"``, :data:`RENDERED_NOISE`) so that the ArUco detector itself
  sees the noise (missed markers, corner jitter, outliers the filters gate); the fast sensing mode
  beside it on a finer grid (:data:`NOISE_LEVELS`), whose errors are drawn from the camera's
  error model measured on rendered frames at each of those levels (``visionsync camera-error``),
  so the study also shows how far the model carries. A rendered run costs 5-15 s against 1 s fast: the
  rendered grid is the coarser one.
* **Lens distortion**: a barrel lens (:data:`LENS`, OpenCV k1, k2) that every frame goes through,
  measured with three camera models: ``truth`` (the lens known exactly), ``pinhole`` (the true
  intrinsics and pose without the lens: an uncalibrated camera) and the calibration of that lens
  shipped as :data:`CALIBRATION_FILE` (made by ``visionsync calibrate`` from rendered ChArUco views,
  :data:`CALIBRATE_COMMAND`). Fast sensing only: the fast camera projects through the true lens
  exactly and maps onto the canvas of the model the pipeline believes, as its rectifier does.

Measured: RMS and max synchronization error, and the RMS tracking error of the worse arm.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from visionsync.calibration.files import read_calibration
from visionsync.errors import VisionSyncError
from visionsync.paths import calibration_file
from visionsync.plots.run import save_figure
from visionsync.sweep.run import SweepResult
from visionsync.sweep.spec import SweepSpec
from visionsync.sweep.studies.analysis import curve, draw_curve, mm
from visionsync.sweep.studies.base import BIAS, Study, StudyReport, study_spec
from visionsync.sweep.studies.prose import Choice, Sentence, each, numbers, pick, plural, prose

__all__ = [
    "STUDY",
    "spec",
    "report",
    "paragraph",
    "worst_arm",
    "part_of",
    "NOISE_LEVELS",
    "RENDERED_NOISE",
    "LENS",
    "MODELS",
    "VARIANTS",
    "CALIBRATION_FILE",
]

SYNC, SYNC_RMS = "max_abs_sync_error_m", "rms_sync_error_m"
#: The worse arm's RMS tracking error, derived per row by :func:`worst_arm`.
TRACK = "rms_tracking_error_m"
SENS, NOISE, DIST, MODEL = (
    "sensors.side.sensing",
    "sensors.side.pixel_noise",
    "sensors.side.distortion",
    "sensors.side.model",
)
VEL = "estimator.velocity"
#: Pixel noise σ [grey levels, 0-255].
NOISE_LEVELS = (0.0, 2.0, 5.0, 10.0, 20.0, 40.0)
#: The levels run with rendered frames.
RENDERED_NOISE = (0.0, 10.0, 20.0, 40.0)
#: The lens of the distortion cases: OpenCV (k1, k2, p1, p2, k3).
LENS = (-0.2, 0.05, 0.0, 0.0, 0.0)
NO_LENS = (0.0, 0.0, 0.0, 0.0, 0.0)
#: The calibration of ``side`` through :data:`LENS` (in ``calibration/``, shipped with the package).
CALIBRATION_FILE = "pot_carry_vertical_side_barrel.yaml"
#: How :data:`CALIBRATION_FILE` was made (3-4 s on two cores).
CALIBRATE_COMMAND = (
    "visionsync calibrate --scene pot_carry_vertical --camera side --distortion=-0.2,0.05,0,0,0 "
    f"--format opencv --out calibration/{CALIBRATION_FILE}"
)
#: The estimators: name -> (label, keys).
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "fused": ("fused", {BIAS: True, VEL: "filter"}),
    "vision_encoder": ("vision, encoder-carried", {BIAS: False, VEL: "encoder"}),
}
#: The camera models of the distortion cases: name -> label (the calibration's value is its path).
MODELS: dict[str, str] = {
    "truth": "the true lens",
    "pinhole": "lens ignored (pinhole)",
    "calibration": "calibrated",
}
SEEDS = 2
QUICK: dict[str, Any] = {
    "noise": (0.0, 20.0),
    "variants": ("fused",),
    "seeds": 1,
    "duration": 1.0,
}


def _model_value(name: str) -> str:
    return str(calibration_file(CALIBRATION_FILE)) if name == "calibration" else name


def _case(variant: str, sensing: str, noise: float, lens: tuple[float, ...], model: str) -> dict[str, Any]:
    return {
        **VARIANTS[variant][1],
        SENS: sensing,
        NOISE: noise,
        DIST: list(lens),
        MODEL: _model_value(model),
    }


def spec(quick: bool = False) -> SweepSpec:
    """The sweep: the noise grids (rendered, fast) per estimator, then the lens cases (fast)."""
    grids = (
        {"rendered": QUICK["noise"], "fast": QUICK["noise"]}
        if quick
        else {"rendered": RENDERED_NOISE, "fast": NOISE_LEVELS}
    )
    variants = QUICK["variants"] if quick else tuple(VARIANTS)
    cases = [
        _case(v, sensing, s, NO_LENS, "truth")
        for sensing, noise in grids.items()
        for v in variants
        for s in noise
    ]
    cases += [_case(v, "fast", 0.0, LENS, m) for v in variants for m in MODELS]
    fixed: dict[str, Any] = {"scene": "pot_carry_vertical"}
    if quick:
        fixed["duration"] = QUICK["duration"]
    return study_spec(
        "vision_noise",
        quick,
        description="sync and tracking error vs pixel noise (rendered and fast) and lens distortion "
        "with the lens known, ignored and calibrated",
        base="pot_carry_vision",
        seeds=QUICK["seeds"] if quick else SEEDS,
        metrics=[SYNC, SYNC_RMS],
        fixed=fixed,
        cases=cases,
    )


def part_of(params: dict[str, Any]) -> tuple[str, str, str] | None:
    """(part, sensing, variant) of a row: part ``"noise"`` (no lens) or ``"lens"``; the
    distortion cases' camera model is :func:`model_of`."""
    variant = next(
        (n for n, (_, keys) in VARIANTS.items() if all(params.get(k) == v for k, v in keys.items())), None
    )
    if variant is None:
        return None
    lens = params.get(DIST)  # the table shows the lens-free (0, 0, 0, 0, 0) as 0
    part = "noise" if isinstance(lens, (int, float)) and lens == 0 else "lens"
    return part, str(params.get(SENS)), variant


def model_of(params: dict[str, Any]) -> str:
    """The camera model name of a row (a calibration file is ``"calibration"``)."""
    v = str(params.get(MODEL))
    return v if v in ("truth", "pinhole") else "calibration"


def worst_arm(row: dict[str, Any], prefix: str = "rms_tracking_error", unit: str = "m") -> float:
    """The largest of a per-arm metric ``{prefix}_{arm}_{unit}`` over the row's arms (NaN if none)."""
    vals = [
        float(v)
        for k, v in row.get("metrics", {}).items()
        if k.startswith(prefix + "_") and k.endswith("_" + unit) and v is not None and math.isfinite(v)
    ]
    return max(vals) if vals else math.nan


def _with_track(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{**r, "metrics": {**r.get("metrics", {}), TRACK: worst_arm(r)}} for r in rows]


def _clean(a: Any) -> list[float | None]:
    return [None if v is None or not math.isfinite(v) else float(v) for v in a]


def _calibration_info() -> dict[str, Any] | None:
    try:
        cal = read_calibration(calibration_file(CALIBRATION_FILE))
    except VisionSyncError:
        return None
    rms = cal.meta.get("rms_px")
    views = cal.meta.get("views_used")
    return {
        "file": CALIBRATION_FILE,
        "dist": [float(v) for v in np.asarray(cal.camera.dist).reshape(-1)],
        "rms_px": float(rms) if isinstance(rms, (int, float)) else None,
        "views": int(views) if isinstance(views, (int, float)) else None,
    }


def report(result: SweepResult, folder: Path) -> StudyReport:
    """Figure, findings and the paragraph of the vision-noise study."""
    rows = _with_track(result.ordered_rows())
    folder.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(12.0, 4.2), layout="constrained")
    a_rms, a_max, a_lens = fig.subplots(1, 3)
    noise_lines: dict[str, dict[str, Any]] = {}
    for n, name in enumerate(VARIANTS):
        for sensing, style in (("rendered", "o-"), ("fast", "s--")):
            rs = [r for r in rows if part_of(r["params"]) == ("noise", sensing, name)]
            if not rs:
                continue
            c_rms, c_max, c_trk = (curve(rs, NOISE, m) for m in (SYNC_RMS, SYNC, TRACK))
            label = f"{VARIANTS[name][0]}, {sensing}"
            for ax, c in ((a_rms, c_rms), (a_max, c_max)):
                draw_curve(ax, c, color=f"C{n}", label=label, style=style, alpha=0.15)
            noise_lines[f"{sensing}/{name}"] = {
                "label": label,
                "variant": name,
                "sensing": sensing,
                "pixel_noise": c_rms.x.tolist(),
                "rms_sync_error_m": _clean(c_rms.mean),
                "max_sync_error_m": _clean(c_max.mean),
                "rms_tracking_error_m": _clean(c_trk.mean),
                "stopped": c_rms.bad.tolist(),
            }
    for ax, what in ((a_rms, "RMS"), (a_max, "max")):
        ax.set_xlabel("pixel noise σ [grey levels]")
        ax.set_ylabel(f"{what} |sync error| [mm] (mean, band min-max)")
        ax.grid(True, alpha=0.3)
    a_rms.legend(fontsize=7, loc="upper left")
    a_rms.set_title("pixel noise: RMS sync error", fontsize=9)
    a_max.set_title("pixel noise: max sync error", fontsize=9)
    lens: dict[str, dict[str, Any]] = {}
    bars: list[tuple[str, str, float, float]] = []
    for name in VARIANTS:
        for sensing in ("fast", "rendered"):
            rs = [r for r in rows if part_of(r["params"]) == ("lens", sensing, name)]
            if not rs:
                continue
            entry: dict[str, Any] = {"label": f"{VARIANTS[name][0]}, {sensing}", "seeds": 0, "models": {}}
            for model in MODELS:
                ms = [r for r in rs if model_of(r["params"]) == model]
                if not ms:
                    continue
                cs = {m: curve(ms, lambda r: 0.0, m) for m in (SYNC, SYNC_RMS, TRACK)}
                entry["seeds"] = max(entry["seeds"], len(ms))
                entry["models"][model] = {
                    "max_sync_error_m": _clean(cs[SYNC].mean)[0],
                    "rms_sync_error_m": _clean(cs[SYNC_RMS].mean)[0],
                    "rms_tracking_error_m": _clean(cs[TRACK].mean)[0],
                    "stopped": bool(cs[SYNC].bad[0]),
                }
                bars.append((entry["label"], model, float(cs[SYNC].mean[0]), float(cs[SYNC].hi[0])))
            lens[f"{sensing}/{name}"] = entry
    groups = list(dict.fromkeys(b[0] for b in bars))
    width = 0.8 / max(1, len(MODELS))
    for j, model in enumerate(MODELS):
        xs = [groups.index(g) + (j - (len(MODELS) - 1) / 2) * width for g, m, _, _ in bars if m == model]
        ys = [v * 1e3 for _, m, v, _ in bars if m == model]
        a_lens.bar(xs, ys, width, color=f"C{j + 2}", label=MODELS[model])
    a_lens.set_xticks(range(len(groups)), [g.replace(", ", "\n") for g in groups], fontsize=7)
    a_lens.set_ylabel("max |sync error| [mm] (mean over seeds)")
    a_lens.set_title(f"lens k1 = {LENS[0]:g}, k2 = {LENS[1]:g}: camera model", fontsize=9)
    a_lens.grid(True, axis="y", alpha=0.3)
    a_lens.legend(fontsize=7)
    fig.suptitle("pot carry through the 60 Hz side camera: pixel noise and lens distortion", fontsize=9)
    fig_path = save_figure(fig, folder / "vision_noise.png")
    findings = {
        "metrics": [SYNC_RMS, SYNC, TRACK],
        "seeds": len(result.spec.seeds),
        "noise_lines": noise_lines,
        "lens": list(LENS),
        "lens_cases": lens,
        "calibration": _calibration_info(),
        "calibrate_command": CALIBRATE_COMMAND,
        "cases": len(result.cases),
        "counts": result.counts,
    }
    return StudyReport(findings, paragraph(findings), [fig_path])


#: The setting, before the paragraphs of :data:`TEXT`.
HEAD = (
    "The pot carry through the 60 Hz `side` camera on the lumped scene with the thesis's gains; mean over "
    "{seeds}."
)
#: The paragraphs: the noise lines by sensing mode (:data:`NOISE_TEXT`), rendered against fast
#: (:data:`RENDERED_VS_FAST`), the tracking error, the lens cases (:data:`LENS_CASE`).
TEXT: tuple[Sentence, ...] = (
    "{noise}",
    "{rendered_vs_fast}",
    Choice("tracking", {
        True: "The RMS tracking error (worse arm) stays within {track_lo}–{track_hi} over every noise line: "
        "it is the offset the unmodelled gravity leaves (docs/camera_loop.md), which the camera noise hardly "
        "moves.",
    }),
    Choice("lens", {
        True: "Lens distortion k1 = {k1:g}, k2 = {k2:g} (barrel; fast sensing only, which projects through "
        "the true lens), max sync error by the camera model the pipeline measures with — the true lens, the "
        'lens ignored (`sensors.side.model = "pinhole"`: the true intrinsics and pose without distortion, an '
        "uncalibrated camera) and the calibration: {lens_cases}.{calibration}",
    }),
)
#: How each sensing mode's frames see the noise.
SENSING = {
    "rendered": "rendered frames, the ArUco detector seeing the noise",
    "fast": "fast sensing, its errors drawn from the camera's error model measured on rendered frames at "
    "each level",
}
NOISE_TEXT = "Pixel noise, {how}: {lines}."
NOISE_LINE = "**{label}**: RMS sync error {rms}{peak}"
PEAK = Choice("peaks", {True: "; max sync error at most {peak_mm} (at σ = {peak_sigma:g})"})
#: A noise line's finished points (and where it stops).
POINTS = Choice("finished", {True: "{values} mm at σ = {sigmas}"})
STOPS = Choice("stops", {True: " (stops at σ = {stop_sigmas})"})
RENDERED_VS_FAST = "Rendered against fast, {label}, RMS sync error: {ratios}."
RATIO = "{ratio:.2f}× at σ = {sigma:g}"
LENS_CASE = "**{label}** ({seeds}): {models}{pinhole}{calibrated}"
LENS_MODEL = "{model} {max_sync} (RMS tracking {track})"
#: The lens ignored and the calibration against the true lens (where both numbers are there).
PINHOLE = Choice("pinhole_known", {
    True: "; ignoring the lens multiplies the max sync error by {pinhole_ratio:.1f}",
})
CALIBRATED = Choice("calibrated_known", {
    True: ", the calibration leaves it {calibrated_pct:+.0f} % from the true lens's",
})
#: The shipped calibration (where it can be read).
CALIBRATION = Choice("calibration_read", {
    True: " The calibration is `calibration/{file}`, made by `visionsync calibrate` from {views} rendered "
    "ChArUco views through this lens (k1 = {cal_k1:.4f}, k2 = {cal_k2:.4f}, k3 = {cal_k3:.4f}; reprojection "
    "RMS {rms_px:.3f} px): `{command}`.",
})


def _points(line: dict[str, Any], key: str) -> str:
    """``"a / b / c mm at σ = x / y / z"`` over the finished points of a line (and where it stops)."""
    pts = [
        (s, v)
        for s, v, bad in zip(line["pixel_noise"], line[key], line["stopped"])
        if v is not None and not bad
    ]
    stops = [s for s, bad in zip(line["pixel_noise"], line["stopped"]) if bad]
    v = {
        "finished": bool(pts),
        "values": numbers((v * 1e3 for _, v in pts), ".3f", " / "),
        "sigmas": numbers((s for s, _ in pts), "g", " / "),
        "stops": bool(stops),
        "stop_sigmas": numbers(stops),
    }
    return prose((POINTS, STOPS), v, "") or "no run finished"


def _peak(line: dict[str, Any], key: str) -> tuple[float, float] | None:
    pts = [
        (v, s)
        for s, v, bad in zip(line["pixel_noise"], line[key], line["stopped"])
        if v is not None and not bad
    ]
    return max(pts) if pts else None


def _noise_values(lines: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The numbers of :data:`NOISE_TEXT` (each sensing mode's lines) and :data:`RENDERED_VS_FAST`."""
    by_sensing = []
    for sensing, how in SENSING.items():
        parts = []
        for line in (ln for ln in lines.values() if ln["sensing"] == sensing):
            p = _peak(line, "max_sync_error_m")
            peak = {"peaks": p is not None, "peak_mm": mm(p[0], 3) if p else None,
                    "peak_sigma": p[1] if p else None}
            parts.append({
                "label": VARIANTS[line["variant"]][0],
                "rms": _points(line, "rms_sync_error_m"),
                "peak": pick(PEAK, peak),
            })
        if parts:
            by_sensing.append({"how": how, "lines": each(NOISE_LINE, parts, "; ")})
    compared = []
    for v, (vlabel, _) in VARIANTS.items():
        r, fa = lines.get(f"rendered/{v}"), lines.get(f"fast/{v}")
        if r is None or fa is None:
            continue
        both = [
            {"ratio": a / b, "sigma": s}
            for s, a, bad in zip(r["pixel_noise"], r["rms_sync_error_m"], r["stopped"])
            for t, b, bad2 in zip(fa["pixel_noise"], fa["rms_sync_error_m"], fa["stopped"])
            if math.isclose(s, t) and a is not None and b is not None and not bad and not bad2 and b > 0
        ]
        if both:
            compared.append({"label": vlabel, "ratios": each(RATIO, both)})
    return {
        "noise": each(NOISE_TEXT, by_sensing, "\n\n"),
        "rendered_vs_fast": each(RENDERED_VS_FAST, compared, "\n\n"),
    }


def _lens_case(entry: dict[str, Any]) -> dict[str, Any]:
    """The numbers of :data:`LENS_CASE` for one estimator's lens cases."""
    mods = entry["models"]
    models = [
        {
            "model": MODELS[m],
            "max_sync": mm(v["max_sync_error_m"], 3) if not v["stopped"] else "stops",
            "track": mm(v["rms_tracking_error_m"]),
        }
        for m, v in mods.items()
    ]
    t, p, c = (mods.get(m, {}).get("max_sync_error_m") for m in ("truth", "pinhole", "calibration"))
    v = {
        "label": entry["label"],
        "seeds": plural(entry["seeds"], "seed"),
        "models": each(LENS_MODEL, models),
        "pinhole_known": bool(t and p),
        "pinhole_ratio": p / t if t and p else None,
        "calibrated_known": bool(t and c),
        "calibrated_pct": 100.0 * (c / t - 1.0) if t and c else None,
    }
    return v | {"pinhole": pick(PINHOLE, v), "calibrated": pick(CALIBRATED, v)}


def _values(f: dict[str, Any]) -> dict[str, Any]:
    """The numbers of :data:`HEAD` and :data:`TEXT`."""
    trk = [
        v
        for line in f["noise_lines"].values()
        for v, bad in zip(line["rms_tracking_error_m"], line["stopped"])
        if v is not None and not bad
    ]
    cal = f["calibration"]
    cal_values = {"calibration_read": cal is not None}
    if cal is not None:
        d = cal["dist"]
        cal_values |= {**cal, "cal_k1": d[0], "cal_k2": d[1], "cal_k3": d[4],
                       "command": f["calibrate_command"]}
    return {
        "seeds": plural(f["seeds"], "seed"),
        **_noise_values(f["noise_lines"]),
        "tracking": bool(trk),
        "track_lo": mm(min(trk, default=None)),
        "track_hi": mm(max(trk, default=None)),
        "lens": bool(f["lens_cases"]),
        "k1": f["lens"][0],
        "k2": f["lens"][1],
        "lens_cases": each(LENS_CASE, (_lens_case(e) for e in f["lens_cases"].values()), "; "),
        "calibration": pick(CALIBRATION, cal_values),
    }


def paragraph(f: dict[str, Any]) -> str:
    """The study's section text, every number from ``f``: :data:`HEAD`, then :data:`TEXT` filled
    from the numbers measured there."""
    v = _values(f)
    return pick(HEAD, v) + "\n\n" + prose(TEXT, v, "\n\n")


STUDY = Study(
    name="vision_noise",
    title="Tracking and synchronization vs pixel noise and lens distortion",
    summary="pot carry through the side camera: sync and tracking error vs pixel noise 0-40 grey levels "
    "(rendered and fast; fused and encoder-carried vision) and a barrel lens with the model true, "
    "ignored (pinhole) and calibrated",
    spec=spec,
    report=report,
)
