"""Study: synchronization error against the network delay between the two controllers.

The pot carry of sec. 5.2 with encoders at 1 kHz (preset ``pot_carry_encoder``); the link between
the controllers delays each controller's tracking error by ``link.delay`` (one way). Lines of
K_ε (at the case study's β = 75) and of β (at K_ε = 10), and the arms without synchronization
(``controller.coupling.kind = "none"``, which the link does not touch). Measured:

* where synchronization stops paying: the delay at which a line's max synchronization error
  rises to the no-synchronization value (linear between grid points);
* where the loop goes unstable: the first delay at which the run diverges (runaway torque);
* the K_ε × delay and β × delay maps, and the gain × delay products at the optimum and at the
  boundary (the literature's coupling gain × delay optimum near 0.74: checked with β, the one
  coupling gain that is a rate [1/s], so that β τ is a number; K_ε [N/m] × τ is not).

The runs are deterministic (encoders, a fixed delay): one seed.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from visionsync.plots.run import save_figure
from visionsync.sweep.figures import plot_map
from visionsync.sweep.run import SweepResult
from visionsync.sweep.spec import SweepSpec
from visionsync.sweep.studies.analysis import Curve, crossing, curve, first_bad, mm, select
from visionsync.sweep.studies.base import Study, StudyReport, study_spec
from visionsync.sweep.studies.prose import Choice, Sentence, each, numbers, pick, prose

__all__ = ["STUDY", "spec", "report", "K_EPS", "BETA", "DELAYS_MS"]

METRIC = "max_abs_sync_error_m"
RMS = "rms_sync_error_m"
KIND, K, B, D = (
    "controller.coupling.kind",
    "controller.coupling.k_eps",
    "controller.coupling.beta",
    "link.delay",
)
#: The case study's gains (Table 5.2 / the preset).
K0, B0 = 10.0, 75.0
#: K_ε lines [N/m] (at β = 75) and β lines [1/s] (at K_ε = 10).
K_EPS = (10.0, 30.0, 100.0, 300.0, 1000.0, 3000.0, 10000.0, 30000.0)
BETA = (25.0, 50.0, 75.0, 100.0, 150.0, 200.0, 300.0, 400.0, 600.0)
#: One-way delays [ms].
DELAYS_MS = tuple(range(0, 101, 5))
QUICK = {"k_eps": (10.0, 1000.0), "beta": (75.0, 300.0), "delays_ms": (0, 30, 60)}


def spec(quick: bool = False) -> SweepSpec:
    """The sweep: no-sync, the K_ε lines and the β lines, each over the delays."""
    ks, bs, ds = (QUICK["k_eps"], QUICK["beta"], QUICK["delays_ms"]) if quick else (K_EPS, BETA, DELAYS_MS)
    cases: list[dict[str, Any]] = [{KIND: "none"}]
    cases += [{KIND: "cross", K: k, B: B0} for k in ks]
    cases += [{KIND: "cross", K: K0, B: b} for b in bs if b != B0]
    return study_spec(
        "network_delay",
        quick,
        description="max synchronization error vs one-way link delay, for several K_eps and beta",
        base="pot_carry_encoder",
        seeds=[0],
        metrics=[METRIC, RMS],
        cases=cases,
        grid={D: [round(d * 1e-3, 6) for d in ds]},
    )


def _ms(v: float | None) -> str:
    return "n/a" if v is None else f"{v * 1e3:.1f} ms"


def _line(rows: list[dict[str, Any]], k: float, b: float, nosync: Curve) -> dict[str, Any]:
    c = curve(
        select(
            rows,
            controller__coupling__kind="cross",
            controller__coupling__k_eps=k,
            controller__coupling__beta=b,
        ),
        D,
        METRIC,
    )
    r = curve(
        select(
            rows,
            controller__coupling__kind="cross",
            controller__coupling__k_eps=k,
            controller__coupling__beta=b,
        ),
        D,
        RMS,
    )
    ref = np.interp(c.x, nosync.x, nosync.mean)
    ref_rms = np.interp(r.x, *_rms_nosync(rows))
    return {
        "k_eps": k,
        "beta": b,
        "delays_s": c.x.tolist(),
        "max_sync_error_m": c.mean.tolist(),
        "diverged": c.bad.tolist(),
        "max_sync_error_m_at_0": float(c.mean[0]) if c.x.size and c.x[0] == 0 else None,
        "crossing_delay_s": crossing(c.x, c.mean, ref),
        "crossing_delay_rms_s": crossing(r.x, r.mean, ref_rms),
        "unstable_delay_s": first_bad(c),
        "closest_ratio_to_nosync": _closest(c, ref)[0],
        "closest_delay_s": _closest(c, ref)[1],
        "_curve": c,
    }


def _closest(c: Curve, ref: np.ndarray) -> tuple[float | None, float | None]:
    """The largest ratio of the line to no-sync over the delays where it finished ok, and where."""
    ratio = np.where(c.bad | ~np.isfinite(c.mean), -np.inf, c.mean / ref)
    if not ratio.size or not np.isfinite(ratio.max()):
        return None, None
    i = int(np.argmax(ratio))
    return float(ratio[i]), float(c.x[i])


def _rms_nosync(rows: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    c = curve(select(rows, controller__coupling__kind="none"), D, RMS)
    return c.x, c.mean


def _optimum(lines: list[dict[str, Any]], gain: str) -> dict[str, Any]:
    """Per delay: the gain with the least max sync error (finished runs), and the smallest gain
    that diverged; their products with the delay."""
    delays = sorted({d for ln in lines for d in ln["delays_s"]})
    gains = sorted(ln[gain] for ln in lines)
    per = []
    for d in delays:
        if d <= 0:
            continue
        best, best_v, unstable, stable_max = None, math.inf, None, None
        for ln in sorted(lines, key=lambda ln: ln[gain]):
            if d not in ln["delays_s"]:
                continue
            i = ln["delays_s"].index(d)
            if ln["diverged"][i]:
                unstable = ln[gain] if unstable is None else min(unstable, ln[gain])
                continue
            if unstable is None:
                stable_max = ln[gain]
            v = ln["max_sync_error_m"][i]
            if math.isfinite(v) and v < best_v:
                best, best_v = ln[gain], v
        if best is None:
            continue
        per.append(
            {
                "delay_s": d,
                "best": best,
                "best_times_delay": best * d,
                "best_at_edge": best in (gains[0], gains[-1]),
                "largest_stable": stable_max,
                "smallest_unstable": unstable,
                "unstable_times_delay": None if unstable is None else unstable * d,
                "stable_times_delay": None if stable_max is None else stable_max * d,
            }
        )
    inner = [p["best_times_delay"] for p in per if not p["best_at_edge"]]
    brackets: list[dict[str, Any]] = []  # runs of delays with the same stable/unstable bracket
    for p in per:
        if p["smallest_unstable"] is None:
            continue
        key = (p["largest_stable"], p["smallest_unstable"])
        if brackets and (brackets[-1]["largest_stable"], brackets[-1]["smallest_unstable"]) == key:
            brackets[-1]["to_s"] = p["delay_s"]
        else:
            brackets.append(
                {
                    "from_s": p["delay_s"],
                    "to_s": p["delay_s"],
                    "largest_stable": key[0],
                    "smallest_unstable": key[1],
                }
            )
    return {
        "per_delay": per,
        "best_times_delay_median": float(np.median(inner)) if inner else None,
        "best_times_delay_range": [float(min(inner)), float(max(inner))] if inner else None,
        "interior_optima": len(inner),
        "interior_delays_s": [p["delay_s"] for p in per if not p["best_at_edge"]],
        "boundary": brackets,
    }


def _panel(ax: Any, lines: list[dict[str, Any]], label: str, unit: str, nosync: Curve) -> None:
    for n, ln in enumerate(lines):
        c: Curve = ln["_curve"]
        color = f"C{n % 10}"
        ok = ~c.bad
        ax.plot(
            c.x[ok] * 1e3,
            c.mean[ok] * 1e3,
            "o-",
            ms=3,
            lw=1.2,
            color=color,
            label=f"{label} = {ln[label_key(label)]:g}{unit}",
        )
        d0 = first_bad(c)
        if d0 is not None:
            ax.axvline(d0 * 1e3, color=color, ls=":", lw=1.0)
            ax.plot(
                c.x[c.bad] * 1e3,
                np.full(int(c.bad.sum()), 0.97),
                "x",
                color=color,
                ms=6,
                mew=1.5,
                transform=ax.get_xaxis_transform(),
                clip_on=False,
            )
        if ln["crossing_delay_s"] is not None:
            y = float(np.interp(ln["crossing_delay_s"], nosync.x, nosync.mean))
            ax.plot(ln["crossing_delay_s"] * 1e3, y * 1e3, "s", mfc="none", color=color, ms=8)
    ax.plot(nosync.x * 1e3, nosync.mean * 1e3, "k--", lw=1.5, label="no synchronization")
    ax.set_yscale("log")
    ax.set_xlabel("one-way link delay [ms]")
    ax.set_ylabel("max |sync error| [mm]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")


def label_key(label: str) -> str:
    return "k_eps" if label.startswith("K") else "beta"


def report(result: SweepResult, folder: Path) -> StudyReport:
    """Figures, findings and the paragraph of the network-delay study."""
    rows = result.ordered_rows()
    nosync = curve(select(rows, controller__coupling__kind="none"), D, METRIC)
    ks = sorted(
        {
            float(r["params"][K])
            for r in select(rows, controller__coupling__beta=B0, controller__coupling__kind="cross")
        }
    )
    bs = sorted(
        {
            float(r["params"][B])
            for r in select(rows, controller__coupling__k_eps=K0, controller__coupling__kind="cross")
        }
    )
    k_lines = [_line(rows, k, B0, nosync) for k in ks]
    b_lines = [_line(rows, K0, b, nosync) for b in bs]
    base = next(ln for ln in k_lines if ln["k_eps"] == K0)
    opt_b, opt_k = _optimum(b_lines, "beta"), _optimum(k_lines, "k_eps")

    folder.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(11.0, 4.4), layout="constrained")
    a1, a2 = fig.subplots(1, 2, sharey=True)
    _panel(a1, k_lines, "K_eps", " N/m", nosync)
    a1.set_title(f"K_eps lines (beta = {B0:g} 1/s)", fontsize=9)
    _panel(a2, b_lines, "beta", " 1/s", nosync)
    a2.set_title(f"beta lines (K_eps = {K0:g} N/m)", fontsize=9)
    fig.suptitle(
        "pot carry, encoders: max sync error vs link delay (x: diverged, dotted: first divergence, "
        "square: crosses no-sync)",
        fontsize=9,
    )
    curves = save_figure(fig, folder / "network_delay_curves.png")

    fig = Figure(figsize=(11.0, 4.4), layout="constrained")
    m1, m2 = fig.subplots(1, 2)
    k_rows = select(rows, controller__coupling__kind="cross", controller__coupling__beta=B0)
    b_rows = select(rows, controller__coupling__kind="cross", controller__coupling__k_eps=K0)
    plot_map(m1, k_rows, D, K, METRIC)
    m1.set_title(f"K_eps x delay (beta = {B0:g})", fontsize=9)
    plot_map(m2, b_rows, D, B, METRIC)
    m2.set_title(f"beta x delay (K_eps = {K0:g})", fontsize=9)
    fig.suptitle("max sync error [m]; x: diverged, red line: stability boundary", fontsize=9)
    maps = save_figure(fig, folder / "network_delay_maps.png")

    strip = lambda ln: {k: v for k, v in ln.items() if not k.startswith("_")}  # noqa: E731
    findings = {
        "metric": METRIC,
        "nosync_max_sync_error_m": float(np.nanmean(nosync.mean)) if nosync.x.size else None,
        "case_study": strip(base),
        "k_eps_lines": [strip(ln) for ln in k_lines],
        "beta_lines": [strip(ln) for ln in b_lines],
        "beta_times_delay": opt_b,
        "k_eps_times_delay": opt_k,
        "cases": len(result.cases),
        "counts": result.counts,
    }
    return StudyReport(findings, paragraph(findings), [curves, maps])


def _at(line: dict[str, Any], delay_s: float) -> float | None:
    for d, v, bad in zip(line["delays_s"], line["max_sync_error_m"], line["diverged"]):
        if math.isclose(d, delay_s) and not bad:
            return float(v)
    return None


def _ms_range(a: float, b: float) -> str:
    return f"{a * 1e3:.0f} ms" if math.isclose(a, b) else f"{a * 1e3:.0f}–{b * 1e3:.0f} ms"


def _k_onset(lines: list[dict[str, Any]], tol: float = 0.05) -> float | None:
    """The smallest K_ε whose no-delay error differs from the smallest K_ε's by more than ``tol``."""
    ref = lines[0]["max_sync_error_m_at_0"] if lines else None
    for ln in lines[1:]:
        v = ln["max_sync_error_m_at_0"]
        if ref and v is not None and abs(v - ref) > tol * ref:
            return float(ln["k_eps"])
    return None


