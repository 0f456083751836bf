"""The comparison as people read it: the side-by-side table (terminal, Markdown) and ``report.html``.

One table: a row per metric (per arm where it is the arm's), a column per run — each feedback
mode with synchronization (``sync``) and without (``nosync``). Values are shown in readable units
(mm, mm/s); ``compare.json`` keeps SI. Below the table: what synchronization buys (the ratio
nosync / sync of the largest synchronization error, per mode), the status of every run that did
not finish, and the skipped modes with their reasons. ``report.html`` is one self-contained file:
the table, the figures as embedded PNG and the video (embedded when small, else linked).
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from visionsync.config import ExperimentConfig, dumps_config
from visionsync.experiment.metrics import CHATTER_CUTOFF_HZ, GRASP_TOLERANCE_M, TRANSIENT_S

__all__ = ["Row", "table_rows", "sync_gain", "text_table", "markdown_report", "html_report",
           "EMBED_VIDEO_BYTES"]

#: Largest video embedded in ``report.html`` (a larger one is linked as ``video.mp4``) [bytes].
EMBED_VIDEO_BYTES = 8 * 1024 * 1024

_RUNS = ("sync", "nosync")


@dataclass(frozen=True)
class Row:
    """One row of the table: a label with its display unit, the metric, the display scale."""

    label: str
    metric: str
    unit: str
    scale: float = 1.0
    flag: bool = False  # a yes/no metric (1 / 0)


def table_rows(cfg: ExperimentConfig, doc: Mapping[str, Any]) -> list[Row]:
    """The rows of the table, in order; a row no run has (the internal force of an uncoupled
    scene, the velocity error of runs without joint measurements) is left out."""
    arms = [a.name for a in cfg.arms]
    joint = cfg.controller.space == "joint"
    u, s, tu = ("deg", 1.0, "deg") if joint else ("m", 1e3, "mm")
    rows: list[Row] = []
    for P in arms:
        rows.append(Row(f"RMS tracking error, {P}", f"rms_tracking_error_{P}_{u}", tu, s))
        rows.append(Row(f"max tracking error, {P}", f"max_abs_tracking_error_{P}_{u}", tu, s))
    rows += [
        Row("max |ε| (largest axis)", "max_abs_sync_error_m", "mm", 1e3),
        Row("RMS ‖ε‖", "rms_sync_error_m", "mm", 1e3),
        Row("max pot error (largest axis)", "max_abs_pot_error_m", "mm", 1e3),
        Row("RMS pot error", "rms_pot_error_m", "mm", 1e3),
        Row("peak internal force", "max_abs_internal_force_N", "N"),
        Row(f"grasp held (±{GRASP_TOLERANCE_M * 1e3:g} mm, no stop)", "grasp_held", "", flag=True),
        Row("max grasp-distance change", "max_abs_grasp_distance_change_m", "mm", 1e3),
    ]
    for P in arms:
        rows.append(Row(f"chatter: TV of τ, {P}", f"chatter_tv_{P}_Nm_per_s", "N m/s"))
    for P in arms:
        rows.append(Row(f"chatter: τ power > {CHATTER_CUTOFF_HZ:g} Hz, {P}", f"chatter_hf_share_{P}_pct",
                        "%"))
    for P in arms:
        rows.append(Row(f"chatter: zero crossings of s, {P}", f"s_zero_crossings_{P}_per_s", "1/s"))
    for P in arms:
        rows.append(Row(f"velocity-estimate error (RMS), {P}", f"rms_velocity_estimate_error_{P}_m_per_s",
                        "mm/s", 1e3))
    rows.append(Row("frames lost", "frames_lost", ""))
    present = {k for runs in doc["modes"].values() for m in runs.values() for k in m}
    return [r for r in rows if r.metric in present]


def _cell(row: Row, metrics: Mapping[str, Any] | None) -> str:
    if metrics is None:
        return ""
    v = metrics.get(row.metric)
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if row.flag:
        return "yes" if v >= 0.5 else "no"
    if row.metric == "frames_lost":
        return f"{v:.3g}"
    return f"{v * row.scale:.4g}"


def _columns(doc: Mapping[str, Any]) -> list[tuple[str, str]]:
    return [(mode, run) for mode in doc["modes"] for run in _RUNS if run in doc["modes"][mode]]


def sync_gain(doc: Mapping[str, Any]) -> dict[str, float | str]:
    """What synchronization buys, per mode: max sync error without / with synchronization, or why
    there is no ratio (a run that did not finish: its maximum covers only part of the task)."""
    out: dict[str, float | str] = {}
    for mode, runs in doc["modes"].items():
        bad = [r for r in _RUNS if doc["status"][mode][r]["status"] != "ok"]
        if bad:
            out[mode] = f"n/a ({' and '.join(bad)} {doc['status'][mode][bad[0]]['status']})"
            continue
        a = runs.get("nosync", {}).get("max_abs_sync_error_m")
        b = runs.get("sync", {}).get("max_abs_sync_error_m")
        ok = a is not None and b and math.isfinite(a) and math.isfinite(b)
        out[mode] = a / b if ok else "n/a"
    return out


def _skipped(doc: Mapping[str, Any]) -> list[tuple[list[str], str]]:
    """The skipped columns grouped by their reason (every camera column of a config without
    cameras shares one), in column order."""
    groups: dict[str, list[str]] = {}
    for name, why in doc["skipped"].items():
        groups.setdefault(why, []).append(name)
    return [(names, why) for why, names in groups.items()]


def _status_lines(doc: Mapping[str, Any]) -> list[str]:
    lines = []
    for mode, runs in doc["status"].items():
        for run, s in runs.items():
            if s["status"] != "ok":
                lines.append(f"{mode} {run}: {s['status']}: {s['message']}")
    return lines


def _notes(doc: Mapping[str, Any]) -> list[str]:
    return [
        f"Chatter and velocity-estimate metrics over t >= {TRANSIENT_S:g} s (after the start-up "
        f"transient); τ's power share above {CHATTER_CUTOFF_HZ:g} Hz by Welch's estimate of the "
        "detrended torque; all from the recorded samples.",
        "Velocity-estimate error: the estimator's ẋ where it gives one, else J(q_meas) q̇_meas, "
        "against J(q) q̇ of the true state (lag included).",
        "compare.json also holds the worst arm's value of each per-arm chatter and velocity metric "
        "under its name without the arm: " + ", ".join(f"{n}" for n in _WORST if _present(doc, n)) + ".",
    ]


#: The worst-arm names of ``compare.json`` (the table shows each arm's own).
_WORST = ("chatter_tv_Nm_per_s", "chatter_hf_share_pct", "s_zero_crossings_per_s",
          "rms_velocity_estimate_error_m_per_s")


def _present(doc: Mapping[str, Any], name: str) -> bool:
    return any(name in m for runs in doc["modes"].values() for m in runs.values())


def _gain_text(g: float | str) -> str:
    return g if isinstance(g, str) else f"{g:.3g}×"


def text_table(doc: Mapping[str, Any], cfg: ExperimentConfig) -> str:
    """The side-by-side table for a terminal."""
    rows = table_rows(cfg, doc)
    cols = _columns(doc)
    lw = max([len(f"{r.label} [{r.unit}]") for r in rows] + [6])
    width = 11
    lines = [f"compare {cfg.name}  (scene {cfg.scene}, {cfg.duration:g} s, seed {cfg.seed})"]
    spans = {m: sum(1 for c in cols if c[0] == m) * width for m in doc["modes"]}
    head1 = " " * lw + "".join(f"{m:^{spans[m]}s}" for m in doc["modes"])
    head2 = f"{'':{lw}s}" + "".join(f"{run:>{width}s}" for _, run in cols)
    status = f"{'status':{lw}s}" + "".join(
        f"{doc['status'][m][run]['status']:>{width}s}" for m, run in cols)
    lines += [head1, head2, status]
    for r in rows:
        label = f"{r.label} [{r.unit}]" if r.unit else r.label
        lines.append(f"{label:{lw}s}" + "".join(
            f"{_cell(r, doc['modes'][m].get(run)):>{width}s}" for m, run in cols))
    lines.append("")
    lines.append("what synchronization buys (max sync error, nosync / sync): " + ", ".join(
        f"{m} {_gain_text(g)}" for m, g in sync_gain(doc).items()))
    for line in _status_lines(doc):
        lines.append(f"  {line}")
    for names, why in _skipped(doc):
        lines.append(f"skipped {', '.join(names)}: {why}")
    return "\n".join(lines)


def _md_escape(text: str) -> str:
    return text.replace("|", "\\|")


def markdown_report(doc: Mapping[str, Any], cfg: ExperimentConfig) -> str:
    """``compare.md``: the table, what synchronization buys, runs that did not finish, skips."""
    rows = table_rows(cfg, doc)
    cols = _columns(doc)
    out = [f"# Feedback comparison: {cfg.name}", "",
           f"Scene `{cfg.scene}`, {cfg.duration:g} s, seed {cfg.seed}; every mode runs the same task "
           "with synchronization (`sync`, the config's cross coupling) and without (`nosync`).", ""]
    out.append("| metric | " + " | ".join(f"{m} {run}" for m, run in cols) + " | compare.json (SI) |")
    out.append("|---|" + "---:|" * len(cols) + "---|")
    out.append("| status | " + " | ".join(doc["status"][m][run]["status"] for m, run in cols)
               + " | `status` |")
    for r in rows:
        label = f"{r.label} [{r.unit}]" if r.unit else r.label
        out.append(f"| {_md_escape(label)} | " + " | ".join(
            _cell(r, doc["modes"][m].get(run)) for m, run in cols) + f" | `{r.metric}` |")
    out += ["", "## What synchronization buys", "",
            "Largest synchronization error without synchronization over with it:", "",
            "| mode | nosync / sync |", "|---|---:|"]
    out += [f"| {m} | {_gain_text(g)} |" for m, g in sync_gain(doc).items()]
    status = _status_lines(doc)
    if status:
        out += ["", "## Runs that did not finish", ""] + [f"- {_md_escape(s)}" for s in status]
    if doc["skipped"]:
        out += ["", "## Skipped modes", ""] + [
            f"- {', '.join(f'`{m}`' for m in names)}: {_md_escape(w)}" for names, w in _skipped(doc)]
    out += ["", "## Notes", ""] + [f"- {n}" for n in _notes(doc)]
    return "\n".join(out) + "\n"


_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em; color: #222; }
p, ul, h1, h2, details { max-width: 75em; }
.scroll { overflow-x: auto; }
table { border-collapse: collapse; font-size: 0.85em; margin: 1em 0; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.5em; white-space: nowrap; }
td code { font-size: 0.85em; color: #555; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
th { background: #f2f2f2; }
tr:nth-child(even) td { background: #fafafa; }
.ok { color: #1a7f37; } .bad { color: #b42318; font-weight: bold; }
figure { margin: 1.5em 0; } figure img { max-width: min(100%, 900px); border: 1px solid #ddd; }
video { max-width: min(100%, 900px); } pre { background: #f6f6f6; padding: 1em; overflow-x: auto; }
"""


