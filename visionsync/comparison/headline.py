"""The comparison's result in words: sentences computed from its rows, the criterion first.

1. the criterion the runs are ranked by (:mod:`~visionsync.comparison.rank`), stated
   before any result;
2. the winner on it, or the contenders that the seeds cannot tell apart, and the ``ideal``
   reference (the true state, not a bound) — where a mode beats it, why, from the recorded
   integral β∫ε and internal force;
3. what synchronization buys (nosync / sync of the criterion) for every column whose two runs
   finished, and every cost beyond the seeds' spread (:func:`~visionsync.comparison.
   rank.costs`);
4. every column that stopped, with the part the comparison's own runs show to be the cause
   (:func:`~visionsync.comparison.causes.stop_cause`) and what stopped it (its
   :class:`~visionsync.experiment.stops.Stop`);
5. the columns skipped, with their reasons; what the seeds show (coinciding seeds say that
   nothing in the run is random).

Nothing here names a mode: every sentence follows from the rows given, so rows where another
mode wins, where the seeds tie, or where every mode stops, give other sentences.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from visionsync.comparison.causes import Cause, stop_cause
from visionsync.comparison.rank import Gain, Ranking, costs, gains, rank
from visionsync.comparison.rows import CRITERION, REFERENCE, RunRow, columns_of, encoder_of

__all__ = ["headline", "cause_text", "what_stopped", "display_names", "loop_rate", "camera_delay",
           "criterion_text", "seeds_text", "mm"]

#: A mode beats the reference by more than this share of its value (and the seeds' spread).
_BEAT_SHARE = 0.05
_NUMBERS = ("no", "One", "Two", "Three", "Four", "Five", "Six", "Seven", "Eight", "Nine", "Ten")


# ------------------------------------------------------------------ numbers in words
def _mm_number(v_m: float) -> str:
    v = 1e3 * abs(v_m)
    sign = "−" if v_m < 0 else ""
    if v >= 100:
        return f"{sign}{v:.0f}"
    if v >= 10:
        return f"{sign}{v:.1f}"
    if v >= 1:
        return f"{sign}{v:.2f}"
    if v >= 1e-3:  # two significant digits
        v2 = float(f"{v:.2g}")
        return f"{sign}{v2:.{1 - math.floor(math.log10(v2))}f}"
    return "0" if v == 0 else f"{sign}{v:.1e}"


def mm(v_m: float | None) -> str:
    """A length [m] in millimetres, two significant digits below 1 mm."""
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


def _amount(v: float, unit: str, scale: float) -> str:
    if unit == "mm":
        return mm(v)
    x = v * scale
    return f"{x:.0f} {unit}" if abs(x) >= 10 else f"{x:.2g} {unit}"


def _diag_max(value: object) -> float:
    a = np.asarray(value, dtype=float)
    return float(np.max(np.diag(a) if a.ndim == 2 else a))


def _join(items: Sequence[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def _on_seeds(held: int, of: int) -> str:
    """``, on every seed`` / ``, on 3 of 5 seeds`` (nothing for one seed)."""
    if of <= 1:
        return ""
    return ", on every seed" if held == of else f", on {held} of {of} seeds"


def _seeds_note(held: tuple[int, int]) -> str:
    """`` (on 3 of 5 seeds)`` (nothing for one seed)."""
    return f" ({_on_seeds(*held).removeprefix(', ')})" if held[1] > 1 else ""


def _range(row: RunRow, name: str) -> str:
    v = row.values(name)
    if len(v) < 2 or min(v) == max(v):
        return ""
    return f" ({_mm_number(min(v))}–{_mm_number(max(v))} over {len(v)} seeds)"


def display_names(rows: Sequence[RunRow]) -> dict[str, str]:
    """Each column's name in prose: the mode, with its estimator where the camera modes ran
    under more than one (``vision (dynamics)``)."""
    estimators = {r.estimator for r in rows if r.estimator is not None}
    return {c: (c.replace(":", " (") + ")" if ":" in c and len(estimators) > 1 else c.partition(":")[0])
            for c in columns_of(rows)}


# ------------------------------------------------------------------ what stopped a run
def what_stopped(row: RunRow) -> str:
    """What stopped ``row``, in words, from its stop's record."""
    stop = row.stop
    if row.status == "error" or stop is None:
        return f"an error: {row.message}" if row.status == "error" else row.status
    arm = f" on the {stop.arm} arm" if stop.arm else ""
    if stop.kind == "runaway_torque" and stop.value is not None:
        return f"a runaway torque of {_big(stop.value)} N m{arm}"
    if stop.kind == "nonfinite_torque":
        return f"a non-finite torque{arm}"
    if stop.kind == "singular_jacobian":
        at = f", |sin q₂| = {stop.value:.2g}" if stop.value is not None else ""
        return f"a singular Jacobian{arm.replace(' on ', ' of ')}{at}"
    if stop.kind == "point_lost":
        return f"a camera point lost{arm} ({stop.quantity} past {stop.limit:g} s, fallback 'stop')"
    if stop.kind == "nonfinite_state":
        return f"a non-finite state{arm.replace(' on ', ' of ') or ' of an unactuated body'}"
    return f"a non-finite value ({stop.quantity})"


