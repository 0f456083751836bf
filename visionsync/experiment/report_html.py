"""``report.html``: the comparison as a result page, one self-contained file.

Top to bottom: the headline (the result in words, :mod:`~visionsync.experiment.headline`), the
key metrics (:data:`~visionsync.experiment.report.KEY`; the table scrolls in its own box with the
metric column fixed, so the page fits a 1024 px window), every metric behind a ``<details>``, the
runs that stopped with their causes, the camera points lost, what each mode is, the video with
its poster frame, the figures, and the provenance (command line, date, versions and commit, wall
time per run, links to the folder's files). Figures, videos and posters are embedded as data
URIs: nothing is fetched; the links point at the files beside the page.
"""

from __future__ import annotations

import base64
import html
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from visionsync.config import ExperimentConfig, dumps_config
from visionsync.experiment.compare_modes import mode_lines
from visionsync.experiment.compare_rows import RunRow, columns_of
from visionsync.experiment.headline import display_names, headline, stop_cause, what_stopped
from visionsync.experiment.report import (
    KEY,
    KEY_NOTES,
    Cell,
    Metric,
    all_metrics,
    lost_lines,
    notes,
    ordered,
    sync_gain,
    table_cells,
)

__all__ = ["html_report", "EMBED_VIDEO_BYTES"]

#: Largest video embedded in ``report.html`` (a larger one is linked) [bytes].
EMBED_VIDEO_BYTES = 8 * 1024 * 1024

