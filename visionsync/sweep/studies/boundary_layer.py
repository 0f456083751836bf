"""Study: the boundary layer's trade-off, chatter against tracking error, through a noisy camera.

The pot carry closed through the 60 Hz `side` camera (preset ``pot_carry_vision``, thesis gains,
one frame late) on the lumped scene (``pot_carry_vertical``), ``vision`` with the encoders carrying
the camera position (``estimator.velocity = "encoder"``), :data:`PIXEL_NOISE` grey levels of
pixel noise (fast sensing: its errors drawn from the camera's measured model, interpolated between
the levels measured), so that the surface s = q̇ − q̇_r carries the camera's noise through x̃ and ε.
The robust term (eq. 3.17):

* ``sign`` — −k sgn(s), the reference, at each gain k of :data:`GAINS_NM`;
* ``saturation`` — −k sat(s / Φ), the boundary layer of thickness Φ [rad/s] over :data:`PHIS`;
* ``none`` — no robust term: the torque variation the rest of the loop has anyway (the floor any
  Φ tends to).

Measured, over the steady window (t >= 1 s; the second half of a short run): the torque's total
variation per second (``chatter_tv_Nm_per_s``, worse arm), its share above 20 Hz, the zero
crossings of s, and the RMS tracking error of the worse arm over the run. :func:`tradeoff`
finds the Φ where the total variation drops :data:`TV_FACTOR` times below ``sign``'s with at
most :data:`TRACK_INCREASE` more tracking error, if there is one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from visionsync.plots.run import save_figure
from visionsync.sweep.run import SweepResult
from visionsync.sweep.spec import SweepSpec
from visionsync.sweep.studies.analysis import Curve, crossing, curve, mm
from visionsync.sweep.studies.base import Study, StudyReport, study_spec
from visionsync.sweep.studies.prose import Choice, Sentence, each, numbers, pick, plural, prose
from visionsync.sweep.studies.vision_noise import worst_arm

__all__ = [
    "STUDY",
    "spec",
    "report",
    "paragraph",
    "tradeoff",
    "equal_slope",
    "PHIS",
    "GAINS_NM",
    "PIXEL_NOISE",
    "TV_FACTOR",
    "TRACK_INCREASE",
]

TV, HF, ZC = "chatter_tv_Nm_per_s", "chatter_hf_share_pct", "s_zero_crossings_per_s"
#: The worse arm's RMS tracking error, derived per row.
TRACK = "rms_tracking_error_m"
KIND, K, PHI = "controller.robust.kind", "controller.robust.k", "controller.robust.phi"
#: Boundary-layer thicknesses Φ [rad/s] (log grid).
PHIS = (0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0)
#: Robust gains k [N m].
GAINS_NM = (10.0, 20.0, 40.0)
#: Pixel noise of the camera [grey levels].
PIXEL_NOISE = 8.0
#: The chatter target: total variation at least this many times below ``sign``'s ...
TV_FACTOR = 5.0
#: ... for at most this much more RMS tracking error (relative).
TRACK_INCREASE = 0.20
SEEDS = 3
QUICK: dict[str, Any] = {"phis": (0.1, 1.0), "gains": (20.0,), "seeds": 1, "duration": 1.0}


def spec(quick: bool = False) -> SweepSpec:
    """The sweep: ``none``; per gain ``sign`` and ``saturation`` over Φ."""
    phis = QUICK["phis"] if quick else PHIS
    gains = QUICK["gains"] if quick else GAINS_NM
    cases: list[dict[str, Any]] = [{KIND: "none", K: 0.0, PHI: PHIS[0]}]
    for k in gains:
        cases.append({KIND: "sign", K: k, PHI: PHIS[0]})
        cases += [{KIND: "saturation", K: k, PHI: p} for p in phis]
    fixed: dict[str, Any] = {
        "scene": "pot_carry_vertical",
        "sensors.side.sensing": "fast",
        "sensors.side.pixel_noise": PIXEL_NOISE,
        "estimator.base_bias": False,
        "estimator.velocity": "encoder",
    }
    if quick:
        fixed["duration"] = QUICK["duration"]
    return study_spec(
        "boundary_layer",
        quick,
        description="torque chatter and tracking error vs boundary-layer thickness (sat) against sgn, "
        "through a noisy camera",
        base="pot_carry_vision",
        seeds=QUICK["seeds"] if quick else SEEDS,
        metrics=[TV, TRACK],
        fixed=fixed,
        cases=cases,
    )


def tradeoff(
    phi: ArrayLike,
    tv_ratio: ArrayLike,
    track_increase: ArrayLike,
    factor: float = TV_FACTOR,
    increase: float = TRACK_INCREASE,
) -> dict[str, Any]:
    """Where a boundary layer meets both bounds of the chatter target.

    Args:
        phi: Φ, increasing, shape (n,) [rad/s].
        tv_ratio: ``sign``'s total variation over the boundary layer's at each Φ, shape (n,).
        track_increase: the boundary layer's RMS tracking error over ``sign``'s, minus 1, shape (n,).
        factor, increase: the bounds: ``tv_ratio >= factor`` and ``track_increase <= increase``.

    Returns:
        ``phi_tv``: the first Φ where the ratio reaches ``factor`` (linear in log Φ between grid
        points; None if it never does); ``phi_track``: the first Φ where the tracking increase
        reaches ``increase`` (None if it never does); ``window``: [lo, hi] of Φ meeting both
        (lo = ``phi_tv``, hi = ``phi_track`` or the grid's last Φ), None when ``phi_tv`` is None or
        beyond ``phi_track``; ``grid``: the grid's Φ meeting both. NaN points (runs that did not
        finish) end the searches there and meet nothing.
    """
    p = np.asarray(phi, dtype=float)
    r = np.asarray(tv_ratio, dtype=float)
    t = np.asarray(track_increase, dtype=float)
    lp = np.log(p)
    at_tv = crossing(lp, r, np.full(p.size, factor))
    at_track = crossing(lp, t, np.full(p.size, increase))
    phi_tv = None if at_tv is None else float(math.exp(at_tv))
    phi_track = None if at_track is None else float(math.exp(at_track))
    window = None
    if phi_tv is not None and (phi_track is None or phi_tv <= phi_track):
        window = [phi_tv, phi_track if phi_track is not None else float(p[-1])]
    with np.errstate(invalid="ignore"):
        meets = (r >= factor) & (t <= increase)
    return {"phi_tv": phi_tv, "phi_track": phi_track, "window": window, "grid": p[meets].tolist()}


def _clean(a: Any) -> list[float | None]:
    return [None if v is None or not math.isfinite(v) else float(v) for v in np.asarray(a, dtype=float)]


def _kind(rows: Sequence[dict[str, Any]], kind: str, k: float | None = None) -> list[dict[str, Any]]:
    return [
        r
        for r in rows
        if r["params"].get(KIND) == kind and (k is None or math.isclose(float(r["params"][K]), k))
    ]


def _point(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    cs = {m: curve(rows, lambda r: 0.0, m) for m in (TV, HF, ZC, TRACK)}
    return {
        "tv_Nm_per_s": _clean(cs[TV].mean)[0],
        "hf_share_pct": _clean(cs[HF].mean)[0],
        "zero_crossings_per_s": _clean(cs[ZC].mean)[0],
        "rms_tracking_error_m": _clean(cs[TRACK].mean)[0],
        "stopped": bool(cs[TV].bad[0]),
    }


def _against_sign(axes: Sequence[Any], colour: str, k: float, sgn: dict[str, Any], c_tv: Curve,
                  c_trk: Curve) -> dict[str, Any]:
    """A gain's ``sat`` points against its ``sgn`` reference (drawn: ``sgn``'s levels and the
    trade-off): the TV reduction, the tracking change and :func:`tradeoff`."""
    a_tv, a_trk, a_off = axes
    a_tv.axhline(sgn["tv_Nm_per_s"], color=colour, ls="--", lw=1.0, label=f"sgn, k = {k:g} N m")
    a_trk.axhline(sgn["rms_tracking_error_m"] * 1e3, color=colour, ls="--", lw=1.0)
    ratio = np.where(c_tv.bad, np.nan, sgn["tv_Nm_per_s"] / c_tv.mean)
    inc = np.where(c_trk.bad, np.nan, c_trk.mean / sgn["rms_tracking_error_m"] - 1.0)
    good = np.isfinite(ratio) & np.isfinite(inc)
    a_off.plot(inc[good] * 100.0, ratio[good], "o-", ms=3, color=colour, label=f"k = {k:g} N m")
    for x, y, p in zip(inc[good] * 100.0, ratio[good], c_tv.x[good]):
        if p < 0.1:  # the thin layers crowd near (0 %, 1x): left unlabelled
            continue
        a_off.annotate(f"{p:g}", (x, y), fontsize=6, xytext=(2, 2), textcoords="offset points")
    return {
        "tv_ratio": _clean(ratio),
        "track_increase": _clean(inc),
        "tradeoff": tradeoff(c_tv.x, ratio, inc),
    }


def _gain_line(axes: Sequence[Any], n: int, k: float, sgn_rows: Sequence[dict[str, Any]],
               sat_rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Gain ``k``'s ``sat`` line over Φ (the ``n``-th colour), its ``sgn`` reference and, where that
    finished, the points against it (:func:`_against_sign`); drawn on the TV and tracking axes."""
    a_tv, a_trk, _ = axes
    sgn = _point(sgn_rows) if sgn_rows else None
    c_tv, c_trk, c_hf, c_zc = (curve(sat_rows, PHI, m) for m in (TV, TRACK, HF, ZC))
    colour = f"C{n}"
    ok = ~c_tv.bad
    a_tv.plot(c_tv.x[ok], c_tv.mean[ok], "o-", ms=3, color=colour, label=f"sat, k = {k:g} N m")
    a_trk.plot(c_trk.x[ok], c_trk.mean[ok] * 1e3, "o-", ms=3, color=colour, label=f"sat, k = {k:g} N m")
    for ax, c, scale in ((a_tv, c_tv, 1.0), (a_trk, c_trk, 1e3)):
        ax.fill_between(c.x[ok], c.lo[ok] * scale, c.hi[ok] * scale, color=colour, alpha=0.15, lw=0)
        _mark_bad(ax, c, colour, n)
    entry: dict[str, Any] = {
        "k_Nm": k,
        "phi": c_tv.x.tolist(),
        "tv_Nm_per_s": _clean(c_tv.mean),
        "hf_share_pct": _clean(c_hf.mean),
        "zero_crossings_per_s": _clean(c_zc.mean),
        "rms_tracking_error_m": _clean(c_trk.mean),
        "stopped": c_tv.bad.tolist(),
        "sign": sgn,
    }
    if sgn is not None and not sgn["stopped"] and sgn["tv_Nm_per_s"] and sgn["rms_tracking_error_m"]:
        return entry | _against_sign(axes, colour, k, sgn, c_tv, c_trk)
    return entry | {"tv_ratio": None, "track_increase": None, "tradeoff": None}


