"""``report.html``: the comparison as a result page, one self-contained file.

Top to bottom: the headline (the result in words, its criterion first,
:mod:`~visionsync.comparison.headline`), a table of contents, the key metrics (:data:`~visionsync.
comparison.report.KEY`, a row per run and a column per metric, so every run shows at 1024 px
without scrolling sideways), what synchronization buys, the claims checked on every seed, the
synchronization term's integral, every metric behind a ``<details>``, the runs that stopped with
the part their cause was found in, the camera points lost, what each mode is, the video (or how
to make one), the figures under one legend, and the provenance (command line, date, versions,
commit and whether the checkout was clean, host CPU, GL renderer, wall time per run, links to the
folder's files). Figures, videos and posters are embedded as data URIs: nothing is fetched; the
links point at the files beside the page. Every colour pair of the text meets WCAG AA (4.5:1,
:data:`COLOURS`).
"""

from __future__ import annotations

import base64
import html
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from visionsync.comparison.causes import stop_cause
from visionsync.comparison.headline import cause_text, display_names, headline, mm, what_stopped
from visionsync.comparison.modes import mode_lines
from visionsync.comparison.rank import gains
from visionsync.comparison.report import (
    KEY_NOTES,
    Cell,
    Metric,
    all_metrics,
    key_metrics,
    lost_lines,
    notes,
    ordered,
    table_cells,
)
from visionsync.comparison.rows import RunRow, columns_of
from visionsync.config import ExperimentConfig, dumps_config

__all__ = ["html_report", "EMBED_VIDEO_BYTES", "COLOURS", "SECTIONS"]

#: Largest video embedded in ``report.html`` (a larger one is linked) [bytes].
EMBED_VIDEO_BYTES = 8 * 1024 * 1024
#: Every (text, background) colour pair of the page's CSS, checked for 4.5:1 by a test.
COLOURS = {
    "body": ("#1f2328", "#ffffff"), "meta": ("#57606a", "#ffffff"), "headline": ("#1f2328", "#f6f8fa"),
    "stopped": ("#57606a", "#f4f5f7"), "best": ("#116329", "#eaf7ee"), "ok": ("#116329", "#ffffff"),
    "bad": ("#a40e26", "#ffffff"), "th": ("#1f2328", "#eef1f4"), "th.stopped": ("#a40e26", "#eef1f4"),
    "caption": ("#444c56", "#ffffff"), "code": ("#1f2328", "#f6f8fa"), "link": ("#0550ae", "#ffffff"),
    "spread": ("#57606a", "#ffffff"),
}
#: The page's sections in order: (id, title) — the table of contents.
SECTIONS = (
    ("headline", "Result"), ("key", "Key metrics"), ("buys", "What synchronization buys"),
    ("claims", "Claims over seeds"), ("integral", "The synchronization term's integral"),
    ("all", "Every metric"), ("stops", "Runs that stopped"), ("lost", "Camera points lost"),
    ("skipped", "Skipped modes"), ("modes", "What each mode is"), ("video", "Video"),
    ("figures", "Figures"), ("provenance", "Provenance"), ("notes", "Notes"),
)

