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
from visionsync.sweep.spec import SweepSpec, parse_spec
from visionsync.sweep.studies.analysis import Curve, crossing, curve, first_bad, mm, select
from visionsync.sweep.studies.base import Study, StudyReport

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
    return parse_spec(
        {
            "name": "network_delay" + ("_quick" if quick else ""),
            "description": "max synchronization error vs one-way link delay, for several K_eps and beta",
            "base": "pot_carry_encoder",
            "seeds": [0],
            "metrics": [METRIC, RMS],
            "cases": cases,
            "grid": {D: [round(d * 1e-3, 6) for d in ds]},
        },
        source="study network_delay",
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
        "_curve": c,
    }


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
    bounds = [p["unstable_times_delay"] for p in per if p["unstable_times_delay"] is not None]
    below = [
        p["stable_times_delay"]
        for p in per
        if p["unstable_times_delay"] is not None and p["stable_times_delay"] is not None
    ]
    return {
        "per_delay": per,
        "best_times_delay_median": float(np.median(inner)) if inner else None,
        "best_times_delay_range": [float(min(inner)), float(max(inner))] if inner else None,
        "interior_optima": len(inner),
        "boundary_times_delay_range": (
            [float(max(below)) if below else None, float(min(bounds))] if bounds else None
        ),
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


def paragraph(f: dict[str, Any]) -> str:
    """The study's section text, every number from ``f``."""
    cs = f["case_study"]
    delays = cs["delays_s"]
    d_max = max(delays) if delays else 0.0
    mid = min(delays, key=lambda d: abs(d - 0.03)) if delays else 0.0
    out = [
        f"With the case study's gains (K_ε = {K0:g} N/m, β = {B0:g} 1/s) and encoders at 1 kHz, the "
        f"max synchronization error of the pot carry grows from {mm(cs['max_sync_error_m_at_0'])} "
        f"without delay to {mm(_at(cs, mid))} at {mid * 1e3:.0f} ms one way; without synchronization it "
        f"is {mm(f['nosync_max_sync_error_m'])} whatever the delay."
    ]
    if cs["crossing_delay_s"] is None:
        out.append(
            f"Synchronization keeps paying on this measure up to {d_max * 1e3:.0f} ms: the line stays "
            "below the no-synchronization one"
            + (
                f" (on the RMS sync error it crosses at {_ms(cs['crossing_delay_rms_s'])})."
                if cs["crossing_delay_rms_s"] is not None
                else ", on the RMS sync error too."
            )
        )
    else:
        out.append(
            f"It stops paying at {_ms(cs['crossing_delay_s'])}, where it crosses the "
            "no-synchronization error."
        )
    out.append(
        "The loop "
        + (
            f"goes unstable at {_ms(cs['unstable_delay_s'])}."
            if cs["unstable_delay_s"] is not None
            else f"stays stable up to {d_max * 1e3:.0f} ms with these gains."
        )
    )

    def describe(lines: list[dict[str, Any]], name: str, unit: str) -> str:
        parts = []
        for ln in lines:
            g = ln["k_eps" if name == "K_ε" else "beta"]
            bits = []
            if ln["crossing_delay_s"] is not None:
                bits.append(f"crosses no-sync at {_ms(ln['crossing_delay_s'])}")
            if ln["unstable_delay_s"] is not None:
                bits.append(f"unstable from {_ms(ln['unstable_delay_s'])}")
            parts.append(
                f"{name} = {g:g}{unit}: {mm(ln['max_sync_error_m_at_0'])} at 0 ms"
                + (", " + ", ".join(bits) if bits else ", stable and below no-sync throughout")
            )
        return "; ".join(parts)

    out.append("\n\nAlong the K_ε lines (β = 75): " + describe(f["k_eps_lines"], "K_ε", " N/m") + ".")
    out.append("\n\nAlong the β lines (K_ε = 10): " + describe(f["beta_lines"], "β", " 1/s") + ".")
    ob = f["beta_times_delay"]
    ok_ = f["k_eps_times_delay"]
    lit = ["\n\nThe literature's optimum of coupling gain × delay near 0.74:"]
    if ob["best_times_delay_median"] is not None:
        lo, hi = ob["best_times_delay_range"]
        lit.append(
            f"with β (a rate, so β τ is a number) the β of least max sync error at each delay gives "
            f"β τ = {ob['best_times_delay_median']:.2f} (median over the {ob['interior_optima']} delays "
            f"whose optimum lies inside the grid; range {lo:.2f}–{hi:.2f})."
        )
    else:
        lit.append(
            "no delay of the grid has its least-error β inside the β grid, so β τ at the optimum "
            "cannot be read from this sweep."
        )
    if ob["boundary_times_delay_range"] is not None:
        lo_b, hi_b = ob["boundary_times_delay_range"]
        lit.append(
            f"The stability boundary lies at β τ between {lo_b:.2f} and {hi_b:.2f} (largest stable, "
            "smallest unstable product over the delays; π/2 ≈ 1.57 bounds the scalar loop "
            "ẋ = −β x(t − τ))."
        )
    if ok_["best_times_delay_median"] is not None:
        lit.append(
            f"With K_ε the product at the optimum is {ok_['best_times_delay_median']:.3g} N s/m, a "
            "dimensional number, so the 0.74 does not transfer to it."
        )
    else:
        lit.append(
            "Along K_ε the least error sits at the grid's edge at every delay (K_ε barely acts below "
            "about 1000 N/m: its force K_ε ε is small next to the sliding term), so K_ε τ has no "
            "optimum here."
        )
    out.append(" ".join(lit))
    return " ".join(out).replace(" \n\n", "\n\n")


STUDY = Study(
    name="network_delay",
    title="Synchronization vs network delay between the controllers",
    summary="pot carry, encoders: max sync error vs one-way link delay (0-100 ms) for K_eps and beta "
    "lines and no sync; crossing, instability, K_eps x delay and beta x delay maps",
    spec=spec,
    report=report,
)