def _frame(axes: Sequence[Any], none: dict[str, Any] | None) -> None:
    """The axes' labels, the no-robust-term levels and the trade-off's target region."""
    a_tv, a_trk, a_off = axes
    if none is not None and none["tv_Nm_per_s"] is not None:
        a_tv.axhline(none["tv_Nm_per_s"], color="k", ls=":", lw=1.0, label="no robust term")
    if none is not None and none["rms_tracking_error_m"] is not None:
        a_trk.axhline(none["rms_tracking_error_m"] * 1e3, color="k", ls=":", lw=1.0, label="no robust term")
    for ax in (a_tv, a_trk):
        ax.set_xscale("log")
        ax.set_xlabel("boundary layer Φ [rad/s]")
        ax.grid(True, which="both", alpha=0.3)
    a_tv.set_yscale("log")
    a_tv.set_ylabel("torque total variation [N m/s] (worse arm, t >= 1 s)")
    a_tv.set_title("chatter (dashed: sgn, dotted: none)", fontsize=9)
    a_tv.legend(fontsize=6)
    a_trk.set_ylabel("RMS tracking error [mm] (worse arm)")
    a_trk.set_title("tracking (dashed: sgn, dotted: none)", fontsize=9)
    a_trk.legend(fontsize=6)
    a_off.axvline(TRACK_INCREASE * 100.0, color="k", ls="--", lw=1.0)
    a_off.axhline(TV_FACTOR, color="k", ls="--", lw=1.0)
    a_off.set_yscale("log")
    (x0, x1), (y0, y1) = a_off.get_xlim(), a_off.get_ylim()
    y1 = max(y1, TV_FACTOR * 1.5)
    a_off.fill_between([min(x0, 0.0), TRACK_INCREASE * 100.0], TV_FACTOR, y1, color="0.9", zorder=0)
    a_off.set_xlim(x0, max(x1, TRACK_INCREASE * 100.0 * 1.2))
    a_off.set_ylim(y0, y1)
    a_off.set_xlabel("RMS tracking error vs sgn [%]")
    a_off.set_ylabel("TV(sgn) / TV(sat) [×]")
    a_off.set_title(
        f"trade-off (labels: Φ); target ≥ {TV_FACTOR:g}× for ≤ +{TRACK_INCREASE * 100:g} %", fontsize=9
    )
    a_off.grid(True, which="both", alpha=0.3)
    a_off.legend(fontsize=6)