_C = COLOURS
_CSS = f"""
*, *::before, *::after {{ box-sizing: border-box; }}
body {{ margin: 0; font-family: system-ui, -apple-system, "Segoe UI", sans-serif; color: {_C['body'][0]};
       line-height: 1.45; background: #fff; }}
a {{ color: {_C['link'][0]}; }}
main {{ max-width: 1180px; margin: 0 auto; padding: 1.2rem 1.6rem 3rem; }}
h1 {{ font-size: 1.6rem; margin: 0.2rem 0 0.2rem; }}
h2 {{ font-size: 1.2rem; margin: 2rem 0 0.6rem; border-bottom: 1px solid #d8dee4; padding-bottom: 0.2rem; }}
p, li, dd {{ overflow-wrap: anywhere; }}
.meta {{ color: {_C['meta'][0]}; margin: 0 0 0.8rem; font-size: 0.92rem; }}
.headline {{ background: {_C['headline'][1]}; border-left: 4px solid #0969da; padding: 0.6rem 1rem;
             margin: 0.8rem 0; }}
.headline p {{ margin: 0.45rem 0; }}
.headline p.criterion {{ font-size: 0.95rem; }}
.headline p.winner {{ font-size: 1.12rem; font-weight: 600; }}
nav.toc ol {{ columns: 3 12rem; margin: 0.4rem 0; padding-left: 1.4rem; font-size: 0.92rem; }}
.scroll {{ overflow-x: auto; max-width: 100%; border: 1px solid #d8dee4; margin: 0.6rem 0; }}
table {{ border-collapse: separate; border-spacing: 0; font-size: 0.86rem; }}
th, td {{ border-right: 1px solid #e1e4e8; border-bottom: 1px solid #e1e4e8; padding: 0.28rem 0.45rem; }}
thead th {{ background: {_C['th'][1]}; text-align: center; }}
table.runs {{ width: 100%; font-size: 0.74rem; }}
table.runs thead th {{ font-weight: 600; vertical-align: bottom; overflow-wrap: anywhere; }}
table.runs th.label {{ text-align: left; font-weight: 600; background: #fff; width: 7rem; }}
table.runs td, table.runs th {{ padding: 0.2rem 0.22rem; }}
table.runs span.spread {{ font-size: 0.66rem; }}
table.runs td.stopped.text {{ min-width: 3.2rem; }}
table.metrics th.label {{ position: sticky; left: 0; z-index: 1; background: #fff; text-align: left;
                         font-weight: 500; min-width: 9.5rem; max-width: 15rem; white-space: normal;
                         box-shadow: 2px 0 0 #d8dee4; }}
table.metrics thead th.label {{ background: {_C['th'][1]}; }}
td.num {{ text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }}
span.spread {{ display: block; font-size: 0.72rem; color: {_C['spread'][0]}; }}
td.stopped {{ color: {_C['stopped'][0]}; background: {_C['stopped'][1]}; }}
td.stopped span.spread {{ color: {_C['stopped'][0]}; }}
td.stopped.text {{ font-size: 0.76rem; white-space: normal; min-width: 4rem; text-align: center; }}
td.best {{ font-weight: 700; color: {_C['best'][0]}; background: {_C['best'][1]}; }}
td.best span.spread {{ color: {_C['best'][0]}; }}
td.ok {{ color: {_C['ok'][0]}; text-align: center; }}
td.bad {{ color: {_C['bad'][0]}; text-align: center; font-weight: 600; white-space: normal;
          font-size: 0.78rem; }}
td.gain {{ text-align: center; }}
th.stopped {{ color: {_C['th.stopped'][0]}; }}
.key {{ font-size: 0.85rem; color: {_C['meta'][0]}; }}
dl.modes dt {{ font-weight: 700; margin-top: 0.6rem; }}
dl.modes dd {{ margin: 0.1rem 0 0 1.2rem; }}
dl.modes .diff {{ color: {_C['meta'][0]}; font-size: 0.85rem; }}
code {{ font-size: 0.86em; background: {_C['code'][1]}; padding: 0 0.2em; border-radius: 3px;
       overflow-wrap: anywhere; }}
figure {{ margin: 1.2rem 0; }}
figure img, video {{ max-width: 100%; height: auto; border: 1px solid #d8dee4; display: block; }}
figcaption {{ font-size: 0.88rem; color: {_C['caption'][0]}; margin-top: 0.3rem; max-width: 60rem; }}
ul.legend {{ list-style: none; padding: 0; columns: 3 15rem; font-size: 0.85rem; }}
ul.legend li {{ break-inside: avoid; margin: 0.1rem 0; }}
ul.legend svg {{ vertical-align: middle; margin-right: 0.35rem; }}
ul.stops li {{ margin: 0.35rem 0; }}
.recorded {{ color: {_C['meta'][0]}; font-size: 0.85rem; }}
table.facts th {{ text-align: left; background: {_C['code'][1]}; vertical-align: top; white-space: nowrap; }}
table.facts td {{ white-space: normal; }}
pre {{ background: {_C['code'][1]}; padding: 0.8rem; overflow-x: auto; font-size: 0.8rem; }}
details > summary {{ cursor: pointer; font-weight: 600; margin: 0.6rem 0; }}
"""


