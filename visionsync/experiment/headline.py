"""The comparison's result in words: three or four sentences computed from its rows.

1. Which real feedback holds the pot best with synchronization (:func:`~visionsync.experiment.
   compare_rows.best_row`), by its largest synchronization error, against the next best and the
   ``ideal`` reference;
2. what synchronization buys (nosync / sync of the largest synchronization error) for every
   column whose two runs finished, and what it costs (tracking and pot error it adds);
3. every column that stopped, with its cause (:func:`stop_cause`): what stopped it, read from the
   run's recorded message, and why, from the run's config and its partner run (with
   synchronization only: the coupling is the cause; with and without: the feedback is);
4. the columns skipped, with their reasons.

Nothing here names a mode: every sentence follows from the rows given, so rows where another
mode wins, or where every mode stops, give other sentences.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence

import numpy as np

from visionsync.experiment.compare_rows import (
    REFERENCE,
    RunRow,
    best_row,
    columns_of,
    finished_pairs,
    partner,
)

__all__ = ["headline", "stop_cause", "what_stopped", "display_names", "loop_rate", "camera_delay"]

#: A difference smaller than this share of the other value is no cost [1].
_COST_SHARE = 0.05
#: ... or smaller than this [m].
_COST_FLOOR_M = 5e-5
_NUMBERS = ("no", "One", "Two", "Three", "Four", "Five", "Six", "Seven", "Eight", "Nine", "Ten")


# ------------------------------------------------------------------ numbers in words
def _mm_number(v_m: float) -> str:
    v = 1e3 * v_m
    return f"{v:.0f}" if v >= 100 else f"{v:.1f}" if v >= 10 else f"{v:.2f}"


def _mm(v_m: float | None) -> str:
    return "n/a" if v_m is None else f"{_mm_number(v_m)} mm"


def _big(v: float) -> str:
    """``4.7·10⁶`` (two digits, a power of ten)."""
    e = int(math.floor(math.log10(abs(v)))) if v else 0
    m = v / 10**e
    sup = str(e).translate(str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻"))
    return f"{m:.1f}·10{sup}" if abs(e) >= 4 else f"{v:.3g}"


def _times(r: float) -> str:
    return f"{r:.0f}×" if r >= 10 else f"{r:.1f}×"


def _s(t: float | None) -> str:
    return "?" if t is None else f"{t:.2f} s"


def _newtons(f: float) -> str:
    return f"{f:.0f} N" if f >= 10 else f"{f:.1f} N"


def _diag_max(value: object) -> float:
    a = np.asarray(value, dtype=float)
    return float(np.max(np.diag(a) if a.ndim == 2 else a))


def display_names(rows: Sequence[RunRow]) -> dict[str, str]:
    """Each column's name in prose: the mode, with its estimator where the camera modes ran
    under more than one (``vision (dynamics)``)."""
    estimators = {r.estimator for r in rows if r.estimator is not None}
    return {c: (c.replace(":", " (") + ")" if ":" in c and len(estimators) > 1 else c.partition(":")[0])
            for c in columns_of(rows)}


# ------------------------------------------------------------------ why a run stopped
def what_stopped(row: RunRow) -> str:
    """What stopped ``row``, in words, from its recorded message."""
    msg = row.message or ""
    if row.status == "error":
        return f"an error: {msg}"
    if "runaway torque" in msg:
        m = re.search(r"\|tau\| = ([0-9.eE+-]+)", msg)
        return f"a runaway torque of {_big(float(m.group(1)))} N m" if m else "a runaway torque"
    if "singular" in msg:
        m = re.search(r"\|sin q2\| = ([0-9.eE+-]+)", msg)
        return f"a singular Jacobian at |sin q₂| = {float(m.group(1)):.2g}" if m else "a singular Jacobian"
    if "lost at t" in msg:
        m = re.search(r"point '([^']+)' lost", msg)
        return f"{m.group(1) if m else 'a point'} lost with fallback 'stop'"
    if "non-finite" in msg:
        return "a non-finite state"
    return msg.partition(": ")[2] or row.status


def loop_rate(row: RunRow) -> float:
    """The rate the synchronization error decays at, 2β + Λ [rad/s] (the largest of each gain)."""
    c = row.config.controller
    return 2.0 * _diag_max(c.coupling.beta) + _diag_max(c.lam)


def camera_delay(row: RunRow) -> tuple[float, float, float]:
    """(rate [Hz], latency [s], delay [s]) of the fastest loop camera: the delay from capture to
    use is the latency plus half a frame period on average (the frame is held until the next)."""
    cam = max(row.config.cameras, key=lambda c: c.rate)
    return cam.rate, cam.latency, cam.latency + 0.5 / cam.rate


def _camera_gives_rates(row: RunRow) -> bool:
    """Whether the end effectors' rates the synchronization terms act on come from a camera
    filter: ``vision_only``, or ``vision`` with the point filter's own velocity."""
    cfg = row.config
    if not cfg.cameras or cfg.estimator.kind not in ("kalman", "finite_difference"):
        return False
    return row.mode == "vision_only" or (row.mode == "vision" and cfg.estimator.velocity == "filter")


