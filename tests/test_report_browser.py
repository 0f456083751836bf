"""``report.html`` as a person sees it: rendered by headless Chromium at 1024 and 1400 px.

A script added to a copy of the page measures, once everything has loaded, what a reader would
meet: an element sticking out of the window outside the table boxes (which scroll on their own),
a key table that needs scrolling sideways, text whose contrast against what is behind it is under
4.5:1 (WCAG AA), an image that did not load or says nothing in its alt text, a contents link to
nowhere, a video without a playable duration, and the headline's first words.
``scripts/test.sh`` installs Debian's ``chromium`` for the full suite; without it the test is
skipped with the reason.
"""

from __future__ import annotations

import dataclasses as dc
import json
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

from visionsync.comparison.compare import CompareResult, compare_configs, run_compare
from visionsync.comparison.rows import best_row, document_rows
from visionsync.config import replace_config
from visionsync.presets import load_preset

CHROMIUM = next((p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p), None)

pytestmark = [
    pytest.mark.slow,
    pytest.mark.render,
    pytest.mark.skipif(CHROMIUM is None, reason="no Chromium (scripts/test.sh installs Debian's chromium "
                       "for the full suite: apt-get install chromium)"),
]

#: Runs once the page has loaded: measures it and writes the result into the page as JSON.
_PROBE = """<script>
window.addEventListener('load', async () => {
  const out = {viewport: document.documentElement.clientWidth,
               scrollWidth: document.documentElement.scrollWidth, overflow: []};
  for (const el of document.querySelectorAll('body *')) {
    if (el.parentElement && el.parentElement.closest('.scroll')) continue;  // the box scrolls itself
    const r = el.getBoundingClientRect();
    if (r.width > 0 && (r.right > out.viewport + 0.5 || r.left < -0.5))
      out.overflow.push(`${el.tagName}.${el.className} ${Math.round(r.left)}..${Math.round(r.right)}`);
  }
  const imgs = [...document.images];
  await Promise.all(imgs.map(i => i.complete ? 0 : new Promise(r => { i.onload = i.onerror = r; })));
  out.images = imgs.map(i => [i.alt, i.naturalWidth]);
  out.videos = [];
  for (const v of document.querySelectorAll('video')) {
    if (v.readyState < 1) await new Promise(r => {
      v.addEventListener('loadedmetadata', r); v.addEventListener('error', r); setTimeout(r, 15000); });
    out.videos.push({duration: v.duration, error: v.error ? v.error.code : null, poster: v.poster.length});
  }
  out.headline = document.querySelector('#headline').innerText;
  const box = document.querySelector('table.runs').parentElement;
  out.table = {clientWidth: box.clientWidth, scrollWidth: box.scrollWidth};
  const rgb = c => c.match(/[0-9.]+/g).map(Number);
  const lum = c => { const v = c.slice(0, 3).map(x => { x /= 255;
    return x <= 0.04045 ? x / 12.92 : Math.pow((x + 0.055) / 1.055, 2.4); });
    return 0.2126 * v[0] + 0.7152 * v[1] + 0.0722 * v[2]; };
  const behind = el => { for (let e = el; e; e = e.parentElement) {
    const c = rgb(getComputedStyle(e).backgroundColor); if (c.length < 4 || c[3] > 0) return c; }
    return [255, 255, 255]; };
  out.contrast = [];
  for (const el of document.querySelectorAll('body *')) {
    if (el.closest('svg, video, pre, details:not([open]) > :not(summary)')) continue;
    const own = [...el.childNodes].some(n => n.nodeType === 3 && n.textContent.trim());
    if (!own || !el.getClientRects().length) continue;
    const fg = rgb(getComputedStyle(el).color), bg = behind(el);
    const a = fg.length > 3 ? fg[3] : 1, mix = fg.slice(0, 3).map((x, i) => a * x + (1 - a) * bg[i]);
    const [l1, l2] = [lum(mix), lum(bg)].sort((x, y) => y - x);
    const ratio = (l1 + 0.05) / (l2 + 0.05);
    if (ratio < 4.5) out.contrast.push(`${el.tagName}.${el.className} ${ratio.toFixed(2)}`);
  }
  out.toc = [...document.querySelectorAll('nav.toc a')].map(a => [a.getAttribute('href'),
    !!document.querySelector(a.getAttribute('href'))]);
  const pre = document.createElement('pre');
  pre.id = 'visionsync-probe';
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>"""


def probe(page: Path, width: int, tmp: Path) -> dict[str, Any]:
    """The probe's measurements of ``page`` in a ``width`` px wide window."""
    copy = page.with_name(f".probe-{width}.html")
    copy.write_text(page.read_text().replace("</body>", _PROBE + "</body>"))
    try:
        done = subprocess.run(
            [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
             f"--user-data-dir={tmp / f'chromium-{width}'}", f"--window-size={width},900",
             "--virtual-time-budget=30000", "--dump-dom", copy.as_uri()],
            capture_output=True, text=True, timeout=180, check=False)
    finally:
        copy.unlink()
    m = re.search(r'<pre id="visionsync-probe">(.*?)</pre>', done.stdout, re.S)
    assert m, f"the probe did not report (rc {done.returncode}): {done.stderr[-2000:]}"
    return dict(json.loads(m.group(1).replace("&lt;", "<").replace("&gt;", ">").replace("&amp;", "&")))


def _base() -> Any:
    base = load_preset("pot_carry_vision")
    return replace_config(base, duration=1.5, cameras=(dc.replace(base.cameras[0], sensing="fast"),))


@pytest.fixture(scope="module")
def compared(tmp_path_factory: pytest.TempPathFactory, gl: str) -> CompareResult:
    """A short comparison of the default preset (1.5 s, fast sensing, two seeds) with the video the
    command makes by default."""
    return run_compare(_base(), tmp_path_factory.mktemp("browser") / "cmp", workers=2, video="default",
                       seeds=2)


@pytest.mark.parametrize("width", [1024, 1400])
def test_the_page_in_a_browser(compared: CompareResult, tmp_path: Path, width: int) -> None:
    page = compared.path / "report.html"
    assert page.stat().st_size <= 1.5e6  # with its video, every figure embedded
    seen = probe(page, width, tmp_path)
    assert seen["overflow"] == [] and seen["scrollWidth"] <= seen["viewport"], seen["overflow"]
    assert seen["table"]["scrollWidth"] <= seen["table"]["clientWidth"], seen["table"]  # every run, no scroll
    assert seen["contrast"] == []
    assert seen["toc"] and all(ok for _, ok in seen["toc"]), seen["toc"]
    figures = sorted(p.stem for p in (compared.path / "figures").glob("*.png"))
    assert len(seen["images"]) == len(figures) >= 9
    assert all(w == 1350 for _, w in seen["images"]), seen["images"]  # loaded, at 150 dpi
    alts = [alt for alt, _ in seen["images"]]
    assert all(alt.startswith("Line chart of ") and " runs" in alt for alt in alts), alts  # what each shows
    assert len(seen["videos"]) == 1
    video = seen["videos"][0]
    assert video["error"] is None and video["duration"] > 1.0 and video["poster"] > 0
    doc = compared.document
    rows = document_rows(doc, compare_configs(_base()))
    best = best_row(rows)
    assert best is not None
    assert seen["headline"].startswith("Ranked by the RMS synchronization error after the start-up transient")
    assert doc["headline"][1] in seen["headline"]  # the winner, or the tie, second
    assert video["duration"] == pytest.approx(doc["videos"][0]["duration_s"], abs=0.05)