#: The literature's optimum of the coupling gain x delay product.
LITERATURE_GAIN_DELAY = 0.74

#: The first paragraph: the case study's line against the delay.
CASE_STUDY_TEXT: tuple[Sentence, ...] = (
    "With the case study's gains (K_ε = {k0:g} N/m, β = {b0:g} 1/s) and encoders at 1 kHz, the max "
    "synchronization error of the pot carry grows from {at_0} without delay to {at_mid} at {mid_ms:.0f} ms "
    "one way; without synchronization it is {nosync} whatever the delay (the link is not used).",
    Choice("crosses", {
        False: "On this measure synchronization never stops paying up to {d_max_ms:.0f} ms: the line comes "
        "closest to the no-synchronization error at {closest} ({closest_pct:.0f} % of it) and falls again "
        "at longer delays{rms}",
        True: "It stops paying at {crossing}, where it crosses the no-synchronization error.",
    }),
    Choice("any_line_crosses", {
        False: "No line of the sweep crosses the no-synchronization error while it is stable: where "
        "synchronization stops paying, it is by going unstable.",
    }),
    Choice("unstable", {
        True: "The case study's loop goes unstable at {unstable_at}.",
        False: "The case study's loop stays stable up to {d_max_ms:.0f} ms.",
    }),
)
#: The end of the never-stops-paying sentence: where the line's RMS crosses no-sync's.
RMS_TEXT = Choice("rms_crosses", {
    True: ", and its RMS crosses at {rms_crossing}.",
    False: ", its RMS staying below as well.",
})
#: The second paragraph (clauses, joined as they are): the β lines and the stability boundary.
BETA_TEXT: tuple[Sentence, ...] = (
    "β sets both the benefit and the risk: without delay a larger β synchronizes better ({ends})",
    Choice("any_unstable", {True: "; {unstable}"}),
    Choice("any_stable", {True: ", while β ≤ {stable_max:g} stays stable to {d_max_ms:.0f} ms"}),
    Choice("any_boundary", {
        True: ". The stability boundary ({brackets}) is a gain threshold more than a constant β τ: the "
        "smallest unstable β τ is {products} (π/2 ≈ 1.57 bounds the scalar loop ẋ = −β x(t − τ))",
    }),
    ".",
)
BETA_END = "{at_0} at β = {beta:g}"
BETA_UNSTABLE = "β = {beta:g} is unstable from {unstable}"
BRACKET = Choice("bounded", {
    True: "{delays}: {largest_stable:g} < β_crit ≤ {smallest_unstable:g}",
    False: "{delays}: β_crit ≤ {smallest_unstable:g}",
})
BRACKET_PRODUCT = "{product:.2g} at {from_ms:.0f} ms"
#: The third paragraph: the gain x delay optimum, with β and with K_ε.
LITERATURE_TEXT: tuple[Sentence, ...] = (
    "The literature's optimum of coupling gain × delay near {literature:g}:",
    Choice("beta_optimum", {
        True: "with β (a rate, so β τ is a number) the β of least max sync error at each delay gives "
        "β τ = {median:.2f} (median over the {optima} delays {optima_delays} whose optimum lies inside the "
        "β grid; range {lo:.2f}–{hi:.2f}; the β grid is coarse, {grid} 1/s), {times:.1f}× the literature's "
        "value; beyond {last_ms:.0f} ms the least error is at the smallest β of the grid.",
        False: "no delay of the grid has its least-error β inside the β grid, so β τ at the optimum "
        "cannot be read from this sweep.",
    }),
    "{k_eps}",
)
#: The K_ε sentence of the third paragraph (clauses, joined as they are).
K_EPS_TEXT: tuple[Sentence, ...] = (
    Choice("onset", {
        True: "K_ε acts only at large values: without delay the error changes by less than 5 % below "
        "K_ε = {onset_k:g} N/m",
        False: "K_ε barely changes the error on this grid",
    }),
    Choice("k_optimum", {
        True: "; the K_ε of least error jumps between the ends and the middle of the grid from one delay "
        "to the next (K_ε τ at the {k_optima} interior optima: {lo_k:.3g}–{hi_k:.3g} N s/m, a dimensional "
        "product), so no K_ε × delay optimum shows here",
    }),
    ".",
)