def _e(text: object) -> str:
    return html.escape(str(text))


def _b64(data: bytes) -> str:
    return base64.b64encode(data).decode()


def _bold_names(text: str, names: Sequence[str]) -> str:
    """``text`` escaped, each column name in it bold."""
    escaped = _e(text)
    if not names:
        return escaped
    pattern = "|".join(re.escape(_e(n)) for n in sorted(set(names), key=len, reverse=True))
    return re.sub(rf"(?<![\w:/'])({pattern})(?![\w'])", r"<b>\1</b>", escaped)


def _td(c: Cell) -> str:
    cls = ["num" if c.numeric else "text"]
    if c.stopped:
        cls.append("stopped")
    if c.best:
        cls.append("best")
    mark = " ★" if c.best else ""
    text = _e(c.text).replace(" s", "&nbsp;s")  # "stopped at 0.17 s" breaks before the time, not in it
    spread = f'<span class="spread">{_e(c.spread)}</span>' if c.spread else ""
    return f'<td class="{" ".join(cls)}">{text}{mark}{spread}</td>'


def _status(r: RunRow) -> str:
    if r.finished:
        return '<td class="ok">finished</td>'
    seeds = f" on {r.seeds - r.finished_seeds} of {r.seeds} seeds" if r.seeds > 1 else ""
    return f'<td class="bad">{_e(r.status)} at {r.stopped_at or 0.0:.2f}&nbsp;s{seeds}</td>'


def _key_table(rows: Sequence[RunRow]) -> str:
    """The key metrics: a row per run (a column's two runs together), a column per metric."""
    rows = ordered(rows)
    names = display_names(rows)
    cells = table_cells(key_metrics(rows), rows)
    head = ('<thead><tr><th class="label" scope="col">mode</th><th scope="col">run</th>'
            '<th scope="col">status</th>' + "".join(
                f'<th scope="col" title="{_e(m.heading())}">{_e(m.heading(short=True))}</th>'
                for m, _ in cells)
            + "</tr></thead>")
    body = []
    for i, r in enumerate(rows):
        first = i == 0 or rows[i - 1].column != r.column
        span = sum(1 for x in rows if x.column == r.column)
        label = (f'<th class="label" scope="rowgroup" rowspan="{span}">{_e(names[r.column])}</th>'
                 if first else "")
        body.append(f"<tr>{label}<td>{_e(r.run)}</td>{_status(r)}"
                    + "".join(_td(row_cells[i]) for _, row_cells in cells) + "</tr>")
    return f'<div class="scroll"><table class="runs">{head}<tbody>{"".join(body)}</tbody></table></div>'


def _metrics_table(metrics: Sequence[Metric], rows: Sequence[RunRow]) -> str:
    """Every metric: a row per metric, a column per run (the box scrolls; the label stays)."""
    rows = ordered(rows)
    several = len({r.estimator for r in rows if r.estimator}) > 1
    cols = columns_of(rows)
    span = {c: sum(1 for r in rows if r.column == c) for c in cols}
    n_head = 3 if several else 2
    head = [f'<tr><th class="label" rowspan="{n_head}">metric</th>'
            + "".join(f'<th colspan="{span[c]}">{_e(c.partition(":")[0])}</th>' for c in cols)
            + f'<th rowspan="{n_head}">compare.json (SI)</th></tr>']
    if several:
        head.append("<tr>" + "".join(f'<th colspan="{span[c]}">{_e(c.partition(":")[2] or "—")}</th>'
                                     for c in cols) + "</tr>")
    head.append("<tr>" + "".join(f'<th class="{"" if r.finished else "stopped"}">{r.run}</th>' for r in rows)
                + "</tr>")
    parts = ['<div class="scroll"><table class="metrics"><thead>', "".join(head), "</thead><tbody>",
             '<tr><th class="label">status</th>' + "".join(_status(r) for r in rows)
             + "<td><code>status</code></td></tr>"]
    for m, cells in table_cells(metrics, rows):
        parts.append(f'<tr><th class="label">{_e(m.heading())}</th>' + "".join(_td(c) for c in cells)
                     + f"<td><code>{_e(m.name)}</code></td></tr>")
    parts.append("</tbody></table></div>")
    return "".join(parts)


