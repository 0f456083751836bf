"""What a tune writes: ``tune.json`` (every evaluation), ``tune.md`` and the terminal table.

Neither file holds a wall time or the number of workers: the same tune gives the same files byte
for byte, whatever ran it.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

from visionsync.atomic import OutputTarget, atomic_dir, to_json, write_json, write_text
from visionsync.environment import versions
from visionsync.sweep.tune import (
    GAIN_LABELS,
    INITIAL_STEP,
    METRIC,
    MIN_STEP,
    Evaluation,
    Margin,
    TuneResult,
    screen_size,
)

__all__ = ["TUNE_FILES", "tune_document", "tune_rows", "tune_table", "tune_markdown", "write_tune"]

#: What a tune folder holds (``--force`` replaces a folder that holds nothing else).
TUNE_FILES = ("tune.json", "tune.md")


def _evaluation(e: Evaluation) -> dict[str, Any]:
    return {
        "index": e.number,
        "phase": e.phase,
        "latency_s": e.latency,
        "gains": e.gains,
        "feasible": e.feasible,
        "stable": e.stable,
        "objective_m": e.objective if e.feasible else None,
        "peak_torque_Nm": e.peak_torque,
        "object_error_m": e.object_error,
        "reason": e.reason,
        "runs": list(e.runs),
    }


def _margin(m: Margin) -> dict[str, Any]:
    return {
        "latency_s": m.latency,
        "last_stable_s": m.last_ok,
        "first_unstable_s": m.first_bad,
        "margin_s": m.margin,
        "bracket_s": [0.0, m.top],
        "resolution_s": m.resolution,
    }


def tune_document(res: TuneResult) -> dict[str, Any]:
    """``tune.json``: conditions, box, method, every evaluation, the thesis's and the best, margins."""
    c = res.conditions
    return to_json(
        {
            "versions": versions(),
            "base": res.base_name,
            "conditions": {
                "latency_s": c.latency,
                "pixel_noise": c.noise,
                "link_delay_s": c.delay,
                "torque_max_Nm": c.torque_max,
                "object_max_m": c.object_max,
                "seeds": list(c.seeds),
            },
            "objective": f"worst {METRIC} over the seeds; infeasible: a run not ok, a peak torque "
            "above torque_max_Nm, or a max_abs_object_error_m above object_max_m",
            "space": {
                "log": True,
                "factor": res.space.factor,
                "centre": dict(res.space.centre),
                "bounds": {k: list(v) for k, v in res.space.bounds().items()},
            },
            "search": {
                "budget": res.budget,
                "seed": res.seed,
                "screen": screen_size(res.budget),
                "method": "thesis + scrambled Sobol' screen, then a compass search in unit log "
                "coordinates",
                "initial_step": INITIAL_STEP,
                "min_step": MIN_STEP,
            },
            "thesis": _evaluation(res.thesis),
            "best": None if res.best is None else _evaluation(res.best),
            "margins": {k: _margin(m) for k, m in res.margins.items()},
            "evaluations": [_evaluation(e) for e in res.evaluations],
            "base_config": res.base,
        }
    )


def _g(v: float) -> str:
    return f"{v:.4g}"


def _error_cell(e: Evaluation | None) -> str:
    if e is None:
        return "—"
    if e.feasible:
        return f"{e.objective * 1e3:.3f}"
    if not e.stable:
        bad = next(r for r in e.runs if r["status"] != "ok")
        return f"{bad['status']} (seed {bad['seed']})"
    return "torque over"


def _stable_cell(m: Margin | None) -> str:
    if m is None:
        return "—"
    if m.last_ok is None:
        return "unstable at 0"
    if m.first_bad is None:
        return f"≥ {m.last_ok * 1e3:.1f}"
    return f"{m.last_ok * 1e3:.1f}–{m.first_bad * 1e3:.1f}"


def _margin_cell(m: Margin | None) -> str:
    if m is None or m.margin is None:
        return "—"
    return ("≥ " if m.first_bad is None else "") + f"{m.margin * 1e3:+.1f}"