def html_report(doc: Mapping[str, Any], cfg: ExperimentConfig, figures: Mapping[str, bytes],
                video: Path | None = None, video_note: str = "") -> str:
    """``report.html``: one file that opens in a browser, with nothing to fetch.

    Args:
        doc: the ``compare.json`` mapping.
        cfg: the base config.
        figures: PNG bytes by figure stem (embedded as base64).
        video: the video file; embedded up to :data:`EMBED_VIDEO_BYTES`, else linked by its name
            (it sits beside the report).
        video_note: what the video shows.
    """
    e = html.escape
    rows = table_rows(cfg, doc)
    cols = _columns(doc)
    modes = list(doc["modes"])
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>visionsync compare: {e(cfg.name)}</title><style>{_CSS}</style></head><body>",
             f"<h1>Feedback comparison: {e(cfg.name)}</h1>",
             f"<p>Scene <code>{e(cfg.scene)}</code>, {cfg.duration:g} s, seed {cfg.seed}. Every mode runs "
             "the same task with synchronization (<em>sync</em>, the config's cross coupling) and "
             "without (<em>nosync</em>).</p>",
             '<div class="scroll"><table><thead><tr><th rowspan=2>metric</th>'
             + "".join(f"<th colspan={sum(1 for c in cols if c[0] == m)}>{e(m)}</th>" for m in modes)
             + "<th rowspan=2>compare.json (SI)</th></tr><tr>"
             + "".join(f"<th>{run}</th>" for _, run in cols) + "</tr></thead><tbody>"]
    parts.append("<tr><td>status</td>" + "".join(
        f'<td class="{"ok" if doc["status"][m][run]["status"] == "ok" else "bad"}">'
        f'{e(doc["status"][m][run]["status"])}</td>' for m, run in cols)
        + "<td><code>status</code></td></tr>")
    for r in rows:
        label = f"{r.label} [{r.unit}]" if r.unit else r.label
        parts.append(f"<tr><td>{e(label)}</td>" + "".join(
            f'<td class="num">{e(_cell(r, doc["modes"][m].get(run)))}</td>' for m, run in cols)
            + f"<td><code>{e(r.metric)}</code></td></tr>")
    parts.append("</tbody></table></div>")
    parts.append("<h2>What synchronization buys</h2><p>Largest synchronization error without "
                 "synchronization over with it: " + ", ".join(
                     f"<b>{e(m)}</b> {e(_gain_text(g))}" for m, g in sync_gain(doc).items()) + "</p>")
    status = _status_lines(doc)
    if status:
        parts.append("<h2>Runs that did not finish</h2><ul>" + "".join(
            f'<li class="bad">{e(s)}</li>' for s in status) + "</ul>")
    if doc["skipped"]:
        parts.append("<h2>Skipped modes</h2><ul>" + "".join(
            f"<li>{', '.join(f'<code>{e(m)}</code>' for m in names)}: {e(w)}</li>"
            for names, w in _skipped(doc)) + "</ul>")
    if video is not None:
        parts.append(f"<h2>Video</h2><p>{e(video_note)}: detections (green), true points (red), "
                     "estimates and their covariance ellipses (blue).</p>")
        size = video.stat().st_size
        if size <= EMBED_VIDEO_BYTES:
            data = base64.b64encode(video.read_bytes()).decode()
            parts.append(f'<video controls muted src="data:video/mp4;base64,{data}"></video>')
        else:
            parts.append(f'<video controls muted src="{e(video.name)}"></video>'
                         f'<p><a href="{e(video.name)}">{e(video.name)}</a> '
                         f"({size / 1e6:.1f} MB, beside this report)</p>")
    elif video_note:
        parts.append(f"<h2>Video</h2><p>{e(video_note)}</p>")
    parts.append("<h2>Figures</h2>")
    for stem, png in figures.items():
        data = base64.b64encode(png).decode()
        parts.append(f'<figure><img alt="{e(stem)}" src="data:image/png;base64,{data}">'
                     f"<figcaption>{e(stem)}.png</figcaption></figure>")
    parts.append("<h2>Notes</h2><ul>" + "".join(f"<li>{e(n)}</li>" for n in _notes(doc)) + "</ul>")
    parts.append(f"<details><summary>Base config</summary><pre>{e(dumps_config(cfg))}</pre></details>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