def _buys(rows: Sequence[RunRow]) -> str:
    names = display_names(rows)
    items = [(names[g.sync.column], f"{g.ratio:.3g}×", g.holds_on) for g in gains(rows)]
    if not items:
        return ('<h2 id="buys">What synchronization buys</h2><p>No column finished both its runs: what '
                "synchronization buys is not measured.</p>")
    body = "".join(f"<tr><th>{_e(n)}</th><td class=\"num\">{_e(x)}</td><td>{h[0]} of {h[1]}</td></tr>"
                   if h[1] > 1 else f"<tr><th>{_e(n)}</th><td class=\"num\">{_e(x)}</td><td>one "
                                    f"seed</td></tr>"
                   for n, x, h in items)
    return ('<h2 id="buys">What synchronization buys</h2><p>The steady RMS synchronization error without '
            "synchronization over with it, for each column whose two runs finished, and the seeds on which "
            'synchronization lowers it.</p><div class="scroll"><table class="facts"><thead><tr><th>mode</th>'
            f"<th>nosync / sync</th><th>seeds</th></tr></thead><tbody>{body}</tbody></table></div>")


def _claims(doc: Mapping[str, Any]) -> str:
    claims = doc.get("claims") or []
    seeds = len(doc.get("seeds") or [0])
    head = '<h2 id="claims">Claims over seeds</h2>'
    if seeds < 2:
        return head + ("<p>One seed: each claim of the headline rests on one run of each mode; "
                       "<code>visionsync compare --seeds N</code> checks them on N seeds.</p>")
    if not claims:
        return head + "<p>No comparative claim to check.</p>"
    def held(c: Mapping[str, Any]) -> str:
        return "every seed" if c["held"] == c["of"] else f"{c['held']} of {c['of']} seeds"

    items = "".join(f"<li>{_e(c['text'])}: <b>{held(c)}</b></li>" for c in claims)
    return head + f"<p>Each comparative claim, checked seed by seed ({seeds} seeds):</p><ul>{items}</ul>"


def _integral(rows: Sequence[RunRow], base: ExperimentConfig) -> str:
    """The synchronization term's integral of every synchronized run, and the coupling's anti-wind-up."""
    names = display_names(rows)
    arms = [a.name for a in base.arms]
    sync = [r for r in ordered(rows) if r.run == "sync"]
    cp = base.controller.coupling
    if cp.antiwindup == "leak":
        bound = (f"<code>controller.coupling.antiwindup = \"leak\"</code> (σ = {cp.leak:g} 1/s): d/dt ∫ε "
                 f"= ε − σ∫ε, "
                 "so ‖∫ε‖ stays below max‖ε‖ / σ")
    elif cp.antiwindup == "clamp":
        b = max(abs(float(v)) for v in _flat(cp.beta))
        bound = (f"<code>controller.coupling.antiwindup = \"clamp\"</code>: each axis of ∫ε within "
                 f"±{cp.eps_int_max:g}"
                 f" m s, so ‖β∫ε‖ ≤ {_e(mm(math.sqrt(2) * b * cp.eps_int_max))}")
    else:
        bound = ("no anti-wind-up (<code>controller.coupling.antiwindup = \"none\"</code>): on a rigid "
                 "grasp ε "
                 "cannot reach zero, so nothing bounds ∫ε; <code>leak</code> or <code>clamp</code> bounds it "
                 "(docs/camera_loop.md)")
    head = "".join(f"<th>β∫ε at the end, {_e(P)} [mm]</th><th>max β∫ε, {_e(P)} [mm]</th>" for P in arms)
    body = []
    for r in sync:
        vals = "".join(f"<td class=\"num\">{_num(r.metric(f'final_beta_eps_int_{P}_m'))}</td>"
                       f"<td class=\"num\">{_num(r.metric(f'max_beta_eps_int_{P}_m'))}</td>" for P in arms)
        body.append(f"<tr><th>{_e(names[r.column])}</th>{vals}<td class=\"num\">"
                    f"{_num(r.metric('rms_pot_error_steady_m'))}</td></tr>")
    return ('<h2 id="integral">The synchronization term\'s integral</h2><p>β∫ε of eq. 4.2, what the '
            f"synchronization term adds to each arm's reference, for every run with synchronization; {bound}."
            ' The figure <a href="#fig-sync_integral">β∫ε</a> shows it over time.</p><div class="scroll">'
            f'<table class="facts"><thead><tr><th>mode</th>{head}<th>RMS pot error, steady [mm]</th></tr>'
            f"</thead><tbody>{''.join(body)}</tbody></table></div>")


