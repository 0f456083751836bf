"""The comparison as people read it: the headline, the mode lines and the tables (terminal, Markdown).

Two tables, a row per metric and a column per run (each column's two runs, with
synchronization and without, side by side):

* the **key metrics** (:data:`KEY`): largest and RMS synchronization error, largest pot error,
  peak internal force, grasp held, chatter, camera points lost — what answers the question;
* **all metrics** (:func:`all_metrics`): every metric of ``compare.json``, per arm where it is
  the arm's.

Every row has a unit and a fixed number of decimals (values of 10⁵ and more, which only a run that
ran away reaches, as a power of ten). A run that did not finish shows its largest values up to the
stop (a bound: the run would only have grown them) and, for a metric that needs the whole run
(an RMS, the chatter of the steady window t ≥ 1 s), "stopped at 0.17 s". "—" is a metric that
does not apply (points lost without a camera). Each row's best value among the finished runs of
real feedback is marked (``ideal`` is the reference and is never marked). The page itself is
:mod:`visionsync.comparison.report_html`.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from visionsync.comparison.headline import display_names, headline
from visionsync.comparison.modes import mode_lines
from visionsync.comparison.rank import rank
from visionsync.comparison.rows import CRITERION, RunRow, columns_of
from visionsync.config import ExperimentConfig
from visionsync.experiment.metrics import CHATTER_CUTOFF_HZ, GRASP_TOLERANCE_M, TRANSIENT_S, WINDOW_NAMES

__all__ = ["Metric", "Cell", "KEY", "key_metrics", "KEY_NOTES", "all_metrics", "cell", "best_marks",
           "lost_text",
           "text_report", "text_table", "markdown_report", "stopped_lines", "notes", "WIDTH"]

#: Terminal width the headline and the key table fit [columns].
WIDTH = 100
_LABEL_W, _CELL_W = 26, 8


@dataclass(frozen=True)
class Metric:
    """One row of a table.

    Attributes:
        label: what a person reads (``short`` in the terminal's key table, else ``label``).
        name: the metric's name in ``compare.json`` (``points_lost``: the run's lost points).
        unit: the display unit ("" for a count or yes/no).
        scale: display value = SI value × ``scale``.
        decimals: fixed decimals of the row.
        lower_is_better: False: higher is better; None: no best is marked.
        whole_run: the metric needs the whole run (an RMS, the steady window): a run that stopped
            shows "stopped at …" instead of its value.
        flag: a yes/no metric (1 / 0).
        camera: applies only to runs with a camera in the loop ("—" for the others).
        short: the label in the terminal's key table and the page's (at most 25 columns with the unit).
    """

    label: str
    name: str
    unit: str = ""
    scale: float = 1.0
    decimals: int = 2
    lower_is_better: bool | None = True
    whole_run: bool = False
    flag: bool = False
    camera: bool = False
    short: str = ""

    def heading(self, short: bool = False) -> str:
        text = (self.short or self.label) if short else self.label
        return f"{text} [{self.unit}]" if self.unit else text


#: The metrics that answer the question, in order: the start-up transient and the steady part
#: (t ≥ the boundary the comparison declares) apart, the ranked one marked.
KEY = (
    Metric("max sync error |ε₁₂|, transient peak", "max_abs_sync_error_transient_m", "mm", 1e3,
           short="sync, transient peak"),
    Metric("max sync error |ε₁₂|, steady", "max_abs_sync_error_steady_m", "mm", 1e3, 3,
           short="sync max, steady"),
    Metric("RMS sync error ‖ε₁₂‖, steady (ranked)", CRITERION, "mm", 1e3, 3, whole_run=True,
           short="sync RMS, steady"),
    Metric("max pot error, steady", "max_abs_pot_error_steady_m", "mm", 1e3, short="pot max, steady"),
    Metric("peak internal force", "max_abs_internal_force_N", "N", decimals=1, short="internal force"),
    Metric("β∫ε at the end, worse arm", "final_beta_eps_int_m", "mm", 1e3, lower_is_better=None,
           short="β∫ε at the end"),
    Metric(f"grasp held (±{GRASP_TOLERANCE_M * 1e3:g} mm)", "grasp_held", flag=True, lower_is_better=None,
           short="grasp held"),
    Metric(f"chatter: TV of τ (t ≥ {TRANSIENT_S:g} s)", "chatter_tv_Nm_per_s", "N m/s", decimals=0,
           whole_run=True, short="chatter TV"),
    Metric("camera points lost", "points_lost", camera=True, lower_is_better=None, short="points lost"),
)
#: What each key metric is, for the page's key and the notes.
KEY_NOTES = (
    "transient and steady: the samples before and after the boundary the comparison declares (by default "
    "5 / λ_min(Λ), five time constants of the tracking loop); the ranked metric is the steady RMS sync error",
    "max sync error: the largest |ε₁₂| of either axis (eq. 4.1, task frame); RMS sync error: of ‖ε₁₂‖",
    "max pot error: the largest error of either axis of the pot's centre against its path (eq. 5.1), "
    "steady part",
    "peak internal force: the largest tension or compression between the grasps of the welded pot",
    "β∫ε: the synchronization term's integral (eq. 4.2), what it adds to the arm's reference, at the end "
    "of the run, the larger of the two arms",
    f"grasp held: the distance between the grasps stayed within ±{GRASP_TOLERANCE_M * 1e3:g} mm of its start "
    "and the run finished",
    f"chatter: the total variation of τ per second of the worse arm over t ≥ {TRANSIENT_S:g} s",
    "camera points lost: points that coasted past estimator.max_coast, with the fallback they fell to",
)


def key_metrics(rows: Sequence[RunRow]) -> list[Metric]:
    """:data:`KEY` less the metrics no run has (the internal force of an uncoupled scene; the
    camera points lost are always there)."""
    present = {k for r in rows for k in r.metrics}
    return [m for m in KEY if m.name == "points_lost" or m.name in present or not present]


def all_metrics(cfg: ExperimentConfig, rows: Sequence[RunRow]) -> list[Metric]:
    """Every metric of the runs, in order; one no run has (the internal force of an uncoupled
    scene, the velocity error of runs without joint measurements) is left out."""
    arms = [a.name for a in cfg.arms]
    joint = cfg.controller.space == "joint"
    u, s, tu = ("deg", 1.0, "deg") if joint else ("m", 1e3, "mm")
    out: list[Metric] = []
    for P in arms:
        out.append(Metric(f"RMS tracking error, {P}", f"rms_tracking_error_{P}_{u}", tu, s, whole_run=True))
        out.append(Metric(f"max tracking error, {P}", f"max_abs_tracking_error_{P}_{u}", tu, s))
        for w in WINDOW_NAMES:
            out.append(Metric(f"RMS tracking error, {P}, {w}", f"rms_tracking_error_{P}_{w}_{u}", tu, s,
                              whole_run=w == "steady"))
            out.append(Metric(f"max tracking error, {P}, {w}", f"max_abs_tracking_error_{P}_{w}_{u}", tu, s))
    for w in WINDOW_NAMES:
        out += [Metric(f"max |ε|, {w}", f"max_abs_sync_error_{w}_m", "mm", 1e3),
                Metric(f"RMS ‖ε‖, {w}", f"rms_sync_error_{w}_m", "mm", 1e3, whole_run=w == "steady"),
                Metric(f"max pot error, {w}", f"max_abs_pot_error_{w}_m", "mm", 1e3),
                Metric(f"RMS pot error, {w}", f"rms_pot_error_{w}_m", "mm", 1e3, whole_run=w == "steady"),
                Metric(f"peak internal force, {w}", f"max_abs_internal_force_{w}_N", "N", decimals=1)]
    for P in arms:
        for w in WINDOW_NAMES:
            out.append(Metric(f"peak joint torque, {P}, {w}", f"peak_torque_{P}_{w}_Nm", "N m", decimals=1))
            out.append(Metric(f"RMS joint torque, {P}, {w}", f"rms_torque_{P}_{w}_Nm", "N m", decimals=1,
                              whole_run=w == "steady"))
        iu, iscale = ("rad", 1.0) if joint else ("mm", 1e3)
        isi = "rad" if joint else "m"
        out.append(Metric(f"max β∫ε, {P}", f"max_beta_eps_int_{P}_{isi}", iu, iscale, lower_is_better=None))
        out.append(Metric(f"β∫ε at the end, {P}", f"final_beta_eps_int_{P}_{isi}", iu, iscale,
                          lower_is_better=None))
        for axis in "xy":
            out.append(Metric(f"β∫ε at the end, {P}, {axis}", f"final_beta_eps_int_{P}_{axis}_{isi}", iu,
                              iscale, lower_is_better=None))
    out += [
        Metric("max |ε| (largest axis)", "max_abs_sync_error_m", "mm", 1e3),
        Metric("RMS ‖ε‖", "rms_sync_error_m", "mm", 1e3, whole_run=True),
        Metric("max pot error (largest axis)", "max_abs_pot_error_m", "mm", 1e3),
        Metric("RMS pot error", "rms_pot_error_m", "mm", 1e3, whole_run=True),
        Metric("peak internal force", "max_abs_internal_force_N", "N", decimals=1),
        Metric(f"grasp held (±{GRASP_TOLERANCE_M * 1e3:g} mm, no stop)", "grasp_held", flag=True,
               lower_is_better=None),
        Metric("max grasp-distance change", "max_abs_grasp_distance_change_m", "mm", 1e3, decimals=3),
    ]
    for P in arms:
        out.append(Metric(f"chatter: TV of τ, {P}", f"chatter_tv_{P}_Nm_per_s", "N m/s", decimals=0,
                          whole_run=True))
    for P in arms:
        out.append(Metric(f"chatter: τ power > {CHATTER_CUTOFF_HZ:g} Hz, {P}", f"chatter_hf_share_{P}_pct",
                          "%", decimals=1, whole_run=True))
    for P in arms:
        out.append(Metric(f"chatter: zero crossings of s, {P}", f"s_zero_crossings_{P}_per_s", "1/s",
                          whole_run=True))
    for P in arms:
        out.append(Metric(f"velocity-estimate error (RMS), {P}", f"rms_velocity_estimate_error_{P}_m_per_s",
                          "mm/s", 1e3, decimals=1, whole_run=True))
    out.append(Metric("frames lost", "frames_lost", decimals=0, camera=True, lower_is_better=None))
    out.append(KEY[-1])
    present = {k for r in rows for k in r.metrics} | {"points_lost"}
    return [m for m in out if m.name in present]


# ------------------------------------------------------------------ cells
@dataclass(frozen=True)
class Cell:
    """A table cell: its text (the mean over the seeds), whether the run behind it stopped
    (greyed), holds the row's best, and the range over the seeds (``spread``: "min–max", "" for
    one seed)."""

    text: str
    stopped: bool = False
    best: bool = False
    numeric: bool = True
    spread: str = ""


_SUPERSCRIPT = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")


def number(v: float, decimals: int) -> str:
    """``v`` with ``decimals`` fixed decimals (thousands grouped); 10⁵ and above as m·10ᵏ."""
    if not math.isfinite(v):
        return "∞" if v > 0 else "−∞" if v < 0 else "n/a"
    if abs(v) >= 1e5:
        e = int(math.floor(math.log10(abs(v))))
        m = v / 10**e
        if round(m, 1) >= 10:
            m, e = m / 10, e + 1
        return f"{m:.1f}·10{str(e).translate(_SUPERSCRIPT)}"
    return f"{v:,.{decimals}f}"


def lost_text(row: RunRow) -> str:
    """``2 (hold)``: the camera points a run lost and the fallback they fell to; ``0``."""
    if not row.lost_points:
        return "0"
    fallbacks = sorted({str(p.get("fallback", "?")) for p in row.lost_points})
    return f"{len(row.lost_points)} ({', '.join(fallbacks)})"


def cell(metric: Metric, row: RunRow) -> Cell:
    """The cell of ``metric`` for ``row``."""
    stopped = not row.finished
    if metric.camera and not row.camera:
        return Cell("—", stopped)
    if metric.name == "points_lost":
        return Cell(lost_text(row), stopped)
    if stopped and metric.whole_run:
        at = row.stopped_at
        return Cell(f"stopped at {at:.2f} s" if at is not None else "stopped", True, numeric=False)
    v = row.metrics.get(metric.name)
    if v is None:
        return Cell("—" if not row.metrics else "n/a", stopped)
    if metric.flag:
        held = [x >= 0.5 for x in row.values(metric.name)]
        if row.seeds > 1 and len(set(held)) > 1:
            return Cell(f"{sum(held)} of {len(held)}", stopped)
        return Cell("yes" if v >= 0.5 else "no", stopped)
    vals = row.values(metric.name)
    lo, hi = (number(f(vals) * metric.scale, metric.decimals) for f in (min, max)) if vals else ("", "")
    spread = f"{lo}–{hi}" if len(vals) > 1 and lo != hi else ""  # the seeds coincide: no range
    return Cell(number(float(v) * metric.scale, metric.decimals), stopped, spread=spread)


def best_marks(metric: Metric, rows: Sequence[RunRow]) -> set[tuple[str, str]]:
    """Keys of the runs holding ``metric``'s best value: among the finished runs of real
    feedback, marked only where some other finished run is worse. The ranked metric marks the
    ranking's winner, or every run tied with the first (:func:`~visionsync.comparison.
    rank.rank`)."""
    if metric.lower_is_better is None:
        return set()
    if metric.name == CRITERION:
        ranking = rank(rows)
        return {ranking.winner.key} if ranking.winner is not None else {t.key for t in ranking.tied}
    values = {}
    for r in rows:
        v = r.metric(metric.name)
        if r.finished and not r.is_reference and v is not None:
            values[r.key] = round(v * metric.scale, metric.decimals)
    if len(set(values.values())) < 2:
        return set()
    best = min(values.values()) if metric.lower_is_better else max(values.values())
    return {k for k, v in values.items() if v == best}


def table_cells(metrics: Sequence[Metric], rows: Sequence[RunRow]) -> list[tuple[Metric, list[Cell]]]:
    """Every row's cells in the order of ``rows``, best values marked."""
    out = []
    for m in metrics:
        marks = best_marks(m, rows)
        out.append((m, [Cell(c.text, c.stopped, r.key in marks, c.numeric, c.spread) for r, c in
                        ((r, cell(m, r)) for r in rows)]))
    return out


def ordered(rows: Sequence[RunRow]) -> list[RunRow]:
    """Rows by column, sync before nosync."""
    cols = columns_of(rows)
    return sorted(rows, key=lambda r: (cols.index(r.column), r.run != "sync"))


def stopped_lines(rows: Sequence[RunRow]) -> list[str]:
    """``encoder sync: diverged: stopped at t = 1.0110 s: …``: each run that did not finish with
    its recorded cause, as the run wrote it."""
    names = display_names(rows)
    return [f"{names[r.column]} {r.run}: {r.status}: {r.message}" for r in ordered(rows) if not r.finished]


def lost_lines(rows: Sequence[RunRow]) -> list[str]:
    """Each lost camera point: run, point, when lost, when regained, fallback."""
    names = display_names(rows)
    out = []
    for r in ordered(rows):
        for p in r.lost_points:
            back = (f"tracked again at {p['t_regained']:.3f} s" if p.get("t_regained") is not None
                    else "not regained")
            t_lost = p.get("t_lost", math.nan)
            out.append(f"{names[r.column]} {r.run}: {p.get('point')} lost at {t_lost:.3f} s, "
                       f"{back}; fallback {p.get('fallback')}")
    return out


def notes() -> list[str]:
    """How the metrics are taken."""
    return [
        "Largest errors are the largest absolute value of either axis over the run; a run that stopped "
        "shows its largest value up to the stop.",
        f"Chatter and velocity-estimate metrics over t >= {TRANSIENT_S:g} s (after the start-up "
        f"transient); τ's power share above {CHATTER_CUTOFF_HZ:g} Hz by Welch's estimate of the "
        "detrended torque; all from the recorded samples.",
        "Velocity-estimate error: the estimator's ẋ where it gives one, else J(q_meas) q̇_meas, "
        "against J(q) q̇ of the true state (lag included).",
        "compare.json also holds the worst arm's value of each per-arm chatter and velocity metric "
        "under its name without the arm: chatter_tv_Nm_per_s, chatter_hf_share_pct, "
        "s_zero_crossings_per_s, rms_velocity_estimate_error_m_per_s; and of β∫ε at the end, "
        "final_beta_eps_int_m.",
        "Windowed metrics (…_transient_…, …_steady_…) cover the samples before and after the start of the "
        "steady part; with several seeds every value is the mean over them, compare.json's per_seed "
        "holding each seed's.",
    ]


# ------------------------------------------------------------------ terminal
def _blocks(rows: Sequence[RunRow], label_w: int, width: int, cell_w: int) -> list[list[RunRow]]:
    """``rows`` cut into blocks of whole columns that fit ``width`` beside the label column."""
    per = max(2, (width - label_w) // cell_w)
    blocks: list[list[RunRow]] = [[]]
    for col in columns_of(rows):
        group = [r for r in rows if r.column == col]
        if len(blocks[-1]) + len(group) > per and blocks[-1]:
            blocks.append([])
        blocks[-1].extend(group)
    return blocks


def _narrow(metric: Metric, row: RunRow, text: str, w: int) -> str:
    """A terminal cell's text in ``w`` columns: without its parenthesis, then with fewer decimals
    (only a run that ran away reaches values that need it)."""
    text = text.partition(" (")[0]
    v = row.metric(metric.name)
    if len(text) <= w or v is None or metric.flag:
        return text
    for d in range(metric.decimals - 1, -1, -1):
        t = number(v * metric.scale, d).replace(",", "")
        if len(t) <= w:
            return t
    return text


def _fit(text: str, w: int) -> str:
    return text if len(text) <= w else text[: w - 1] + "…"


def text_table(metrics: Sequence[Metric], rows: Sequence[RunRow], short: bool = True,
               width: int = WIDTH) -> str:
    """The table for a terminal, in blocks of columns no wider than ``width`` (``*`` marks the
    best; a stopped run's whole-run metrics read ``stopped``)."""
    rows = ordered(rows)
    several = len({r.estimator for r in rows if r.estimator}) > 1
    label_w = max(_LABEL_W, *(len(m.heading(short)) + 1 for m in metrics)) if not short else _LABEL_W
    cells = table_cells(metrics, rows)
    cw = _CELL_W if short else _CELL_W + 1  # every metric: room for 1,234.56
    out: list[str] = []
    for block in _blocks(rows, label_w, width, cw):
        idx = [rows.index(r) for r in block]
        spans: list[tuple[str, int]] = []
        for r in block:
            if spans and spans[-1][0] == r.column:
                spans[-1] = (r.column, spans[-1][1] + 1)
            else:
                spans.append((r.column, 1))
        head = " " * label_w + "".join(
            f"{_fit(c.partition(':')[0], n * cw - 1):^{n * cw}s}" for c, n in spans)
        out.append(head.rstrip())
        if several:
            out.append((" " * label_w + "".join(
                f"{_fit(c.partition(':')[2], n * cw - 1):^{n * cw}s}" for c, n in spans)).rstrip())
        out.append(f"{'':{label_w}s}" + "".join(f"{r.run:>{cw}s}" for r in block))
        out.append(f"{'status':{label_w}s}" + "".join(
            f"{('ok' if r.finished else 'error' if r.status == 'error' else 'stopped'):>{cw}s}"
            for r in block))
        out.append(f"{'ran to [s]':{label_w}s}" + "".join(
            f"{(r.t_end if r.finished else r.stopped_at) or 0.0:>{cw}.2f}" for r in block))
        for m, row_cells in cells:
            texts = []
            for r, i in zip(block, idx):
                c = row_cells[i]
                t = "stopped" if not c.numeric else _narrow(m, r, c.text, cw - 2) + ("*" if c.best else "")
                texts.append(f"{_fit(t, cw - 1):>{cw}s}")
            out.append(f"{_fit(m.heading(short), label_w - 1):{label_w}s}" + "".join(texts))
        out.append("")
    return "\n".join(out).rstrip("\n")


def _wrap(text: str, width: int, indent: str = "") -> str:
    return textwrap.fill(text, width=width, initial_indent=indent, subsequent_indent=indent + "  ",
                         break_on_hyphens=False)


def text_report(doc: Mapping[str, Any], rows: Sequence[RunRow], base: ExperimentConfig,
                extra: Sequence[RunRow] = (), width: int = WIDTH) -> str:
    """What the terminal shows: the headline (its criterion first), the key table, then the mode
    lines, the stopped runs' recorded causes and the lost points — every line at most ``width``
    columns."""
    title = f"compare {base.name} (scene {base.scene}, {base.duration:g} s, {_seed_words(doc, base)})"
    lines = [_wrap(title, width), ""]
    lines += [_wrap(s, width) for s in doc.get("headline") or headline(rows, doc.get("skipped"), extra,
                                                                        _transient(doc))]
    lines += ["", _wrap(f"Key metrics ({_window_words(doc)}; * the best of the finished runs of real "
                        f"feedback, "
                        "ideal being the reference; the ranked row marks the winner, or every run tied with "
                        "the first; a stopped run's largest values are those up to its stop, and \"stopped\" "
                        f"where a metric needs the whole run{_mean_words(rows)}):", width), ""]
    lines.append(text_table(key_metrics(rows), rows, width=width))
    lines += ["", "Modes (each with synchronization, sync, and without it, nosync: coupling none):"]
    lines += [_wrap(m.text(), width, "  ") for m in mode_lines(rows, base)]
    stopped = stopped_lines(rows)
    if stopped:
        lines += ["", "Runs that did not finish (as recorded):"] + [_wrap(s, width, "  ") for s in stopped]
    lost = lost_lines(rows)
    if lost:
        lines += ["", "Camera points lost:"] + [_wrap(s, width, "  ") for s in lost]
    for names, why in _skipped(doc):
        lines.append(_wrap(f"skipped {', '.join(names)}: {why}", width))
    return "\n".join(lines)


def _transient(doc: Mapping[str, Any]) -> float | None:
    return (doc.get("windows") or {}).get("transient_s")


def _window_words(doc: Mapping[str, Any]) -> str:
    t = _transient(doc)
    return f"transient t < {t:g} s, steady t ≥ {t:g} s" if t is not None else "over the whole run"


def _seed_words(doc: Mapping[str, Any], base: ExperimentConfig) -> str:
    seeds = list(doc.get("seeds") or [base.seed])
    return f"seed {seeds[0]}" if len(seeds) == 1 else f"seeds {seeds[0]}–{seeds[-1]}"


def _mean_words(rows: Sequence[RunRow]) -> str:
    n = max((r.seeds for r in rows), default=1)
    return f"; each value the mean over {n} seeds" if n > 1 else ""


def _skipped(doc: Mapping[str, Any]) -> list[tuple[list[str], str]]:
    """The skipped columns grouped by their reason (every camera column of a config without
    cameras shares one), in column order."""
    groups: dict[str, list[str]] = {}
    for name, why in doc.get("skipped", {}).items():
        groups.setdefault(why, []).append(name)
    return [(names, why) for why, names in groups.items()]


# ------------------------------------------------------------------ Markdown
def _md_escape(text: str) -> str:
    return text.replace("|", "\\|")


def _md_table(metrics: Sequence[Metric], rows: Sequence[RunRow],
              extra: Callable[[Metric], str] | None = None) -> list[str]:
    rows = ordered(rows)
    head = "| metric | " + " | ".join(f"{r.column} {r.run}" for r in rows) + " |"
    out = [head + (" compare.json (SI) |" if extra else ""),
           "|---|" + "---:|" * len(rows) + ("---|" if extra else "")]
    out.append("| status | " + " | ".join(
        "ok" if r.finished else f"{r.status} at {r.stopped_at or 0:.2f} s" for r in rows) + " |"
        + (" `status` |" if extra else ""))
    for m, cells in table_cells(metrics, rows):
        texts = [(f"**{c.text}**" if c.best else c.text) + (f" ({c.spread})" if c.spread else "")
                 for c in cells]
        out.append(f"| {_md_escape(m.heading())} | " + " | ".join(texts) + " |"
                   + (f" {extra(m)} |" if extra else ""))
    return out


def markdown_report(doc: Mapping[str, Any], rows: Sequence[RunRow], base: ExperimentConfig,
                    extra: Sequence[RunRow] = ()) -> str:
    """``compare.md``: the headline, both tables, the claims over seeds, the modes, the stops,
    the lost points, the skips."""
    out = [f"# Feedback comparison: {base.name}", ""]
    out += [" ".join(doc.get("headline") or headline(rows, doc.get("skipped"), extra, _transient(doc))), ""]
    out += [f"Scene `{base.scene}`, {base.duration:g} s, {_seed_words(doc, base)}; every mode runs the same "
            "task with synchronization (`sync`, the config's cross coupling) and without (`nosync`).", ""]
    out += ["## Key metrics", "", f"{_window_words(doc).capitalize()}. Bold: the best of the finished "
                                  f"runs of "
            "real feedback (`ideal` is the reference); the ranked row bolds the winner, or every run tied "
            "with "
            "the first. A run that stopped shows its largest values up to the stop, and \"stopped at\" where "
            f"a metric needs the whole run{_mean_words(rows)}; (min–max) the range over the seeds.", ""]
    out += _md_table(key_metrics(rows), rows)
    out += ["", "## All metrics", ""]
    out += _md_table(all_metrics(base, rows), rows,
                     extra=lambda m: f"`{m.name}`" if m.name != "points_lost" else "")
    out += ["", "## What synchronization buys", "",
            "Steady RMS synchronization error without synchronization over with it:", "",
            "| mode | nosync / sync |", "|---|---:|"]
    out += [f"| {m} | {g} |" for m, g in sync_gain(rows).items()]
    if doc.get("claims"):
        out += ["", "## Claims, checked on every seed", ""] + [
            f"- {c['text']}: {c['held']} of {c['of']} seeds" if c["of"] else f"- {c['text']}: one value"
            for c in doc["claims"]]
    out += ["", "## Modes", ""]
    for line in mode_lines(rows, base):
        diff = ", ".join(f"`{d}`" for d in line.differences) or "nothing"
        out.append(f"- **{line.column}**: sensors {line.sensors}; estimator {line.estimator}; believed base "
                   f"{line.base}; fallback {line.fallback}. Differs from the base config in {diff}.")
    stopped = stopped_lines(rows)
    if stopped:
        out += ["", "## Runs that did not finish", ""] + [f"- {_md_escape(s)}" for s in stopped]
    lost = lost_lines(rows)
    if lost:
        out += ["", "## Camera points lost", ""] + [f"- {_md_escape(s)}" for s in lost]
    if doc.get("skipped"):
        out += ["", "## Skipped modes", ""] + [
            f"- {', '.join(f'`{m}`' for m in names)}: {_md_escape(w)}" for names, w in _skipped(doc)]
    out += ["", "## Notes", ""] + [f"- {n}" for n in notes()]
    return "\n".join(out) + "\n"


def sync_gain(rows: Sequence[RunRow]) -> dict[str, str]:
    """What synchronization buys, per column: steady RMS sync error without / with synchronization, or
    why there is no ratio (a run that did not finish: its maximum covers only part of the task)."""
    out: dict[str, str] = {}
    for col in columns_of(rows):
        runs = {r.run: r for r in rows if r.column == col}
        bad = [r for r in ("sync", "nosync") if r in runs and not runs[r].finished]
        if bad:
            out[col] = f"n/a ({' and '.join(bad)} {runs[bad[0]].status})"
            continue
        a = runs["nosync"].metric(CRITERION) if "nosync" in runs else None
        b = runs["sync"].metric(CRITERION) if "sync" in runs else None
        out[col] = f"{a / b:.3g}×" if a is not None and b else "n/a"
    return out