def _case_study_values(f: dict[str, Any], d_max: float) -> dict[str, Any]:
    """The numbers of :data:`CASE_STUDY_TEXT`."""
    cs = f["case_study"]
    mid = min(cs["delays_s"], key=lambda d: abs(d - 0.03)) if cs["delays_s"] else 0.0
    lines = f["k_eps_lines"] + f["beta_lines"]
    v = {
        "k0": K0,
        "b0": B0,
        "at_0": mm(cs["max_sync_error_m_at_0"]),
        "at_mid": mm(_at(cs, mid)),
        "mid_ms": mid * 1e3,
        "nosync": mm(f["nosync_max_sync_error_m"]),
        "d_max_ms": d_max * 1e3,
        "crosses": cs["crossing_delay_s"] is not None,
        "crossing": _ms(cs["crossing_delay_s"]),
        "closest": _ms(cs["closest_delay_s"]),
        "closest_pct": (cs["closest_ratio_to_nosync"] or 0) * 100,
        "rms_crosses": cs["crossing_delay_rms_s"] is not None,
        "rms_crossing": _ms(cs["crossing_delay_rms_s"]),
        "any_line_crosses": any(ln["crossing_delay_s"] is not None for ln in lines),
        "unstable": cs["unstable_delay_s"] is not None,
        "unstable_at": _ms(cs["unstable_delay_s"]),
    }
    return {**v, "rms": pick(RMS_TEXT, v)}