def loop_rate(row: RunRow) -> float:
    """The rate the synchronization error decays at, 2β + Λ [rad/s] (the largest of each gain)."""
    c = row.config.controller
    return 2.0 * _diag_max(c.coupling.beta) + _diag_max(c.lam)


def camera_delay(row: RunRow) -> tuple[float, float, float]:
    """(rate [Hz], latency [s], delay [s]) of the fastest loop camera: the delay from capture to
    use is the latency plus half a frame period on average (the frame is held until the next)."""
    cam = max(row.config.cameras, key=lambda c: c.rate)
    return cam.rate, cam.latency, cam.latency + 0.5 / cam.rate


def _late(rate: float, latency: float) -> str:
    frames = latency * rate
    if abs(frames - round(frames)) < 1e-6 and round(frames) >= 1:
        n = int(round(frames))
        return "one frame late" if n == 1 else f"{n} frames late"
    return f"{1e3 * latency:.0f} ms late"


def _sensors_text(row: RunRow) -> str:
    """The sensors of a row in a few words (``a 60 Hz camera one frame late, alone``)."""
    if row.camera:
        rate, latency, _ = camera_delay(row)
        alone = ", alone" if "joint" not in row.config.measures else ""
        return f"a {rate:g} Hz camera {_late(rate, latency)}{alone}"
    if row.is_reference:
        return "the true state"
    n = encoder_of(row.config).counts_per_rev
    bits = math.log2(n)
    return f"{bits:.0f}-bit encoders" if bits == int(bits) else f"{n}-count encoders"


def _base_size(row: RunRow) -> str:
    arms = row.config.arms
    dx = max(math.hypot(a.base_error[0], a.base_error[1]) for a in arms)
    dh = max(abs(a.base_error[2]) for a in arms)
    parts = [f"{1e3 * dx:.0f} mm" if dx >= 1e-4 else "", f"{dh:.2g}°" if dh >= 0.01 else ""]
    return " ".join(p for p in parts if p) or "base"


def cause_text(cause: Cause, row: RunRow, names: Mapping[str, str]) -> str:
    """A stop's cause in words: the part, and the runs of the comparison that show it."""
    crit = f"{mm(cause.evidence[0].metric(CRITERION))} steady RMS" if cause.evidence else ""
    if cause.part == "error":
        return f"an error ({row.message})"
    if cause.part == "controller":
        return ("the controller, not the feedback: the true state (ideal) stops in the same run"
                if not row.is_reference else "the controller itself: the true state stops")
    if cause.part == "base_error":
        return (f"the {_base_size(row)} base error: with it removed the same run finishes ({crit}); on the "
                "welded pot it is a constraint the arms fight over")
    if cause.part == "estimator":
        others = _join([str(r.estimator) for r in cause.evidence])
        return f"its estimator: the same sensors under {others} finish ({crit})"
    if cause.part == "synchronization":
        return "the feedback without synchronization: with it the same feedback finishes"
    tail = ""
    if row.camera and cause.sync_only:
        w = loop_rate(row)
        _, _, delay = camera_delay(row)
        tail = (f"; with synchronization only: the loop 2β + Λ ≈ {w:.0f} rad/s against about "
                f"{1e3 * delay:.0f} ms from capture to use")
    ran = [str(r.estimator) for r in cause.evidence if r.estimator]
    which = (f"no estimator the comparison ran ({_join([str(row.estimator), *ran])}) finishes with them"
             if row.camera else "it stops with them even with the base error removed" if cause.evidence
             else "nothing else in the run is off")
    return f"its sensors ({_sensors_text(row)}): {which}{tail}"


