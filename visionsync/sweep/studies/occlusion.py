"""Study: what an occlusion of the camera does to the carry, by its duration, one camera or two.

The pot carry through the 60 Hz `side` camera (preset ``pot_carry_vision``, thesis gains, one
frame late) on the lumped scene (``pot_carry_vertical``), fast sensing (the fast camera tests the
rays from the camera to each marker against the occluder plate). From ``occluder.start`` the
scene's plate covers both end effectors in `side`'s view for ``occluder.duration`` seconds
(:data:`DURATIONS_S`). Crossed with:

* the estimator: ``fused``, or ``vision`` with the encoders carrying the camera position
  (``estimator.velocity = "encoder"``) — both hold with the thesis's gains;
* one camera or two: the cases set the loop's cameras whole (``cameras``: `side` alone, or `side`
  and `side_high`, which looks over the plate), the same camera tables in both;
* the fallback once a point has coasted longer than ``estimator.max_coast`` (0.25 s): ``encoder``
  (joint kinematics), ``hold`` (the last estimate, at rest), ``stop`` (the run stops cleanly,
  status ``stopped``). With two cameras only ``stop`` runs (:data:`FALLBACKS_TWO`): a fallback
  acts only once a point is lost, so the runs of every fallback are the same run unless the
  ``stop`` run stops — and then the study says that the others were not run.

A reference without occlusion per estimator and camera count (the plate's start put at the run's
end, so it never enters the view). Each case's outcome (:func:`classify`): the carry completes
while tracking, completes on its fallback, stops, completes with the grasp lost, or diverges.
Whether a point was lost is read from the ``stop`` case of the same estimator, cameras, duration
and seed: the runs are the same until a point is lost, and only ``stop`` ends there (its message
gives the time).
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from visionsync.config import ExperimentConfig, replace_config, to_dict
from visionsync.plots.run import save_figure
from visionsync.presets import load_preset
from visionsync.sweep.run import SweepResult
from visionsync.sweep.spec import SweepSpec
from visionsync.sweep.studies.analysis import mm
from visionsync.sweep.studies.base import BIAS, SENSORS, Study, StudyReport, study_spec
from visionsync.sweep.studies.vision_noise import worst_arm

__all__ = [
    "STUDY",
    "spec",
    "report",
    "paragraph",
    "base_config",
    "classify",
    "lost_at",
    "outcomes",
    "OUTCOMES",
    "DURATIONS_S",
    "VARIANTS",
    "CAMERAS",
    "FALLBACKS",
    "FALLBACKS_TWO",
]

SYNC = "max_abs_sync_error_m"
VEL, FALLBACK = "estimator.velocity", "estimator.fallback"
CAMS, START, DUR = SENSORS, "occluder.start", "occluder.duration"
#: Occlusion durations [s].
DURATIONS_S = (0.1, 0.2, 0.25, 0.5, 1.0, 2.0)
#: When the plate enters `side`'s view [s] (quick: 0.3 s of a 1 s run).
START_S = 2.0
#: The estimators: name -> (label, keys).
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "vision_encoder": ("vision, encoder-carried", {BIAS: False, VEL: "encoder"}),
    "fused": ("fused", {BIAS: True, VEL: "filter"}),
}
#: One camera or two: name -> (label, the cameras of the loop).
CAMERAS: dict[str, tuple[str, tuple[str, ...]]] = {
    "one": ("side only", ("side",)),
    "two": ("side + side_high", ("side", "side_high")),
}
FALLBACKS = ("encoder", "hold", "stop")
#: The fallbacks run with two cameras (the ``stop`` case tells whether any other would act).
FALLBACKS_TWO = ("stop",)
#: Outcome codes -> their text, in the order the figure's colours follow.
OUTCOMES: dict[str, str] = {
    "tracking": "completes while tracking",
    "fallback": "completes on its fallback",
    "completes": "completes",
    "stopped": "stops",
    "dropped": "completes, grasp lost",
    "diverged": "diverges",
    "failed": "fails",
}
_COLOURS = {
    "tracking": "#4daf4a",
    "fallback": "#a6d96a",
    "completes": "#d9ef8b",
    "stopped": "#fdae61",
    "dropped": "#f46d43",
    "diverged": "#d73027",
    "failed": "#999999",
}
SEEDS = 2
QUICK: dict[str, Any] = {
    "durations_s": (0.1, 0.5),
    "variants": ("vision_encoder",),
    "fallbacks": ("encoder", "stop"),
    "start_s": 0.3,
    "seeds": 1,
    "duration": 1.0,
}


def base_config() -> ExperimentConfig:
    """``pot_carry_vision`` on the lumped scene with `side` and `side_high`, both fast sensing."""
    b = load_preset("pot_carry_vision")
    side = dataclasses.replace(b.cameras[0], sensing="fast")
    return replace_config(
        b, scene="pot_carry_vertical", cameras=(side, dataclasses.replace(side, name="side_high"))
    )


def spec(quick: bool = False) -> SweepSpec:
    """The sweep: estimator × cameras × fallback × duration, and the references without occlusion."""
    durations = QUICK["durations_s"] if quick else DURATIONS_S
    variants = QUICK["variants"] if quick else tuple(VARIANTS)
    fallbacks = QUICK["fallbacks"] if quick else FALLBACKS
    start = QUICK["start_s"] if quick else START_S
    run = QUICK["duration"] if quick else base_config().duration
    cases: list[dict[str, Any]] = []
    tables = {c["name"]: c for c in to_dict(base_config())["sensors"]}
    for v in variants:
        for cams in CAMERAS:  # the encoder and the cameras of the line
            keys = {**VARIANTS[v][1], CAMS: [tables[n] for n in ("encoder", *CAMERAS[cams][1])]}
            cases.append({**keys, FALLBACK: "encoder", START: run, DUR: min(durations)})  # no occlusion
            which = [f for f in fallbacks if cams == "one" or f in FALLBACKS_TWO]
            cases += [{**keys, FALLBACK: f, START: start, DUR: d} for f in which for d in durations]
    fixed: dict[str, Any] = {"occluder.camera": "side"}
    if quick:
        fixed["duration"] = QUICK["duration"]
    return study_spec(
        "occlusion",
        quick,
        description="outcome of the carry vs occlusion duration of the side camera: one camera or "
        "two, fallback encoder / hold / stop",
        base=base_config(),
        seeds=QUICK["seeds"] if quick else SEEDS,
        metrics=[SYNC],
        fixed=fixed,
        cases=cases,
    )


_LOST = re.compile(r"lost at t = ([0-9.eE+-]+) s")


def lost_at(row: Mapping[str, Any]) -> float | None:
    """When a ``stopped`` row's point was lost [s] (from its message), None otherwise."""
    if row.get("status") != "stopped":
        return None
    m = _LOST.search(str(row.get("message", "")))
    return float(m.group(1)) if m else None