def _flat(value: Any) -> list[float]:
    return [float(x) for row in value for x in (row if isinstance(row, (list, tuple)) else (row,))]


def _num(v: float | None) -> str:
    return "—" if v is None else f"{1e3 * v:.3f}"


def _stops(rows: Sequence[RunRow], extra: Sequence[RunRow], names: Sequence[str]) -> str:
    shown = display_names(rows)
    items = []
    for r in ordered(rows):
        if r.finished:
            continue
        cause = stop_cause(r, rows, extra)
        items.append(f"<li><b>{_e(shown[r.column])} {_e(r.run)}</b> stopped at {r.stopped_at or 0.0:.2f} s "
                     f"({_e(what_stopped(r))}). Cause: <b>{_e(cause.part.replace('_', ' '))}</b> — "
                     f"{_bold_names(cause_text(cause, r, shown), names)}. "
                     f'<span class="recorded">Recorded: {_e(r.message)}</span></li>')
    if not items:
        return ""
    return ('<h2 id="stops">Runs that stopped</h2><p>Each cause is the part that the comparison\'s own '
            'runs show: '
            "the same run with the base error removed, the same sensors under another estimator, the "
            "reference."
            '</p><ul class="stops">' + "".join(items) + "</ul>")


def _modes(rows: Sequence[RunRow], base: ExperimentConfig) -> str:
    parts = ['<h2 id="modes">What each mode is</h2>',
             f"<p>Every mode runs the same task ({_e(base.name)}, scene <code>{_e(base.scene)}</code>, "
             f"{base.duration:g} s) twice: with synchronization (<em>sync</em>, the base "
             "config's cross coupling) and without it (<em>nosync</em>: "
             "<code>controller.coupling.kind = \"none\"</code>).</p>", '<dl class="modes">']
    for m in mode_lines(rows, base):
        diff = ", ".join(f"<code>{_e(d)}</code>" for d in m.differences) or "nothing"
        parts.append(f"<dt>{_e(m.column)}</dt><dd><b>sensors</b> {_e(m.sensors)}; <b>estimator</b> "
                     f"{_e(m.estimator)}; <b>believed base</b> {_e(m.base)}; <b>fallback</b> "
                     f'{_e(m.fallback)}.<br><span class="diff">Differs from the base config in {diff}.'
                     "</span></dd>")
    parts.append("</dl>")
    return "".join(parts)