# ------------------------------------------------------------------ the sentences
def criterion_text(transient_s: float | None, seeds: int) -> str:
    """The declared criterion, as the page states it first."""
    after = f" after the start-up transient (t ≥ {transient_s:g} s)" if transient_s is not None else ""
    over = f", mean over {seeds} seeds" if seeds > 1 else ", on one seed"
    return (f"Ranked by the RMS synchronization error{after} of the synchronized runs of real feedback that "
            f"finish with the grasp held{over}; a margin within the spread across the seeds, or under 1 %, "
            f"is a tie. {REFERENCE}, the true state, is the reference, not a contender and not a bound.")


def _best_sentence(r: Ranking, rows: Sequence[RunRow], names: Mapping[str, str]) -> str:
    what = "holds the pot best" if _pot(rows) else "synchronizes best"
    if not r.order:
        return ("No synchronized run of real feedback finishes with the grasp held: nothing is ranked"
                + (f" (the {REFERENCE} reference finishes at {mm(r.reference.metric(CRITERION))})"
                   if r.reference is not None else "") + ".")
    if r.winner is None:
        tied = r.tied
        values = ", ".join(f"{names[t.column]} {mm(t.metric(CRITERION))}" for t in tied)
        why = ("the spread across the seeds" if r.spread >= r.threshold
               else "1 % of the least, what one seed can tell")
        return (f"{_join([names[t.column] for t in tied])} are indistinguishable on this task: their steady "
                f"RMS sync errors ({values}) differ by {mm(r.margin)}, within {why} ({mm(r.threshold)}).")
    w = r.winner
    out = (f"{names[w.column]} {what} with synchronization: its steady RMS sync error is "
           f"{mm(w.metric(CRITERION))}{_range(w, CRITERION)}")
    if len(r.order) > 1:
        s = r.order[1]
        ratio = (s.metric(CRITERION) or 0.0) / (w.metric(CRITERION) or math.inf)
        out += (f", {_times(ratio)} less than {names[s.column]}'s {mm(s.metric(CRITERION))}, the next best"
                f"{_on_seeds(*r.holds_on)}")
    else:
        out += ", the only real feedback whose synchronized run finishes with the grasp held"
    peak, force = w.metric("max_abs_sync_error_transient_m"), w.metric("max_abs_internal_force_N")
    extra = [f"its transient peak is {mm(peak)}" if peak is not None else "",
             f"its peak internal force {_newtons(force)}" if force is not None else ""]
    extra = [e for e in extra if e]
    return out + ("; " + " and ".join(extra) if extra else "") + "."


def _pot(rows: Sequence[RunRow]) -> bool:
    return any(r.metric("max_abs_pot_error_m") is not None for r in rows)


def _integral(row: RunRow) -> float | None:
    """The largest final β∫ε of the row's arms [m] (``final_beta_eps_int_m``)."""
    return row.metric("final_beta_eps_int_m")


def _direction(row: RunRow) -> tuple[float, float] | None:
    """The first arm's β∫ε at the end (x, y) [m], its base frame (the other arm's is its negative)."""
    arm = row.config.arms[0].name
    x, y = row.metric(f"final_beta_eps_int_{arm}_x_m"), row.metric(f"final_beta_eps_int_{arm}_y_m")
    return None if x is None or y is None else (x, y)