def tune_rows(res: TuneResult) -> list[tuple[str, str, str]]:
    """(quantity, thesis, tuned) rows of the table."""
    t, b = res.thesis, res.best
    mt, mb = res.margins.get("thesis"), res.margins.get("tuned")
    rows = [
        (f"{sym} [{unit}]", _g(t.gains[k]), "—" if b is None else _g(b.gains[k]))
        for k, (sym, unit) in GAIN_LABELS.items()
        if k in t.gains
    ]
    rows += [
        ("max sync error [mm]", _error_cell(t), _error_cell(b)),
        (
            "max pot error [mm]",
            f"{t.object_error * 1e3:.3f}" if t.stable else "—",
            "—" if b is None else f"{b.object_error * 1e3:.3f}",
        ),
        (
            "peak torque [N m]",
            _g(t.peak_torque) if t.stable else "—",
            "—" if b is None else _g(b.peak_torque),
        ),
        ("stable up to latency [ms]", _stable_cell(mt), _stable_cell(mb if b is not None else None)),
        ("margin to instability [ms]", _margin_cell(mt), _margin_cell(mb if b is not None else None)),
    ]
    return rows


def _conditions(res: TuneResult) -> str:
    c = res.conditions
    noise = "the base's" if c.noise is None else f"{c.noise:g} grey levels"
    delay = "the base's" if c.delay is None else f"{c.delay * 1e3:g} ms"
    phases = Counter(e.phase for e in res.evaluations)
    return (
        f"{res.base_name or 'base'} at latency {c.latency * 1e3:.1f} ms, pixel noise {noise}, link delay "
        f"{delay}; {len(c.seeds)} seed(s) {list(c.seeds)}, peak torque ≤ {c.torque_max:g} N m"
        + ("" if c.object_max is None else f", pot error ≤ {c.object_max * 1e3:g} mm")
        + "; "
        f"{len(res.evaluations) - phases['margin']} candidates ("
        + ("the base's gains, " if phases["base"] else "")
        + f"{phases['screen']} screened, {phases['refine']} refined, search seed {res.seed}), "
        f"{phases['margin']} margin evaluations; "
        f"runs: {sum(len(e.runs) for e in res.evaluations)}"
    )


def _box(res: TuneResult) -> str:
    parts = [
        f"{GAIN_LABELS[k][0]} {_g(lo)}–{_g(hi)} {GAIN_LABELS[k][1]}"
        for k, (lo, hi) in res.space.bounds().items()
    ]
    f = res.space.factor
    return f"box (log, 1/{f:g}–{f:g}× the thesis's): " + ", ".join(parts)


def _notes(res: TuneResult) -> list[str]:
    out = []
    if not res.thesis.feasible:
        out.append(f"thesis infeasible: {res.thesis.reason}")
    if res.best is None:
        out.append("no candidate evaluated is feasible: every one stopped or exceeded a bound (tune.json "
                   "says which); a larger --budget screens more of the box")
    m = next(iter(res.margins.values()), None)
    if m is not None:
        out.append(
            f"margin: the largest latency at which every seed's run finishes ok, bisected over "
            f"0–{m.top * 1e3:g} ms to {m.resolution * 1e3:g} ms; margin = that − {m.latency * 1e3:.1f} ms"
        )
    return out


def tune_table(res: TuneResult) -> str:
    """The terminal table, with the conditions above and the notes below."""
    rows = [("", "thesis", "tuned"), *tune_rows(res)]
    w = [max(len(r[i]) for r in rows) for i in range(3)]
    lines = [f"tune: {_conditions(res)}", _box(res), ""]
    lines += [f"{a:<{w[0]}}  {b:>{w[1]}}  {c:>{w[2]}}" for a, b, c in rows]
    return "\n".join(lines + [""] + _notes(res))


def tune_markdown(res: TuneResult) -> str:
    """``tune.md``: the table as Markdown, the conditions, the box and the notes."""
    lines = ["# Gain tuning", "", _conditions(res) + ".", "", _box(res) + ".", "", "| | thesis | tuned |",
             "|---|---:|---:|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in tune_rows(res)]
    lines += [""] + [f"- {n}" for n in _notes(res)]
    return "\n".join(lines) + "\n"


def write_tune(res: TuneResult, target: OutputTarget) -> list[Path]:
    """Write ``tune.json`` and ``tune.md`` into the new folder ``target``, atomically."""
    with atomic_dir(target) as tmp:
        write_json(tmp / "tune.json", tune_document(res))
        write_text(tmp / "tune.md", tune_markdown(res))
    return [target.path / name for name in TUNE_FILES]