def _beta_values(f: dict[str, Any], d_max: float) -> dict[str, Any]:
    """The numbers of :data:`BETA_TEXT`."""
    bl = f["beta_lines"]
    stable = [ln["beta"] for ln in bl if ln["unstable_delay_s"] is None]
    unstable = [
        {"beta": ln["beta"], "unstable": _ms(ln["unstable_delay_s"])}
        for ln in bl
        if ln["unstable_delay_s"] is not None
    ]
    brackets = [
        {
            **b,
            "bounded": b["largest_stable"] is not None,
            "delays": _ms_range(b["from_s"], b["to_s"]),
            "product": b["smallest_unstable"] * b["from_s"],
            "from_ms": b["from_s"] * 1e3,
        }
        for b in f["beta_times_delay"]["boundary"]
    ]
    ends = [{"at_0": mm(ln["max_sync_error_m_at_0"]), "beta": ln["beta"]} for ln in (bl[0], bl[-1])]
    return {
        "ends": each(BETA_END, ends),
        "any_unstable": bool(unstable),
        "unstable": each(BETA_UNSTABLE, unstable),
        "any_stable": bool(stable),
        "stable_max": max(stable, default=None),
        "d_max_ms": d_max * 1e3,
        "any_boundary": bool(brackets),
        "brackets": each(BRACKET, brackets, "; "),
        "products": each(BRACKET_PRODUCT, brackets),
    }


