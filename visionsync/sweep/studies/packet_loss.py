"""Study: synchronization error against packet loss on the link, independent and in bursts.

The pot carry with encoders at 1 kHz (preset ``pot_carry_encoder``) and the case study's gains.
Each controller's message to its peer is lost independently with probability ``link.loss``, or
in bursts (a Gilbert–Elliott channel: ``link.p_good_bad`` per message into a bad state that loses
every message, ``link.p_bad_good`` out of it, so a burst lasts 1 / p_bad_good messages on average).
Bursty cases are set to the same long-run loss rate as the independent ones,
p_good_bad = L p_bad_good / (1 − L), so the two compare at equal rate. A lost message leaves the
receiver holding its peer's last error (``link.missing = "hold"``). Each point runs over five
seeds (the losses are random); with no delay and with a 20 ms delay.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from visionsync.plots.run import save_figure
from visionsync.sweep.run import SweepResult
from visionsync.sweep.spec import SweepSpec
from visionsync.sweep.studies.analysis import curve, mm, select
from visionsync.sweep.studies.base import Study, StudyReport, study_spec

__all__ = ["STUDY", "spec", "report", "loss_rate", "LOSSES", "BURSTS", "DELAYS"]

METRIC = "max_abs_sync_error_m"
LOSS, PGB, PBG, BURST, D = "link.loss", "link.p_good_bad", "link.p_bad_good", "link.burst_loss", "link.delay"
#: Long-run loss rates of the independent cases.
LOSSES = (0.0, 0.1, 0.2, 0.3, 0.5, 0.7, 0.8, 0.9, 0.95, 0.98)
#: Mean burst lengths [messages = ms at 1 kHz] and their loss rates (p_good_bad <= 1 caps them).
BURSTS = (10, 100)
BURST_LOSSES = (0.1, 0.2, 0.3, 0.5, 0.7, 0.8, 0.9)
#: One-way delays [s].
DELAYS = (0.0, 0.02)
SEEDS = 5
QUICK: dict[str, Any] = {
    "losses": (0.0, 0.5, 0.9),
    "bursts": (10,),
    "burst_losses": (0.5,),
    "delays": (0.0,),
    "seeds": 2,
}


def loss_rate(params: Mapping[str, Any]) -> float:
    """The long-run fraction of messages lost, from a row's link params."""
    pgb, pbg = float(params.get(PGB) or 0.0), float(params.get(PBG) or 1.0)
    if pgb > 0:
        bad = pgb / (pgb + pbg)
        return float(bad * float(params.get(BURST, 1.0)) + (1 - bad) * float(params.get(LOSS) or 0.0))
    return float(params.get(LOSS) or 0.0)


def spec(quick: bool = False) -> SweepSpec:
    """The sweep: independent loss rates, then bursts of each length at equal rates, × delays."""
    q: dict[str, Any] = (
        QUICK
        if quick
        else {
            "losses": LOSSES,
            "bursts": BURSTS,
            "burst_losses": BURST_LOSSES,
            "delays": DELAYS,
            "seeds": SEEDS,
        }
    )
    cases: list[dict[str, Any]] = [{LOSS: L, PGB: 0.0, PBG: 1.0} for L in q["losses"]]
    for n in q["bursts"]:
        pbg = 1.0 / n
        for L in q["burst_losses"]:
            cases.append({LOSS: 0.0, PGB: L * pbg / (1 - L), PBG: pbg})
    return study_spec(
        "packet_loss",
        quick,
        description="max synchronization error vs loss on the link, independent and bursty",
        base="pot_carry_encoder",
        seeds=q["seeds"],
        metrics=[METRIC],
        fixed={BURST: 1.0},
        cases=cases,
        grid={D: list(q["delays"])},
    )


def _kind(r: Mapping[str, Any]) -> str:
    pgb = float(r["params"].get(PGB) or 0.0)
    return "independent" if pgb == 0 else f"bursts of {1.0 / float(r['params'][PBG]):.0f} ms"