def _late(rate: float, latency: float) -> str:
    frames = latency * rate
    if abs(frames - round(frames)) < 1e-6 and round(frames) >= 1:
        n = int(round(frames))
        return "one frame late" if n == 1 else f"{n} frames late"
    return f"{1e3 * latency:.0f} ms late"


def _camera_loop(row: RunRow) -> str:
    w = loop_rate(row)
    rate, latency, delay = camera_delay(row)
    return (f"the synchronization loop (2β + Λ ≈ {w:.0f} rad/s) cannot run through a {rate:g} Hz camera "
            f"{_late(rate, latency)} (about {1e3 * delay:.0f} ms from capture to use: {w * delay:.1f} rad "
            "of phase at that rate)")


def _base_error(row: RunRow) -> tuple[float, float]:
    """The largest hand-measured base error of the config: (translation [m], heading [deg])."""
    arms = row.config.arms
    return (max(math.hypot(a.base_error[0], a.base_error[1]) for a in arms),
            max(abs(a.base_error[2]) for a in arms))


def _base_constraint(row: RunRow) -> str | None:
    """A hand-measured base error the controller believes, on a welded pot, with adaptation."""
    if row.mode != "encoder":
        return None
    dx, dh = _base_error(row)
    if dx < 1e-4 and dh < 0.01:
        return None
    size = " ".join(p for p in (f"{1e3 * dx:.0f} mm" if dx >= 1e-4 else "",
                                f"{dh:.2g}°" if dh >= 0.01 else "") if p)
    welded = row.metric("max_abs_internal_force_N") is not None
    adapts = row.config.controller.adaptation.law != "none"
    if welded and adapts:
        return (f"the {size} base error is a constraint on the welded pot that the adaptation reads as "
                "parameter error")
    if welded:
        return f"the {size} base error is a constraint on the welded pot the arms fight over"
    return f"the arms synchronize the positions they believe, which the {size} base error sets apart"


def stop_cause(row: RunRow, rows: Sequence[RunRow]) -> str:
    """Why ``row`` stopped, in words: the mechanism from its config and its partner run.

    With synchronization only (the partner without it finished): the synchronization loop is
    the cause — through a camera that gives the rates, its rate against the camera's delay; with
    a hand-measured base error on a welded pot, that constraint; else the coupling itself. With and
    without synchronization: the feedback, not the coupling.
    """
    other = partner(rows, row)
    if row.status == "error":
        return what_stopped(row)
    if row.run == "sync" and other is not None and other.finished:
        if _camera_gives_rates(row):
            return _camera_loop(row)
        base = _base_constraint(row)
        if base is not None:
            return base
        return ("the coupling terms (K_ε, β) drive it there; without synchronization the same feedback "
                "finishes")
    if other is not None and not other.finished:
        if row.mode == "vision_only":
            rate, latency, _ = camera_delay(row)
            return (f"its joint angles and rates come from the camera alone (two points per arm at "
                    f"{rate:g} Hz, {_late(rate, latency)})")
        if _camera_gives_rates(row):
            rate, latency, _ = camera_delay(row)
            return f"its end-effector rates come from a {rate:g} Hz camera {_late(rate, latency)}"
        return "its feedback fails with or without the coupling"
    if row.run == "nosync" and other is not None and other.finished:
        return "only synchronization holds it"
    return what_stopped(row)