_CSS = """
*, *::before, *::after { box-sizing: border-box; }
body { margin: 0; font-family: system-ui, -apple-system, "Segoe UI", sans-serif; color: #1f2328;
       line-height: 1.45; background: #fff; }
main { max-width: 1180px; margin: 0 auto; padding: 1.2rem 1.6rem 3rem; }
h1 { font-size: 1.6rem; margin: 0.2rem 0 0.2rem; }
h2 { font-size: 1.2rem; margin: 2rem 0 0.6rem; border-bottom: 1px solid #d8dee4; padding-bottom: 0.2rem; }
p, li, dd { overflow-wrap: anywhere; }
.meta { color: #57606a; margin: 0 0 0.8rem; font-size: 0.92rem; }
.headline { background: #f6f8fa; border-left: 4px solid #0969da; padding: 0.6rem 1rem; margin: 0.8rem 0; }
.headline p { margin: 0.45rem 0; }
.headline p:first-child { font-size: 1.12rem; font-weight: 600; }
.scroll { overflow-x: auto; max-width: 100%; border: 1px solid #d8dee4; margin: 0.6rem 0; }
table { border-collapse: separate; border-spacing: 0; font-size: 0.86rem; }
th, td { border-right: 1px solid #e1e4e8; border-bottom: 1px solid #e1e4e8; padding: 0.28rem 0.45rem; }
thead th { background: #eef1f4; text-align: center; }
table.metrics th.label { position: sticky; left: 0; z-index: 1; background: #fff; text-align: left;
                         font-weight: 500; min-width: 9.5rem; max-width: 15rem; white-space: normal;
                         box-shadow: 2px 0 0 #d8dee4; }
table.metrics thead th.label { background: #eef1f4; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
td.stopped { color: #8c959f; background: #f4f5f7; }
td.stopped.text { font-size: 0.78rem; white-space: normal; min-width: 4.8rem; text-align: center; }
td.best { font-weight: 700; color: #116329; background: #eaf7ee; }
td.ok { color: #116329; text-align: center; }
td.bad { color: #a40e26; text-align: center; font-weight: 600; white-space: normal; font-size: 0.8rem; }
td.gain { text-align: center; }
th.stopped { color: #a40e26; }
.key { font-size: 0.85rem; color: #57606a; }
dl.modes dt { font-weight: 700; margin-top: 0.6rem; }
dl.modes dd { margin: 0.1rem 0 0 1.2rem; }
dl.modes .diff { color: #57606a; font-size: 0.85rem; }
code { font-size: 0.86em; background: #f6f8fa; padding: 0 0.2em; border-radius: 3px;
       overflow-wrap: anywhere; }
figure { margin: 1.2rem 0; }
figure img, video { max-width: 100%; height: auto; border: 1px solid #d8dee4; display: block; }
figcaption { font-size: 0.88rem; color: #444c56; margin-top: 0.3rem; max-width: 60rem; }
ul.stops li { margin: 0.35rem 0; }
.recorded { color: #57606a; font-size: 0.85rem; }
table.facts th { text-align: left; background: #f6f8fa; vertical-align: top; white-space: nowrap; }
table.facts td { white-space: normal; }
pre { background: #f6f8fa; padding: 0.8rem; overflow-x: auto; font-size: 0.8rem; }
details > summary { cursor: pointer; font-weight: 600; margin: 0.6rem 0; }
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


def _head_rows(rows: Sequence[RunRow], extra: bool) -> str:
    several = len({r.estimator for r in rows if r.estimator}) > 1
    cols = columns_of(rows)
    span = {c: sum(1 for r in rows if r.column == c) for c in cols}
    n_head = 3 if several else 2
    out = [f'<tr><th class="label" rowspan="{n_head}">metric</th>'
           + "".join(f'<th colspan="{span[c]}">{_e(c.partition(":")[0])}</th>' for c in cols)
           + (f'<th rowspan="{n_head}">compare.json (SI)</th>' if extra else "") + "</tr>"]
    if several:
        out.append("<tr>" + "".join(f'<th colspan="{span[c]}">{_e(c.partition(":")[2] or "—")}</th>'
                                    for c in cols) + "</tr>")
    out.append("<tr>" + "".join(
        f'<th class="{"" if r.finished else "stopped"}">{r.run}</th>' for r in rows) + "</tr>")
    return "<thead>" + "".join(out) + "</thead>"


def _td(c: Cell) -> str:
    cls = ["num" if c.numeric else "text"]
    if c.stopped:
        cls.append("stopped")
    if c.best:
        cls.append("best")
    mark = " ★" if c.best else ""
    text = _e(c.text).replace(" s", "&nbsp;s")  # "stopped at 0.17 s" breaks before the time, not in it
    return f'<td class="{" ".join(cls)}">{text}{mark}</td>'


def _table(metrics: Sequence[Metric], rows: Sequence[RunRow], key: bool) -> str:
    rows = ordered(rows)
    parts = ['<div class="scroll"><table class="metrics">', _head_rows(rows, extra=not key), "<tbody>"]
    parts.append('<tr><th class="label">status</th>' + "".join(
        '<td class="ok">finished</td>' if r.finished else
        f'<td class="bad">{_e(r.status)} at {r.stopped_at or 0.0:.2f} s</td>' for r in rows)
        + ("<td><code>status</code></td>" if not key else "") + "</tr>")
    for m, cells in table_cells(metrics, rows):
        parts.append(f'<tr><th class="label">{_e(m.heading())}</th>' + "".join(_td(c) for c in cells)
                     + (f"<td><code>{_e(m.name)}</code></td>" if not key else "") + "</tr>")
    if key:
        gains = sync_gain(rows)
        parts.append('<tr><th class="label">what synchronization buys: max sync error, nosync / sync</th>'
                     + "".join(f'<td class="gain" colspan="{sum(1 for r in rows if r.column == c)}">'
                               f"{_e(gains[c])}</td>" for c in columns_of(rows)) + "</tr>")
    parts.append("</tbody></table></div>")
    return "".join(parts)


def _stops(rows: Sequence[RunRow], names: Sequence[str]) -> str:
    shown = display_names(rows)
    items = []
    for r in ordered(rows):
        if r.finished:
            continue
        at = r.stopped_at
        items.append(f"<li><b>{_e(shown[r.column])} {_e(r.run)}</b> stopped at {at or 0.0:.2f} s "
                     f"({_e(what_stopped(r))}): {_bold_names(stop_cause(r, rows), names)}. "
                     f'<span class="recorded">Recorded: {_e(r.message)}</span></li>')
    if not items:
        return ""
    return '<h2 id="stops">Runs that stopped</h2><ul class="stops">' + "".join(items) + "</ul>"


def _modes(rows: Sequence[RunRow], base: ExperimentConfig) -> str:
    parts = ['<h2 id="modes">What each mode is</h2>',
             f"<p>Every mode runs the same task ({_e(base.name)}, scene <code>{_e(base.scene)}</code>, "
             f"{base.duration:g} s, seed {base.seed}) twice: with synchronization (<em>sync</em>, the base "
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
    if not videos:
        return ""
    parts = ['<h2 id="video">Video</h2>']
    for v in videos:
        if not v.get("file"):
            parts.append(f"<p>{_e(v.get('caption', ''))}</p>")
            continue
        path = (folder / v["file"]) if folder is not None else None
        rel = f"videos/{v['file']}"
        poster = ""
        if path is not None and v.get("poster") and (folder / v["poster"]).exists():
            poster = f' poster="data:image/png;base64,{_b64((folder / v["poster"]).read_bytes())}"'
        if path is not None and path.exists() and path.stat().st_size <= EMBED_VIDEO_BYTES:
            src = f"data:video/mp4;base64,{_b64(path.read_bytes())}"
            where = f'(<a href="{_e(rel)}">{_e(rel)}</a>)'
        else:
            src = rel
            size = f", {path.stat().st_size / 1e6:.1f} MB" if path is not None and path.exists() else ""
            where = f'(<a href="{_e(rel)}">{_e(rel)}</a>{size}, beside this page)'
        parts.append(f'<figure><video controls muted playsinline preload="metadata"{poster} '
                     f'width="{v.get("width", 640)}" height="{v.get("height", 480)}" src="{_e(src)}"></video>'
                     f"<figcaption>{_e(v.get('caption', ''))} {where}</figcaption></figure>")
    return "".join(parts)


def _figures(figures: Mapping[str, tuple[bytes, str, str]]) -> str:
    if not figures:
        return ""
    parts = ['<h2 id="figures">Figures</h2>']
    for stem, (png, title, caption) in figures.items():
        parts.append(f'<figure id="fig-{_e(stem)}"><img alt="{_e(title)}" src="data:image/png;base64,'
                     f'{_b64(png)}"><figcaption><b>{_e(title)}.</b> {_e(caption)} '
                     f'<a href="figures/{_e(stem)}.png">figures/{_e(stem)}.png</a></figcaption></figure>')
    return "".join(parts)


def _provenance(doc: Mapping[str, Any], rows: Sequence[RunRow], figures: Sequence[str]) -> str:
    prov, ver = doc.get("provenance") or {}, doc.get("versions") or {}
    command = prov.get("command")
    commit = ver.get("git_commit")
    dirty = " (with uncommitted changes)" if ver.get("git_dirty") else ""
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
    facts = [
        ("command", f"<code>{_e(' '.join(command))}</code>" if command else "(not recorded)"),
        ("date", _e(prov.get("date", "(not recorded)"))),
        ("visionsync", f"{_e(ver.get('visionsync', '?'))}, {commit_text}"),
        ("libraries", libs),
        ("runs", f"{len(rows)} runs on {prov.get('workers', '?')} worker process(es), "
                 f"{float(prov.get('runs_wall_s', 0.0)):.1f} s wall time"),
        ("files", " · ".join(files)),
    ]
    return ('<h2 id="provenance">Provenance</h2><div class="scroll"><table class="facts">'
            + "".join(f"<tr><th>{k}</th><td>{v}</td></tr>" for k, v in facts)
            + '</table></div><p class="key">Wall time per run:</p><div class="scroll"><table class="facts">'
            + walls + "</table></div>")


def _stem(r: RunRow) -> str:
    return f"{r.column.replace(':', '-')}_{r.run}"


def html_report(doc: Mapping[str, Any], rows: Sequence[RunRow], base: ExperimentConfig,
                figures: Mapping[str, tuple[bytes, str, str]] | None = None, folder: Path | None = None
                ) -> str:
    """``report.html``: one file that opens in a browser, with nothing to fetch.

    Args:
        doc: the ``compare.json`` mapping (its ``headline``, ``videos`` and ``provenance``).
        rows: the comparison's rows.
        base: the base config.
        figures: by file stem: (PNG bytes, title, caption); embedded.
        folder: the compare folder, where the videos and posters of ``doc["videos"]`` are read
            (``videos/``); a video up to :data:`EMBED_VIDEO_BYTES` is embedded, a larger one linked.
    """
    figures = figures or {}
    names = list(display_names(rows).values()) + columns_of(rows)
    sentences = doc.get("headline") or headline(rows, doc.get("skipped"))
    prov, ver = doc.get("provenance") or {}, doc.get("versions") or {}
    commit = ver.get("git_commit")
    meta = (f"Scene <code>{_e(base.scene)}</code> · {base.duration:g} s · seed {base.seed} · "
            f"{len(rows)} runs · {_e(str(prov.get('date', ''))[:10])} · "
            f"visionsync {_e(ver.get('visionsync', '?'))}"
            + (f" ({_e(commit[:10])})" if commit else ""))
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             '<meta name="viewport" content="width=device-width, initial-scale=1">',
             f"<title>visionsync compare: {_e(base.name)}</title><style>{_CSS}</style></head><body><main>",
             f"<header><h1>Feedback comparison: {_e(base.name)}</h1><p class=\"meta\">{meta}</p></header>",
             '<section class="headline" id="headline">' + "".join(
                 f"<p>{_bold_names(s, names)}</p>" for s in sentences) + "</section>",
             '<h2 id="key">Key metrics</h2>', _table(KEY, rows, key=True),
             '<p class="key">★ the best of the finished runs of real feedback (<code>ideal</code>, the '
             "true state, is the reference and never marked). Grey: the run stopped; its largest values "
             "are those up to the stop, and a metric that needs the whole run reads \"stopped at\". "
             "—: does not apply (no camera in the loop).</p>",
             '<ul class="key">' + "".join(f"<li>{_e(n)}</li>" for n in KEY_NOTES) + "</ul>"]
    metrics = all_metrics(base, rows)
    parts.append(f"<details><summary>All metrics ({len(metrics)} rows, with their compare.json names)"
                 f"</summary>{_table(metrics, rows, key=False)}</details>")
    parts.append(_stops(rows, names))
    lost = lost_lines(rows)
    if lost:
        parts.append('<h2 id="lost">Camera points lost</h2><ul>' + "".join(f"<li>{_e(s)}</li>" for s in lost)
                     + "</ul>")
    if doc.get("skipped"):
        groups: dict[str, list[str]] = {}
        for col, why in doc["skipped"].items():
            groups.setdefault(why, []).append(col)
        parts.append('<h2 id="skipped">Skipped modes</h2><ul>' + "".join(
            f"<li>{', '.join(f'<code>{_e(c)}</code>' for c in cols)}: {_e(why)}</li>"
            for why, cols in groups.items()) + "</ul>")
    parts.append(_modes(rows, base))
    parts.append(_videos(doc, folder / "videos" if folder is not None else None))
    parts.append(_figures(figures))
    parts.append(_provenance(doc, rows, list(figures)))
    parts.append('<h2 id="notes">Notes</h2><ul>' + "".join(f"<li>{_e(n)}</li>" for n in notes()) + "</ul>")
    parts.append(f"<details><summary>Base config</summary><pre>{_e(dumps_config(base))}</pre></details>")
    parts.append("</main></body></html>")
    return "\n".join(p for p in parts if p) + "\n"