def _videos(doc: Mapping[str, Any], folder: Path | None) -> str:
    videos = doc.get("videos") or []
    parts = ['<h2 id="video">Video</h2>']
    if not videos:
        prov = doc.get("provenance") or {}
        command = " ".join(w for w in prov.get("command") or ["visionsync", "compare"] if w != "--no-video")
        why = f" ({_e(prov['no_video'])})" if prov.get("no_video") else ""
        return "".join(parts) + (f"<p>No video was made{why}. <code>{_e(command)} --video</code> films "
                                 f"the best "
                                 "camera mode's synchronized run through its loop camera (detections, true "
                                 "points, estimates with their covariance); <code>--video MODE[:sync|nosync]"
                                 "</code> films another.</p>")
    for v in videos:
        if not v.get("file"):
            parts.append(f"<p>{_e(v.get('caption', ''))}</p>")
            continue
        path = (folder / v["file"]) if folder is not None else None
        rel = f"videos/{v['file']}"
        poster = ""
        if folder is not None and v.get("poster") and (folder / v["poster"]).exists():
            poster = f' poster="data:image/png;base64,{_b64((folder / v["poster"]).read_bytes())}"'
        if path is not None and path.exists() and path.stat().st_size <= EMBED_VIDEO_BYTES:
            src = f"data:video/mp4;base64,{_b64(path.read_bytes())}"
            where = f'(<a href="{_e(rel)}">{_e(rel)}</a>)'
        else:
            src = rel
            size = f", {path.stat().st_size / 1e6:.1f} MB" if path is not None and path.exists() else ""
            where = f'(<a href="{_e(rel)}">{_e(rel)}</a>{size}, beside this page)'
        parts.append(f'<figure><video controls muted playsinline preload="metadata"{poster} '
                     f'width="{v.get("width", 640)}" height="{v.get("height", 480)}" src="{_e(src)}" '
                     f'aria-label="{_e(v.get("caption", "video"))}"></video>'
                     f"<figcaption>{_e(v.get('caption', ''))} {where}</figcaption></figure>")
    return "".join(parts)


def _legend(entries: Sequence[tuple[str, str, str, float, float]]) -> str:
    """The one legend of every figure: a line sample (colour, dash, opacity, width) and its label."""
    items = []
    for label, colour, dash, alpha, width in entries:
        da = ' stroke-dasharray="6 3"' if dash == "--" else ""
        items.append(f'<li><svg width="30" height="10" aria-hidden="true"><line x1="0" y1="5" x2="30" y2="5" '
                     f'stroke="{_e(colour)}" stroke-width="{1.6 * width:.1f}" '
                     f'stroke-opacity="{alpha:g}"{da}/>'
                     f"</svg>{_e(label)}</li>")
    return ('<p class="key">One legend for every figure: a colour per mode, solid with synchronization, '
            'dashed '
            "without; a camera mode's second estimator lighter; × where a run stopped.</p>"
            f'<ul class="legend">{"".join(items)}</ul>')


def _figures(figures: Mapping[str, tuple[bytes, str, str, str]], legend: str, seeds: Sequence[int]) -> str:
    if not figures:
        return ""
    parts = ['<h2 id="figures">Figures</h2>', legend]
    if len(seeds) > 1:
        parts.append(f'<p class="key">The figures draw the runs of the first seed ({seeds[0]}); the tables '
                     f"hold every seed's.</p>")
    for stem, (png, title, caption, alt) in figures.items():
        parts.append(f'<figure id="fig-{_e(stem)}"><img alt="{_e(alt)}" src="data:image/png;base64,'
                     f'{_b64(png)}"><figcaption><b>{_e(title)}.</b> {_e(caption)} '
                     f'<a href="figures/{_e(stem)}.png">figures/{_e(stem)}.png</a></figcaption></figure>')
    return "".join(parts)