def report(result: SweepResult, folder: Path) -> StudyReport:
    """Figures, findings and the paragraph of the packet-loss study."""
    rows = result.ordered_rows()
    delays = sorted({float(r["params"][D]) for r in rows})
    kinds = sorted({_kind(r) for r in rows}, key=lambda k: (k != "independent", len(k), k))
    folder.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(5.2 * len(delays), 4.2), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(delays), sharey=True))
    per: dict[str, dict[str, Any]] = {}
    for ax, d in zip(axes, delays):
        at_d = select(rows, link__delay=d)
        lossless = curve([r for r in at_d if loss_rate(r["params"]) == 0], lambda r: 0.0, METRIC)
        ref = float(lossless.mean[0]) if lossless.x.size else math.nan
        for n, kind in enumerate(kinds):
            rs = [r for r in at_d if _kind(r) == kind or loss_rate(r["params"]) == 0]
            c = curve(rs, lambda r: loss_rate(r["params"]), METRIC)
            color = f"C{n}"
            ax.plot(c.x * 100, c.mean * 1e3, "o-", ms=3, color=color, label=kind)
            ax.fill_between(c.x * 100, c.lo * 1e3, c.hi * 1e3, color=color, alpha=0.2, lw=0)
            if c.bad.any():
                ax.plot(
                    c.x[c.bad] * 100,
                    np.full(int(c.bad.sum()), 0.97),
                    "x",
                    color="red",
                    transform=ax.get_xaxis_transform(),
                    clip_on=False,
                )
            ratio = c.mean / ref if ref > 0 else c.mean * math.nan
            doubled = next((float(x) for x, v in zip(c.x, ratio) if v >= 2.0), None)
            per[f"{kind} @ {d * 1e3:.0f} ms"] = {
                "kind": kind,
                "delay_s": d,
                "loss_rate": c.x.tolist(),
                "max_sync_error_m": c.mean.tolist(),
                "std_m": c.std.tolist(),
                "min_m": c.lo.tolist(),
                "max_m": c.hi.tolist(),
                "any_not_ok": bool(c.bad.any()),
                "lossless_m": ref,
                "ratio_to_lossless": [None if not math.isfinite(v) else float(v) for v in ratio],
                "rate_at_which_error_doubles": doubled,
            }
        ax.set_title(f"one-way delay {d * 1e3:.0f} ms", fontsize=9)
        ax.set_xlabel("messages lost (long-run rate) [%]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    axes[0].set_ylabel("max |sync error| [mm] (mean, band min-max over seeds)")
    fig.suptitle("pot carry, encoders: sync error vs packet loss on the link", fontsize=9)
    fig_path = save_figure(fig, folder / "packet_loss.png")
    findings = {
        "metric": METRIC,
        "seeds": len(result.spec.seeds),
        "lines": per,
        "cases": len(result.cases),
        "counts": result.counts,
    }
    return StudyReport(findings, paragraph(findings), [fig_path])


def _value(line: dict[str, Any], rate: float) -> float | None:
    for x, v in zip(line["loss_rate"], line["max_sync_error_m"]):
        if math.isclose(x, rate, abs_tol=1e-9) and math.isfinite(v):
            return float(v)
    return None


def _compare(ind: dict[str, Any], other: dict[str, Any], rate: float) -> str | None:
    a, b = _value(ind, rate), _value(other, rate)
    if a is None or b is None:
        return None
    word = "more" if b > a else "less"
    return f"{other['kind']} raise it {word} ({mm(b, 3)} against {mm(a, 3)})"


def paragraph(f: dict[str, Any]) -> str:
    """The study's section text, every number from ``f``."""
    lines = f["lines"]
    out = []
    for d in sorted({ln["delay_s"] for ln in lines.values()}):
        group = [ln for ln in lines.values() if ln["delay_s"] == d]
        ind = next((ln for ln in group if ln["kind"] == "independent"), None)
        if ind is None:
            continue
        text = [
            f"At {d * 1e3:.0f} ms one-way delay the lossless max synchronization error is "
            f"{mm(ind['lossless_m'], 3)}."
        ]
        marks = [r for r in (0.5, 0.9, 0.98) if _value(ind, r) is not None]
        if marks:
            doubled = ind["rate_at_which_error_doubles"]
            text.append(
                "Independent losses raise it to "
                + ", ".join(f"{mm(_value(ind, r), 3)} at {r * 100:.0f} %" for r in marks)
                + " of messages lost"
                + (
                    f"; it first reaches twice the lossless error at {doubled * 100:.0f} % on this grid."
                    if doubled is not None
                    else "; it never reaches twice the lossless error on this grid."
                )
            )
        cmp = [c for ln in group if ln is not ind for c in [_compare(ind, ln, 0.9)] if c is not None]
        if cmp:
            text.append(
                "Against independent losses at the same long-run rate of 90 %, " + "; ".join(cmp) + "."
            )
        out.append(" ".join(text))
    out.append(
        f"Each point is the mean over {f['seeds']} seeds (the band in the figure spans their minimum and "
        "maximum; at high loss rates the seeds spread widely). A lost message leaves the receiver holding "
        "its peer's last error."
    )
    return "\n\n".join(out)


STUDY = Study(
    name="packet_loss",
    title="Synchronization vs packet loss on the link",
    summary="pot carry, encoders: max sync error vs independent and bursty (Gilbert-Elliott) message "
    "loss at equal long-run rates, 5 seeds, with 0 and 20 ms delay",
    spec=spec,
    report=report,
)