# ------------------------------------------------------------------ the sentences
def _pot(rows: Sequence[RunRow]) -> bool:
    return any(r.metric("max_abs_pot_error_m") is not None for r in rows)


def _best_sentence(rows: Sequence[RunRow], names: Mapping[str, str]) -> str:
    what = "holds the pot best" if _pot(rows) else "synchronizes best"
    ref = next((r for r in rows if r.mode == REFERENCE and r.run == "sync" and r.finished), None)
    ref_text = (f"; the {REFERENCE} reference (the true state) holds "
                f"{_mm(ref.metric('max_abs_sync_error_m'))}" if ref is not None else "")
    best = best_row(rows)
    if best is None:
        real = [r for r in rows if r.mode != REFERENCE]
        if not real:
            return f"No real feedback was compared{ref_text.replace('; the', ': only the')}."
        head = ("No real feedback holds the pot with synchronization" if _pot(rows)
                else "No real feedback finishes with synchronization")
        only = (f"; only the {REFERENCE} reference (the true state) finishes, at "
                f"{_mm(ref.metric('max_abs_sync_error_m'))}" if ref is not None else "")
        return f"{head}: every synchronized run stopped{only}."
    sync = best.metric("max_abs_sync_error_m")
    out = (f"{names[best.column]} {what} with synchronization: its largest synchronization error is "
           f"{_mm(sync)}")
    others = [r for r in rows if r.run == "sync" and r.finished and r.mode != REFERENCE and r is not best]
    runner = best_row(others) if others else None
    r_sync = runner.metric("max_abs_sync_error_m") if runner is not None else None
    if runner is not None and r_sync is not None and sync:
        out += f", {_times(r_sync / sync)} less than {names[runner.column]}'s {_mm(r_sync)}, the next best"
    elif runner is None:
        out += ", the only real feedback whose synchronized run finished"
    force = best.metric("max_abs_internal_force_N")
    if force is not None:
        out += f"; its peak internal force is {_newtons(force)}"
    held = best.metric("grasp_held")
    if held is not None and held < 0.5:
        change = best.metric("max_abs_grasp_distance_change_m")
        out += f", though the grasp moved {_mm(change)}"
    return out + ref_text + "."


def _costs(sync: RunRow, nosync: RunRow) -> list[str]:
    """What synchronization adds to the tracking and pot errors of a column (finished runs)."""
    out: list[str] = []
    names = sorted({n for n in sync.metrics if n.startswith("rms_tracking_error_")})
    for n in names:
        a, b = sync.metric(n), nosync.metric(n)
        if a is None or b is None:
            continue
        arm = n.removeprefix("rms_tracking_error_").rsplit("_", 1)
        deg = arm[-1] == "deg"
        if a - b > max(_COST_SHARE * b, 0.0 if deg else _COST_FLOOR_M):
            amount = f"{a - b:.2f}°" if deg else _mm(a - b)
            tracked = any("tracking" in o for o in out)  # the second arm's: "… on the right arm"
            out.append(f"{amount} on the {arm[0]} arm" if tracked else
                       f"{amount} more RMS tracking error on the {arm[0]} arm")
    a, b = sync.metric("max_abs_pot_error_m"), nosync.metric("max_abs_pot_error_m")
    if a is not None and b is not None and a - b > max(_COST_SHARE * b, _COST_FLOOR_M):
        out.append(f"{_mm(a - b)} more pot error")
    return out