def _provenance(doc: Mapping[str, Any], rows: Sequence[RunRow], figures: Sequence[str]) -> str:
    prov, ver = doc.get("provenance") or {}, doc.get("versions") or {}
    command = prov.get("command")
    commit = ver.get("git_commit")
    dirty = (" — the checkout had uncommitted changes" if ver.get("git_dirty")
             else " — the checkout was clean" if ver.get("git_dirty") is False else "")
    commit_text = f"commit <code>{_e(commit)}</code>{dirty}" if commit else "no git commit"
    libs = ", ".join(f"{k} {_e(v)}" for k, v in ver.items()
                     if k not in ("visionsync", "git_commit", "git_dirty") and v is not None)
    files = ['<a href="compare.json">compare.json</a>', '<a href="compare.md">compare.md</a>']
    files += [f'<a href="configs/{_e(_stem(r))}.toml">configs/{_e(_stem(r))}.toml</a>' for r in ordered(rows)]
    files += [f'<a href="figures/{_e(s)}.png">figures/{_e(s)}.png</a>' for s in figures]
    files += [f'<a href="videos/{_e(v["file"])}">videos/{_e(v["file"])}</a>'
              for v in doc.get("videos") or [] if v.get("file")]
    walls = "".join(f"<tr><th>{_e(c)}</th>" + "".join(
        f"<td>{_e(r.run)}: {r.wall_s:.1f} s</td>" for r in rows if r.column == c) + "</tr>"
        for c in columns_of(rows))
    seeds = doc.get("seeds") or []
    facts = [
        ("command", f"<code>{_e(' '.join(command))}</code>" if command else "(not recorded)"),
        ("date", _e(prov.get("date", "(not recorded)"))),
        ("visionsync", f"{_e(ver.get('visionsync', '?'))}, {commit_text}"),
        ("libraries", libs),
        ("host CPU", _e(prov.get("host_cpu") or "(not recorded)")),
        ("GL renderer", _e(prov.get("gl_renderer") or "none (nothing rendered)")),
        ("loops", _e(prov.get("loops") or "(not recorded)")),
        ("seeds", _e(", ".join(str(s) for s in seeds) or "(not recorded)")),
        ("runs", f"{len(rows)} runs × {max(1, len(seeds))} seed(s) on {prov.get('workers', '?')} worker "
                 f"process(es), {float(prov.get('runs_wall_s', 0.0)):.1f} s wall time"),
        ("files", " · ".join(files)),
    ]
    return ('<h2 id="provenance">Provenance</h2><div class="scroll"><table class="facts">'
            + "".join(f"<tr><th>{k}</th><td>{v}</td></tr>" for k, v in facts)
            + '</table></div><p class="key">Wall time per run (every seed together):</p><div class="scroll">'
            '<table class="facts">' + walls + "</table></div>")


def _stem(r: RunRow) -> str:
    return f"{r.column.replace(':', '-')}_{r.run}"


def _toc(present: set[str]) -> str:
    items = "".join(f'<li><a href="#{i}">{_e(t)}</a></li>' for i, t in SECTIONS if i in present)
    return f'<nav class="toc" aria-label="Contents"><b>Contents</b><ol>{items}</ol></nav>'


def _headline(sentences: Sequence[str], names: Sequence[str]) -> str:
    paras = []
    for i, s in enumerate(sentences):
        cls = ' class="criterion"' if i == 0 else ' class="winner"' if i == 1 else ""
        paras.append(f"<p{cls}>{_bold_names(s, names)}</p>")
    return '<section class="headline" id="headline">' + "".join(paras) + "</section>"