def report(result: SweepResult, folder: Path) -> StudyReport:
    """Figure, findings and the paragraph of the boundary-layer study."""
    rows = [{**r, "metrics": {**r.get("metrics", {}), TRACK: worst_arm(r)}} for r in result.ordered_rows()]
    folder.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(12.0, 4.2), layout="constrained")
    axes = fig.subplots(1, 3)
    none_rows = _kind(rows, "none")
    none = _point(none_rows) if none_rows else None
    gains = sorted({float(r["params"][K]) for r in rows if r["params"].get(KIND) != "none"})
    lines: dict[str, dict[str, Any]] = {}
    for n, k in enumerate(gains):
        sat_rows = _kind(rows, "saturation", k)
        if sat_rows:
            lines[f"{k:g}"] = _gain_line(axes, n, k, _kind(rows, "sign", k), sat_rows)
    _frame(axes, none)
    fig.suptitle(
        f"pot carry through the side camera, {PIXEL_NOISE:g} grey levels of pixel noise (fast sensing): "
        "boundary layer sat(s/Φ) against sgn(s)",
        fontsize=9,
    )
    fig_path = save_figure(fig, folder / "boundary_layer.png")
    findings = {
        "seeds": len(result.spec.seeds),
        "pixel_noise": PIXEL_NOISE,
        "equal_slope": equal_slope(lines),
        "tv_factor": TV_FACTOR,
        "track_increase": TRACK_INCREASE,
        "none": none,
        "lines": lines,
        "cases": len(result.cases),
        "counts": result.counts,
    }
    return StudyReport(findings, paragraph(findings), [fig_path])


