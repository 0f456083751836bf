"""``report.html`` as a person sees it: rendered by headless Chromium at 1024 and 1400 px.

A script added to a copy of the page measures, once everything has loaded, what a reader would
meet: an element sticking out of the window outside the table boxes (which scroll on their own),
an image that did not load, a video without a playable duration, and the headline's first words.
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

from visionsync.config import replace_config
from visionsync.experiment.compare import CompareResult, compare_configs, run_compare
from visionsync.experiment.compare_rows import best_row, document_rows
from visionsync.experiment.headline import display_names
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
  const box = document.querySelector('.scroll');
  out.table = {clientWidth: box.clientWidth, scrollWidth: box.scrollWidth};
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


@pytest.fixture(scope="module")
def compared(tmp_path_factory: pytest.TempPathFactory, gl: str) -> CompareResult:
    """A short comparison of the default preset (1.5 s, fast sensing) with the default video."""
    base = load_preset("pot_carry_vision")
    base = replace_config(base, duration=1.5, cameras=(dc.replace(base.cameras[0], sensing="fast"),))
    return run_compare(base, tmp_path_factory.mktemp("browser") / "cmp", workers=2, video=True)


@pytest.mark.parametrize("width", [1024, 1400])
def test_the_page_in_a_browser(compared: CompareResult, tmp_path: Path, width: int) -> None:
    seen = probe(compared.path / "report.html", width, tmp_path)
    assert seen["overflow"] == [] and seen["scrollWidth"] <= seen["viewport"], seen["overflow"]
    figures = sorted(p.stem for p in (compared.path / "figures").glob("*.png"))
    assert len(seen["images"]) == len(figures) >= 8
    assert all(w == 1350 for _, w in seen["images"]), seen["images"]  # loaded, at 150 dpi
    assert len(seen["videos"]) == 1
    video = seen["videos"][0]
    assert video["error"] is None and video["duration"] > 1.0 and video["poster"] > 0
    doc = compared.document
    base = load_preset("pot_carry_vision")
    base = replace_config(base, duration=1.5, cameras=(dc.replace(base.cameras[0], sensing="fast"),))
    rows = document_rows(doc, compare_configs(base))
    best = best_row(rows)
    assert best is not None
    name = display_names(rows)[best.column]
    assert seen["headline"].startswith(f"{name} holds the pot best with synchronization")
    assert video["duration"] == pytest.approx(doc["videos"][0]["duration_s"], abs=0.05)