def _literature_values(f: dict[str, Any]) -> dict[str, Any]:
    """The numbers of :data:`LITERATURE_TEXT` and :data:`K_EPS_TEXT`."""
    ob, ok_ = f["beta_times_delay"], f["k_eps_times_delay"]
    onset = _k_onset(f["k_eps_lines"])
    v: dict[str, Any] = {
        "literature": LITERATURE_GAIN_DELAY,
        "beta_optimum": ob["best_times_delay_median"] is not None,
        "onset": onset is not None,
        "onset_k": onset,
        "k_optimum": ok_["best_times_delay_range"] is not None,
    }
    if v["beta_optimum"]:
        ds = ob["interior_delays_s"]
        v["lo"], v["hi"] = ob["best_times_delay_range"]
        v |= {
            "median": ob["best_times_delay_median"],
            "optima": ob["interior_optima"],
            "optima_delays": _ms_range(min(ds), max(ds)),
            "grid": numbers(ln["beta"] for ln in f["beta_lines"]),
            "times": ob["best_times_delay_median"] / LITERATURE_GAIN_DELAY,
            "last_ms": max(ds) * 1e3,
        }
    if v["k_optimum"]:
        v["lo_k"], v["hi_k"] = ok_["best_times_delay_range"]
        v["k_optima"] = ok_["interior_optima"]
    return {**v, "k_eps": prose(K_EPS_TEXT, v, sep="")}


def paragraph(f: dict[str, Any]) -> str:
    """The study's section text, every number from ``f``: :data:`CASE_STUDY_TEXT`, :data:`BETA_TEXT`
    and :data:`LITERATURE_TEXT` filled from the numbers measured there."""
    delays = f["case_study"]["delays_s"]
    d_max = max(delays) if delays else 0.0
    return "\n\n".join((
        prose(CASE_STUDY_TEXT, _case_study_values(f, d_max)),
        prose(BETA_TEXT, _beta_values(f, d_max), sep=""),
        prose(LITERATURE_TEXT, _literature_values(f)),
    ))


STUDY = Study(
    name="network_delay",
    title="Synchronization vs network delay between the controllers",
    summary="pot carry, encoders: max sync error vs one-way link delay (0-100 ms) for K_eps and beta "
    "lines and no sync; crossing, instability, K_eps x delay and beta x delay maps",
    spec=spec,
    report=report,
)