def html_report(doc: Mapping[str, Any], rows: Sequence[RunRow], base: ExperimentConfig,
                figures: Mapping[str, tuple[bytes, str, str, str]] | None = None, folder: Path | None = None,
                extra: Sequence[RunRow] = (), legend: Sequence[tuple[str, str, str, float, float]] = ()
                ) -> str:
    """``report.html``: one file that opens in a browser, with nothing to fetch.

    Args:
        doc: the ``compare.json`` mapping (its ``headline``, ``claims``, ``videos``, ``provenance``).
        rows: the comparison's rows; extra: the counterfactual runs it added.
        base: the base config.
        figures: by file stem: (PNG bytes, title, caption, alt text); embedded.
        folder: the compare folder, where the videos and posters of ``doc["videos"]`` are read
            (``videos/``); a video up to :data:`EMBED_VIDEO_BYTES` is embedded, a larger one linked.
        legend: the figures' one legend, (label, colour, dash, opacity, width) per line
            (:func:`~visionsync.comparison.figures.legend_entries`).
    """
    figures = figures or {}
    names = list(display_names(rows).values()) + columns_of(rows)
    sentences = doc.get("headline") or headline(rows, doc.get("skipped"), extra,
                                                (doc.get("windows") or {}).get("transient_s"))
    prov, ver = doc.get("provenance") or {}, doc.get("versions") or {}
    commit = ver.get("git_commit")
    seeds = doc.get("seeds") or [base.seed]
    meta = (f"Scene <code>{_e(base.scene)}</code> · {base.duration:g} s · "
            f"{'seed ' + str(seeds[0]) if len(seeds) == 1 else f'{len(seeds)} seeds'} · "
            f"{len(rows)} runs · {_e(str(prov.get('date', ''))[:10])} · "
            f"visionsync {_e(ver.get('visionsync', '?'))}" + (f" ({_e(commit[:10])})" if commit else ""))
    t = (doc.get("windows") or {}).get("transient_s")
    source = prov.get("transient_from")
    window = (f"Transient: t &lt; {t:g} s; steady: t ≥ {t:g} s" + (f" ({_e(source)})." if source else ".")
              if t is not None else "")
    body = [
        _key_table(rows),
        f'<p class="key">{window} ★ the best of the finished runs of real feedback (<code>ideal</code>, the '
        "true state, is the reference and never marked); on the ranked column the winner, or every run "
        "tied with the first. Grey: the run stopped; its largest values are those up to the stop, and a "
        "metric that needs the whole run reads \"stopped at\". —: does not apply. With seeds, the value is "
        "the mean and the small line its range.</p>",
        '<ul class="key">' + "".join(f"<li>{_e(n)}</li>" for n in KEY_NOTES) + "</ul>",
    ]
    sections = _sections(doc, rows, base, figures, folder, extra, names, legend)
    present = {"headline", "key"} | {i for i, _ in SECTIONS if f'id="{i}"' in "".join(sections)}
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             '<meta name="viewport" content="width=device-width, initial-scale=1">',
             f"<title>visionsync compare: {_e(base.name)}</title><style>{_CSS}</style></head><body><main>",
             f"<header><h1>Feedback comparison: {_e(base.name)}</h1><p class=\"meta\">{meta}</p></header>",
             _headline(sentences, names), _toc(present), '<h2 id="key">Key metrics</h2>', *body, *sections,
             f"<details><summary>Base config</summary><pre>{_e(dumps_config(base))}</pre></details>",
             "</main></body></html>"]
    return "\n".join(p for p in parts if p) + "\n"


def _sections(doc: Mapping[str, Any], rows: Sequence[RunRow], base: ExperimentConfig,
              figures: Mapping[str, tuple[bytes, str, str, str]], folder: Path | None,
              extra: Sequence[RunRow],
              names: Sequence[str], legend: Sequence[tuple[str, str, str, float, float]]) -> list[str]:
    """The page below the key table, in :data:`SECTIONS` order."""
    metrics = all_metrics(base, rows)
    out = [_buys(rows), _claims(doc)]
    if any(r.metric(f"final_beta_eps_int_{a.name}_m") is not None for r in rows for a in base.arms):
        out.append(_integral(rows, base))
    out.append(f'<h2 id="all">Every metric</h2><details><summary>All metrics ({len(metrics)} rows, with '
               f'their '
               f"compare.json names)</summary>{_metrics_table(metrics, rows)}</details>")
    out.append(_stops(rows, extra, names))
    lost = lost_lines(rows)
    if lost:
        out.append('<h2 id="lost">Camera points lost</h2><ul>' + "".join(f"<li>{_e(s)}</li>" for s in lost)
                   + "</ul>")
    if doc.get("skipped"):
        groups: dict[str, list[str]] = {}
        for col, why in doc["skipped"].items():
            groups.setdefault(why, []).append(col)
        out.append('<h2 id="skipped">Skipped modes</h2><ul>' + "".join(
            f"<li>{', '.join(f'<code>{_e(c)}</code>' for c in cols)}: {_e(why)}</li>"
            for why, cols in groups.items()) + "</ul>")
    out.append(_modes(rows, base))
    out.append(_videos(doc, folder / "videos" if folder is not None else None))
    out.append(_figures(figures, _legend(legend), list(doc.get("seeds") or [])))
    out.append(_provenance(doc, rows, list(figures)))
    out.append('<h2 id="notes">Notes</h2><ul>' + "".join(f"<li>{_e(n)}</li>" for n in notes()) + "</ul>")
    return out