def equal_slope(lines: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """The finished ``sat`` points grouped by the gain inside the layer, k / Φ [N m s/rad]: groups of
    two or more (from two or more k), by increasing k / Φ, each ``{"slope", "k", "phi", "tv",
    "track"}`` (lists in increasing k)."""
    groups: dict[float, list[tuple[float, float, float, float]]] = {}
    for e in lines.values():
        for p, tv, trk, bad in zip(e["phi"], e["tv_Nm_per_s"], e["rms_tracking_error_m"], e["stopped"]):
            if bad or tv is None or trk is None:
                continue
            groups.setdefault(round(e["k_Nm"] / p, 6), []).append((e["k_Nm"], p, tv, trk))
    out = []
    for slope in sorted(groups):
        pts = sorted(groups[slope])
        if len(pts) >= 2:
            out.append(
                {
                    "slope": slope,
                    "k": [q[0] for q in pts],
                    "phi": [q[1] for q in pts],
                    "tv": [q[2] for q in pts],
                    "track": [q[3] for q in pts],
                }
            )
    return out


def _mark_bad(ax: Any, c: Curve, colour: str, n: int) -> None:
    if c.bad.any():
        ax.plot(
            c.x[c.bad],
            np.full(int(c.bad.sum()), 0.97 - 0.03 * n),
            "x",
            color=colour,
            transform=ax.get_xaxis_transform(),
            clip_on=False,
        )


def _tv(v: float | None) -> str:
    return "n/a" if v is None else f"{v:,.0f} N m/s".replace(",", " ")


#: The paragraphs: the setting, no robust term, each gain's (:data:`GAIN_TEXT`), the verdict over
#: the gains and the runs of equal k / Φ.
TEXT: tuple[Sentence, ...] = (
    "The pot carry through the 60 Hz `side` camera, {pixel_noise:g} grey levels of pixel noise (fast "
    "sensing), `vision` encoder-carried with the thesis's gains; torque total variation (TV) per second and "
    "RMS tracking error of the worse arm, mean over {seeds}. The target: TV at least {fac:g}× below "
    "`sgn`'s for at most {inc_pct:g} % more tracking error.",
    Choice("none_held", {
        True: "Without a robust term: TV {none_tv}, RMS tracking {none_track} — the floor of TV that a thick "
        "layer tends to, and the tracking it gives back.",
    }),
    "{gains}",
    Choice("met", {
        True: "The target is met at k = {met_k} N m.",
        False: "The target is met at none of the gains with a `sgn` reference (k = {judged_k} N m): no Φ "
        "both cuts the chatter {fac:g}× and keeps the tracking error within +{inc_pct:g} %.",
    }),
    Choice("slopes", {
        True: "Inside the layer `sat` is a linear gain k/Φ on s: where |s| stays below Φ, runs of equal k/Φ "
        "should match whatever k is, and where it does not, k itself acts. Measured, by k/Φ [N m s/rad]: "
        "{groups}.",
    }),
)
#: A gain's paragraph: its ``sgn`` diverged, or ``sgn``, the ``sat`` points against it and the verdict.
GAIN_TEXT = Choice("sign_stopped", {
    True: "**k = {k:g} N m**: `sgn` diverges (no reference at this gain){sat_stops}{sat_holds}.",
    False: "**k = {k:g} N m**: `sgn` TV {sgn_tv} ({hf:.1f} % above 20 Hz, {zc:.0f} zero crossings of s per "
    "second), RMS tracking {sgn_track}. `sat` (TV reduction, tracking change): {points}.{verdict}",
})
SAT_STOPS = "; `sat` diverges too at Φ = {phis}"
SAT_HOLDS = "; it holds at {held}"
HELD_POINT = "Φ = {phi:g}: TV {tv}, RMS tracking {track}"
POINT = Choice("stops", {True: "Φ = {phi:g}: stops", False: "Φ = {phi:g}: {ratio:.1f}×, {change:+.1f} %"})
#: Whether a gain's ``sat`` meets the target (none when it has no trade-off).
VERDICT = Choice("verdict", {
    "window": " The target holds for Φ ≈ {lo:.3g}–{hi:.3g} rad/s (interpolated in log Φ){on_grid}.",
    "short": " No Φ of the grid cuts TV {fac:g}× (at most {best:.1f}×): the target is not met.",
    "no_run": " No run finished.",
    "apart": " The target is not met at any Φ: TV falls {fac:g}× only from Φ ≈ {phi_tv:.3g} rad/s, while "
    "tracking is already +{inc_pct:g} % from Φ ≈ {phi_track:.3g} rad/s.",
})
ON_GRID = Choice("grid_meets", {True: "; on the grid at Φ = {grid}", False: "; no grid point meets both"})
SLOPE_GROUP = "k/Φ = {slope:g}: TV {tvs}, tracking {tracks}"
SLOPE_TV = "{tv} (k {k:g})"


def _verdict(e: dict[str, Any]) -> dict[str, Any]:
    """The numbers of :data:`VERDICT` for a gain's line ``e``."""
    to = e["tradeoff"]
    if to is None:
        return {"verdict": None}
    if to["window"] is not None:
        on_grid = pick(ON_GRID, {"grid_meets": bool(to["grid"]), "grid": numbers(to["grid"])})
        return {"verdict": "window", "lo": to["window"][0], "hi": to["window"][1], "on_grid": on_grid}
    if to["phi_tv"] is None:
        best = max((r for r in e["tv_ratio"] if r is not None), default=None)
        return {"verdict": "no_run" if best is None else "short", "best": best}
    return {"verdict": "apart", "phi_tv": to["phi_tv"], "phi_track": to["phi_track"]}


def _gain_values(e: dict[str, Any], v: dict[str, Any]) -> dict[str, Any]:
    """The numbers of :data:`GAIN_TEXT` for a gain's line ``e`` (``v``: the paragraph's)."""
    sgn = e["sign"]
    g = {**v, "k": e["k_Nm"], "sign_stopped": sgn["stopped"]}
    if sgn["stopped"]:
        stops = [p for p, s in zip(e["phi"], e["stopped"]) if s]
        held = [
            {"phi": p, "tv": _tv(tv), "track": mm(t)}
            for p, tv, t, bad in zip(e["phi"], e["tv_Nm_per_s"], e["rms_tracking_error_m"], e["stopped"])
            if not bad
        ]
        g["sat_stops"] = SAT_STOPS.format(phis=numbers(stops)) if stops else ""
        g["sat_holds"] = SAT_HOLDS.format(held=each(HELD_POINT, held, "; ")) if held else ""
        return g
    points = [
        {
            "phi": p,
            "stops": bad or r is None or t is None,
            "ratio": r,
            "change": None if t is None else t * 100,
        }
        for p, r, t, bad in zip(e["phi"], e["tv_ratio"], e["track_increase"], e["stopped"])
    ]
    g |= {"sgn_tv": _tv(sgn["tv_Nm_per_s"]), "hf": sgn["hf_share_pct"], "zc": sgn["zero_crossings_per_s"],
          "sgn_track": mm(sgn["rms_tracking_error_m"]), "points": each(POINT, points, "; ")}
    return {**g, "verdict": pick(VERDICT, {**g, **_verdict(e)})}


def _values(f: dict[str, Any]) -> dict[str, Any]:
    """The numbers of :data:`TEXT`."""
    none = f["none"]
    v: dict[str, Any] = {
        "pixel_noise": f["pixel_noise"],
        "seeds": plural(f["seeds"], "seed"),
        "fac": f["tv_factor"],
        "inc_pct": f["track_increase"] * 100,
        "none_held": none is not None and not none["stopped"],
    }
    if v["none_held"]:
        v |= {"none_tv": _tv(none["tv_Nm_per_s"]), "none_track": mm(none["rms_tracking_error_m"])}
    lines = f["lines"].values()
    v["gains"] = each(GAIN_TEXT, (_gain_values(e, v) for e in lines if e["sign"] is not None), "\n\n")
    judged = {e["k_Nm"]: e["tradeoff"]["window"] for e in lines if e.get("tradeoff")}
    met = [k for k, w in judged.items() if w is not None]
    v |= {"met": bool(met) if judged else None, "met_k": numbers(met), "judged_k": numbers(judged)}
    groups = [
        {
            "slope": g["slope"],
            "tvs": each(SLOPE_TV, ({"tv": _tv(tv), "k": k} for k, tv in zip(g["k"], g["tv"])), " vs "),
            "tracks": " vs ".join(mm(t) for t in g["track"]),
        }
        for g in f.get("equal_slope") or []
    ]
    return v | {"slopes": bool(groups), "groups": each(SLOPE_GROUP, groups, "; ")}


def paragraph(f: dict[str, Any]) -> str:
    """The study's section text, every number from ``f``: :data:`TEXT` filled from the numbers
    measured there."""
    return prose(TEXT, _values(f), "\n\n")


STUDY = Study(
    name="boundary_layer",
    title="Chatter vs tracking: the boundary layer's thickness",
    summary="pot carry through the side camera with pixel noise (fast sensing): torque TV and tracking error "
    "vs boundary layer Φ 0.01-5 rad/s (sat) against sgn, k = 10, 20, 40 N m; the Φ range meeting 5x / +20 %",
    spec=spec,
    report=report,
)