def classify(row: Mapping[str, Any], lost: bool | None) -> str:
    """The outcome code of a row (:data:`OUTCOMES`); ``lost``: whether its points were lost at some
    time (None: not known, as without a ``stop`` case to read it from)."""
    status = row.get("status")
    if status == "stopped":
        return "stopped"
    if status == "diverged":
        return "diverged"
    if status != "ok":
        return "failed"
    if not row.get("metrics", {}).get("grasp_held", 0.0):
        return "dropped"
    if lost is None:
        return "completes"
    return "fallback" if lost else "tracking"


def _key(params: Mapping[str, Any], seed: int) -> tuple[Any, ...]:
    return (
        params.get(BIAS),
        params.get(VEL),
        params.get(CAMS),
        params.get(START),
        round(float(params.get(DUR, 0.0)), 9),
        seed,
    )


def outcomes(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Each row's outcome code, its loss read from the ``stop`` row of the same estimator, cameras,
    occlusion and seed (:func:`classify`)."""
    stops = {_key(r["params"], r["seed"]): r for r in rows if r["params"].get(FALLBACK) == "stop"}
    out = []
    for r in rows:
        s = stops.get(_key(r["params"], r["seed"]))
        lost = None if s is None else s.get("status") == "stopped"
        out.append(classify(r, lost))
    return out


def _label(codes: Sequence[str]) -> str:
    """One code when the seeds agree, else ``"a/b"`` (in :data:`OUTCOMES` order)."""
    uniq = [c for c in OUTCOMES if c in codes]
    return "/".join(uniq)


def _variant(params: Mapping[str, Any]) -> str | None:
    return next((n for n, (_, k) in VARIANTS.items() if all(params.get(a) == b for a, b in k.items())), None)


def _cams(params: Mapping[str, Any]) -> str | None:
    v = params.get(CAMS)  # the table shows the sensor list by its names: "encoder+side+side_high"
    return next((n for n, (_, names) in CAMERAS.items() if v == "+".join(("encoder", *names))), None)


def _mean(vals: Sequence[float]) -> float | None:
    good = [v for v in vals if v is not None and math.isfinite(v)]
    return float(np.mean(good)) if good else None


def report(result: SweepResult, folder: Path) -> StudyReport:
    """Figure, findings and the paragraph of the occlusion study."""
    rows = result.ordered_rows()
    codes = outcomes(rows)
    folder.mkdir(parents=True, exist_ok=True)
    run_s = float(result.spec.fixed.get("duration", result.spec.base.duration))
    lines: dict[str, dict[str, Any]] = {}
    refs: dict[str, dict[str, Any]] = {}
    loss_delays: list[float] = []
    for v in VARIANTS:
        for cams in CAMERAS:
            mine = [
                (r, c)
                for r, c in zip(rows, codes)
                if _variant(r["params"]) == v and _cams(r["params"]) == cams
            ]
            if not mine:
                continue
            ref = [(r, c) for r, c in mine if float(r["params"][START]) >= run_s]
            if ref:
                refs[f"{v}/{cams}"] = {  # the plate never enters: nothing to lose
                    "max_sync_error_m": _mean(
                        [r["metrics"].get(SYNC, math.nan) for r, _ in ref if r["status"] == "ok"]
                    ),
                    "outcome": _label([classify(r, False) for r, _ in ref]),
                }
            occ = [(r, c) for r, c in mine if float(r["params"][START]) < run_s]
            for fb in FALLBACKS:
                pts = [(r, c) for r, c in occ if r["params"].get(FALLBACK) == fb]
                if not pts:
                    continue
                durs = sorted({round(float(r["params"][DUR]), 9) for r, _ in pts})
                entry: dict[str, Any] = {
                    "variant": v,
                    "cameras": cams,
                    "fallback": fb,
                    "label": f"{VARIANTS[v][0]}, {CAMERAS[cams][0]}, "
                    + (f"fallback {fb}" if cams == "one" else f"fallback {fb} (only)"),
                    "durations_s": durs,
                    "outcome": [],
                    "max_sync_error_m": [],
                    "max_tracking_error_m": [],
                    "lost_at_s": [],
                }
                for d in durs:
                    at = [(r, c) for r, c in pts if math.isclose(float(r["params"][DUR]), d)]
                    entry["outcome"].append(_label([c for _, c in at]))
                    ok = [r for r, _ in at if r["status"] == "ok"]
                    entry["max_sync_error_m"].append(_mean([r["metrics"].get(SYNC, math.nan) for r in ok]))
                    entry["max_tracking_error_m"].append(
                        _mean([worst_arm(r, "max_abs_tracking_error") for r in ok])
                    )
                    times = [t for r, _ in at if (t := lost_at(r)) is not None]
                    entry["lost_at_s"].append(min(times) if times else None)
                    loss_delays += [
                        t - float(r["params"][START]) for r, _ in at if (t := lost_at(r)) is not None
                    ]
                entry["reference"] = refs.get(f"{v}/{cams}")
                lines[f"{v}/{cams}/{fb}"] = entry
    fig_path = _figure(lines, folder / "occlusion.png")
    base = result.spec.base
    findings = {
        "seeds": len(result.spec.seeds),
        "start_s": next((float(r["params"][START]) for r in rows if float(r["params"][START]) < run_s), None),
        "max_coast_s": base.estimator.max_coast,
        "base_error_m": [float(math.hypot(a.base_error[0], a.base_error[1])) for a in base.arms],
        "loss_delay_s": [min(loss_delays), max(loss_delays)] if loss_delays else None,
        "lines": lines,
        "references": refs,
        "cases": len(result.cases),
        "counts": result.counts,
    }
    return StudyReport(findings, paragraph(findings), [fig_path])


def _figure(lines: dict[str, dict[str, Any]], path: Path) -> Path:
    names = list(lines)
    durs = sorted({d for e in lines.values() for d in e["durations_s"]})
    fig = Figure(figsize=(9.0, 1.2 + 0.38 * max(1, len(names))), layout="constrained")
    ax = fig.subplots()
    for i, name in enumerate(names):
        e = lines[name]
        ref = e.get("reference")
        cells = [(0, ref["outcome"], ref["max_sync_error_m"])] if ref is not None else []
        cells += [
            (1 + durs.index(d), code, sync)
            for d, code, sync in zip(e["durations_s"], e["outcome"], e["max_sync_error_m"])
        ]
        for j, code, sync in cells:
            first = code.split("/")[0]
            ax.add_patch(_rect(j, i, _COLOURS.get(first, "#ffffff"), hatch="//" if "/" in code else None))
            ax.text(
                j + 0.5,
                i + 0.5,
                "" if sync is None else f"{sync * 1e3:.2f}",
                ha="center",
                va="center",
                fontsize=7,
            )
    ax.set_xlim(0, len(durs) + 1)
    ax.set_ylim(len(names), 0)
    ax.axvline(1.0, color="k", lw=1.5)
    ax.set_xticks([j + 0.5 for j in range(len(durs) + 1)], ["none"] + [f"{d:g}" for d in durs])
    ax.set_yticks([i + 0.5 for i in range(len(names))], [lines[n]["label"] for n in names], fontsize=7)
    ax.set_xlabel("occlusion of side [s] (cell: max |sync error| [mm] of the runs that finished)")
    seen = {p for e in lines.values() for c in e["outcome"] for p in c.split("/")}
    seen |= {p for e in lines.values() if e.get("reference") for p in e["reference"]["outcome"].split("/")}
    shown = [c for c in OUTCOMES if c in seen]
    ax.legend(
        [_rect(0, 0, _COLOURS[c]) for c in shown],
        [OUTCOMES[c] for c in shown],
        fontsize=7,
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
    )
    ax.set_title(
        "pot carry, side camera occluded: outcome by duration (hatched: the seeds differ)", fontsize=9
    )
    return save_figure(fig, path)


def _rect(x: float, y: float, colour: str, hatch: str | None = None) -> Any:
    from matplotlib.patches import Rectangle

    return Rectangle((x, y), 1.0, 1.0, facecolor=colour, edgecolor="white", hatch=hatch, lw=1.0)


def _first(e: dict[str, Any], codes: Sequence[str]) -> float | None:
    """The shortest duration whose outcome (every seed) is one of ``codes``."""
    for d, c in zip(e["durations_s"], e["outcome"]):
        if all(part in codes for part in c.split("/")):
            return float(d)
    return None


def _span(e: dict[str, Any]) -> str:
    """The line's outcomes over the durations, runs of equal outcome merged."""
    out: list[tuple[str, float, float]] = []
    for d, c in zip(e["durations_s"], e["outcome"]):
        if out and out[-1][0] == c:
            out[-1] = (c, out[-1][1], d)
        else:
            out.append((c, d, d))
    words = []
    for c, lo, hi in out:
        text = " or ".join(OUTCOMES[p] for p in c.split("/"))
        words.append(f"{text} at {lo:g} s" if lo == hi else f"{text} for {lo:g}–{hi:g} s")
    return ", ".join(words)


def _tail(e: dict[str, Any]) -> str:
    """The max sync and tracking errors at the line's longest occlusion that finished."""
    pts = [
        (d, s, t)
        for d, s, t in zip(e["durations_s"], e["max_sync_error_m"], e["max_tracking_error_m"])
        if s is not None
    ]
    if not pts:
        return ""
    d, s, t = pts[-1]
    return f" (at {d:g} s: max sync error {mm(s)}, max tracking error {mm(t, 1)})"


def _range(lo_hi: Sequence[float], fmt: str) -> str:
    lo, hi = lo_hi
    return f"{lo:{fmt}}" if f"{lo:{fmt}}" == f"{hi:{fmt}}" else f"{lo:{fmt}}–{hi:{fmt}}"


def paragraph(f: dict[str, Any]) -> str:
    """The study's section text, every number from ``f``."""
    n = f["seeds"]
    lines, refs = f["lines"], f["references"]
    out = [
        f"The pot carry through the 60 Hz `side` camera on the lumped scene, thesis gains, fast sensing; "
        f"from t = {f['start_s']:g} s a plate hides both end effectors from `side` for the given time; "
        f"{n} seed{'s' if n != 1 else ''} per case. A point counts as lost once it has coasted "
        f"longer than `estimator.max_coast` = {f['max_coast_s']:g} s"
        + (
            f" (measured: the `stop` runs end {_range(f['loss_delay_s'], '.3f')} s after the plate arrives)."
            if f["loss_delay_s"]
            else "; no `stop` run lost a point."
        )
    ]
    for v, (vlabel, _) in VARIANTS.items():
        sent = []
        for cams, (clabel, _) in CAMERAS.items():
            ref = refs.get(f"{v}/{cams}")
            e_stop = lines.get(f"{v}/{cams}/stop")
            first_loss = _first(e_stop, ("stopped",)) if e_stop else None
            head = f"With {clabel}"
            if ref is not None:
                head += f" (no occlusion: {mm(ref['max_sync_error_m'])})"
            if e_stop is not None:
                longest = max(e_stop["durations_s"])
                head += (
                    f" the points are lost from an occlusion of {first_loss:g} s"
                    if first_loss is not None
                    else f" no point is lost up to {longest:g} s"
                )
            runs = [fb for fb in FALLBACKS if f"{v}/{cams}/{fb}" in lines]
            if runs == ["stop"] and e_stop is not None and first_loss is None:
                # no point lost: no fallback acts, every fallback would give this run
                sent.append(f"{head}, so no fallback acts: {_span(e_stop)}{_tail(e_stop)}")
                continue
            per_fb = [
                f"fallback `{fb}`: {_span(lines[f'{v}/{cams}/{fb}'])}{_tail(lines[f'{v}/{cams}/{fb}'])}"
                for fb in runs
            ]
            if runs == ["stop"]:
                per_fb.append("the other fallbacks are not run with two cameras")
            if per_fb:
                sent.append(head + "; " + "; ".join(per_fb))
        if sent:
            out.append(f"**{vlabel}** — " + ". ".join(sent) + ".")
    errs = [e for e in f["base_error_m"] if e > 0]
    fused_one = lines.get("fused/one/encoder")
    if fused_one is not None and errs:
        worst = max((s for s in fused_one["max_sync_error_m"] if s is not None), default=None)
        if worst is not None:
            out.append(
                f"On the `encoder` fallback `fused` loses what the camera gave it: the encoders carry the "
                f"hand-measured base, {mm(max(errs), 1)} off for one arm, and the max sync error reaches "
                f"{mm(worst)}; `vision` measured its bases by camera at start-up and keeps them."
            )
    return "\n\n".join(out)


STUDY = Study(
    name="occlusion",
    title="Outcome of the carry vs occlusion duration, one camera or two",
    summary="pot carry, side camera occluded 0.1-2 s (fast sensing): completes tracking / on fallback / "
    "stops, side alone vs side + side_high, fallback encoder / hold / stop, fused and encoder-carried vision",
    spec=spec,
    report=report,
)