def _reference_sentence(r: Ranking, names: Mapping[str, str]) -> str | None:
    ref = r.reference
    if ref is None:
        return None
    out = (f"The {REFERENCE} reference (the true state) holds {mm(ref.metric(CRITERION))} steady "
           f"({mm(ref.metric('max_abs_sync_error_transient_m'))} transient peak)")
    better = []
    for row in r.order:
        for name, what in ((CRITERION, "steady RMS sync error"),
                           ("rms_pot_error_steady_m", "steady RMS pot error")):
            a, b = row.metric(name), ref.metric(name)
            margin = max(row.spread(name), ref.spread(name))
            if a is not None and b is not None and a < (1.0 - _BEAT_SHARE) * b - margin:
                better.append(_beats(row, ref, what, a, b, names))
                break
    if not better:
        return out + "; no mode beats it."
    return out + "; where a mode beats it: " + "; ".join(better) + "."


def _beats(row: RunRow, ref: RunRow, what: str, a: float, b: float, names: Mapping[str, str]) -> str:
    """Why ``row`` beats the reference on ``what``, from the recorded integral and force."""
    head = f"{names[row.column]}'s {what} is {mm(a)} against {mm(b)}"
    mine, theirs = _integral(row), _integral(ref)
    if mine is None or theirs is None:
        return head
    f_a, f_b = row.metric("max_abs_internal_force_steady_N"), ref.metric("max_abs_internal_force_steady_N")
    force = f" and {_newtons(f_a)} of internal force against {_newtons(f_b)}" if f_a and f_b else ""
    wound = ("on the welded pot ε cannot reach zero, so the integral of an offset in the measured ε shifts "
             "both arms' references — wind-up, not better feedback")
    if mine > 2.0 * theirs and mine > 1e-4:
        return f"{head}, with its integral β∫ε at {mm(mine)} at the end against {mm(theirs)}{force}: {wound}"
    da, db = _direction(row), _direction(ref)
    if da is not None and db is not None and min(mine, theirs) > 1e-3 and da[0] * db[0] + da[1] * db[1] < 0:
        arm = row.config.arms[0].name
        va, vb = (f"({_mm_number(v[0])}, {_mm_number(v[1])}) mm" for v in (da, db))
        return (f"{head}: both integrals wound up (β∫ε at the end {mm(mine)} against {mm(theirs)}), in "
                f"opposite directions (the {arm} arm's {va} against {vb}){force}: {wound}, its direction "
                "set by µm-level offsets")
    return (f"{head}; its integral β∫ε is within twice the reference's ({mm(mine)} against {mm(theirs)}), "
            "so wind-up does not explain it")


def _sync_sentence(rows: Sequence[RunRow], names: Mapping[str, str]) -> str:
    g = gains(rows)
    if not g:
        return "No mode finished both its runs, so what synchronization buys is not measured."
    def change(x: Gain, ratio: float) -> str:
        before = _mm_number(x.nosync.metric(CRITERION) or 0.0)
        return (f"{_times(ratio)} under {names[x.sync.column]} ({before} → {mm(x.sync.metric(CRITERION))}"
                f"{_on_seeds(*x.holds_on)})")

    cuts = [change(x, x.ratio) for x in g if x.ratio >= 1]
    grows = [change(x, 1 / x.ratio) for x in g if x.ratio < 1]
    parts = []
    if cuts:
        parts.append(f"cuts the steady RMS sync error {_join(cuts)}")
    if grows:
        parts.append(f"makes it larger {_join(grows)}")
    return f"Synchronization {'; it '.join(parts)}."