def _sync_sentence(rows: Sequence[RunRow], names: Mapping[str, str]) -> str:
    pairs = finished_pairs(rows)
    if not pairs:
        return "No mode finished both its runs, so what synchronization buys is not measured."
    pairs.sort(key=lambda p: p[0].mode == REFERENCE)  # real feedback first, the reference last
    cuts: list[str] = []
    grows: list[str] = []
    costs: list[str] = []
    free: list[str] = []  # the columns it costs nothing
    for s, n in pairs:
        a, b = n.metric("max_abs_sync_error_m"), s.metric("max_abs_sync_error_m")
        name = names[s.column]
        if a is None or b is None or not (a > 0 and b > 0):
            continue
        where = f"under {name} ({_mm_number(a)} → {_mm(b)})"
        (cuts if a >= b else grows).append(f"{_times(max(a, b) / min(a, b))} {where}")
        cost = _costs(s, n)
        if cost:
            costs.append(f"{name} {_join(cost)}")
        else:
            free.append(name)
    if free:
        costs.insert(0, f"{_join(free)} nothing in tracking or pot error")
    if not costs:
        return "No synchronization error was measured."
    parts = []
    if cuts:
        parts.append(f"cuts the largest synchronization error {_join(cuts)}")
    if grows:
        parts.append(f"makes it larger {_join(grows)}" if cuts else
                     f"makes the largest synchronization error larger {_join(grows)}")
    # one column's costs joined by "and", the columns by "; " (a list of lists read as one)
    return f"Synchronization {'; it '.join(parts)}; it costs {'; '.join(costs)}."


def _join(items: Sequence[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def _stop_sentence(rows: Sequence[RunRow], names: Mapping[str, str]) -> str | None:
    parts = []
    for col in columns_of(rows):
        runs = {r.run: r for r in rows if r.column == col}
        stopped = [r for r in runs.values() if not r.finished]
        if not stopped:
            continue
        name = names[col]
        s, n = runs.get("sync"), runs.get("nosync")
        failed = [r for r in stopped if r.status == "error"]
        if failed:
            parts.append(f"{name} {failed[0].run} failed ({failed[0].message})")
        elif s is not None and n is not None and not s.finished and not n.finished:
            parts.append(f"{name} with and without synchronization ({_s(s.stopped_at)}, {_s(n.stopped_at)}), "
                         f"because {stop_cause(s, rows)}")
        else:
            r = stopped[0]
            when = "with" if r.run == "sync" else "without"
            parts.append(f"{name} at {_s(r.stopped_at)} {when} synchronization, because "
                         f"{stop_cause(r, rows)}")
    if not parts:
        return None
    n_cols = len(parts)
    count = _NUMBERS[n_cols] if n_cols < len(_NUMBERS) else str(n_cols)
    every = n_cols == len(columns_of(rows)) and n_cols > 1
    plural = n_cols > 1
    head = "Every mode stops" if every else f"{count} mode{'s' if plural else ''} stop{'' if plural else 's'}"
    return f"{head}: {'; '.join(parts)}."


def _skipped_sentence(skipped: Mapping[str, str]) -> str | None:
    if not skipped:
        return None
    groups: dict[str, list[str]] = {}
    for col, why in skipped.items():
        groups.setdefault(why, []).append(col)
    parts = [f"{_join(cols)} {'was' if len(cols) == 1 else 'were'} skipped: {why.rstrip('.')}"
             for why, cols in groups.items()]
    return "; ".join(parts) + "."  # a mode's name, as written, starts the sentence


def headline(rows: Sequence[RunRow], skipped: Mapping[str, str] | None = None) -> list[str]:
    """The headline's sentences (see the module), from ``rows`` and the skipped columns."""
    names = display_names(rows)
    out = [_best_sentence(rows, names), _sync_sentence(rows, names)]
    for s in (_stop_sentence(rows, names), _skipped_sentence(skipped or {})):
        if s is not None:
            out.append(s)
    return out