def _cost_sentence(rows: Sequence[RunRow], names: Mapping[str, str]) -> str | None:
    g = gains(rows)
    if not g:
        return None
    named, free = [], []
    for x in g:
        cs = costs(x.sync, x.nosync)
        name = names[x.sync.column]
        if not cs:
            free.append(name)
            continue
        every = all(c.holds_on[1] > 1 and c.holds_on[0] == c.holds_on[1] for c in cs)
        items = [f"{_amount(c.delta, c.unit, c.scale)} more {c.label}"
                 + ("" if every else _seeds_note(c.holds_on)) for c in cs]
        named.append(f"{name} {_join(items)}" + (" (each on every seed)" if every else ""))
    spread = "beyond the seeds' spread and 5 %" if any(x.sync.seeds > 1 for x in g) else "by 5 % or more"
    if free:
        named.append(f"{_join(free)} nothing")
    return f"What it costs (every key metric it worsens {spread}): {'; '.join(named)}."


def _stop_sentence(rows: Sequence[RunRow], names: Mapping[str, str], extra: Sequence[RunRow]) -> str | None:
    parts = []
    for col in columns_of(rows):
        runs = {r.run: r for r in rows if r.column == col and not r.variant}
        stopped = [r for r in runs.values() if not r.finished]
        if not stopped:
            continue
        s, n = runs.get("sync"), runs.get("nosync")
        if s is not None and n is not None and not s.finished and not n.finished:
            head = (f"{names[col]} with and without synchronization ({_s(s.stopped_at)}, {_s(n.stopped_at)}; "
                    f"{what_stopped(s)})")
            r = s
        else:
            r = stopped[0]
            head = (f"{names[col]} at {_s(r.stopped_at)} {'with' if r.run == 'sync' else 'without'} "
                    f"synchronization ({what_stopped(r)})")
        seeds = f", on {r.seeds - r.finished_seeds} of {r.seeds} seeds" if r.seeds > 1 else ""
        parts.append(f"{head}{seeds}: {cause_text(stop_cause(r, rows, extra), r, names)}")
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


def seeds_text(rows: Sequence[RunRow], names: Mapping[str, str]) -> str:
    """What the seeds show: one seed; every seed the same (nothing random: one seed is the whole
    story); or which columns differ and which coincide."""
    n = max((r.seeds for r in rows), default=1)
    if n < 2:
        return "One seed: the spread across seeds is not measured (compare --seeds N runs N)."
    same = {r.column for r in rows if r.samples and all(s == r.samples[0] for s in r.samples)}
    cols = columns_of(rows)
    differ = [c for c in cols if c not in same]
    noise = sorted({c.pixel_noise for r in rows for c in r.config.cameras})
    if not noise:
        noise_text = "no camera is in the loop"
    elif any(noise):
        noise_text = f"the camera has pixel noise σ = {', '.join(f'{v:g}' for v in noise)} grey levels"
    else:
        noise_text = "the camera has no pixel noise"
    if not differ:
        return (f"The {n} seeds coincide on every run: nothing in these runs draws from the seed "
                f"({noise_text}), "
                "so one seed is the whole story; compare --pixel-noise SIGMA adds noise to the cameras.")
    if not same:
        return f"The {n} seeds differ on every run ({noise_text})."
    coincide, differs = _join([names[c] for c in cols if c in same]), _join([names[c] for c in differ])
    return (f"The {n} seeds differ where the run draws noise ({differs}; {noise_text}) and "
            f"coincide where nothing is random ({coincide}).")


def headline(rows: Sequence[RunRow], skipped: Mapping[str, str] | None = None, extra: Sequence[RunRow] = (),
             transient_s: float | None = None) -> list[str]:
    """The headline's sentences (see the module), from ``rows``, the counterfactual runs
    ``extra`` and the skipped columns; ``transient_s`` the declared start of the steady part."""
    main = [r for r in rows if not r.variant]
    names = display_names(main)
    r = rank(main)
    seeds = max((x.seeds for x in main), default=1)
    out = [criterion_text(transient_s, seeds), _best_sentence(r, main, names)]
    for s in (_reference_sentence(r, names), _sync_sentence(main, names), _cost_sentence(main, names),
              _stop_sentence(main, names, extra), _skipped_sentence(skipped or {})):
        if s is not None:
            out.append(s)
    if seeds > 1:
        out.append(seeds_text(main, names))
    return out
