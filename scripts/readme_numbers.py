"""The numbers README.md quotes, written from measured runs, so that none can go stale.

README.md marks each measured passage ``<!-- measured:NAME -->…<!-- /measured:NAME -->``; this
script writes them from ``docs/measured.json`` (the test counts and times, the default
comparison's run counts and time) and ``docs/data/compare_default.json`` (the default comparison's
``compare.json``, whose headline and key numbers README quotes). ``tests/test_readme.py`` checks
that README.md is what this script writes, that the quoted headline is what the code computes
from the stored runs, and (slow) that the test counts are those pytest collects now.

    # after `visionsync compare --out results/compare --allow-stopped` (scripts/compare.sh):
    .venv/bin/python scripts/readme_numbers.py --compare results/compare
    # measure the test lanes (collects both, runs the fast lane in parallel and times it; --full: and
    # the whole suite):
    .venv/bin/python scripts/readme_numbers.py --tests [--full]
    # only rewrite README.md from what is stored (e.g. after a change of the headline's wording):
    .venv/bin/python scripts/readme_numbers.py
    # check, write nothing (exit 1 when README.md differs):
    .venv/bin/python scripts/readme_numbers.py --check
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the checkout's visionsync, installed or not
README = ROOT / "README.md"
MEASURED = ROOT / "docs" / "measured.json"
COMPARE = ROOT / "docs" / "data" / "compare_default.json"
_MARK = re.compile(r"<!-- measured:(?P<name>[a-z_-]+) -->(?P<body>.*?)<!-- /measured:(?P=name) -->", re.S)


# ------------------------------------------------------------------ measuring
def collect_counts() -> dict[str, int]:
    """Tests in the whole suite and in the fast lane (``-m "not slow"``), as pytest collects them."""
    done = subprocess.run([sys.executable, "-m", "pytest", "--co", "-q", "-m", "not slow", "-p",
                           "no:cacheprovider"], cwd=ROOT, capture_output=True, text=True, check=False)
    m = re.search(r"(\d+)/(\d+) tests collected \((\d+) deselected\)", done.stdout)
    if not m:
        raise SystemExit(f"readme_numbers: pytest did not report its collection:\n{done.stdout[-2000:]}")
    return {"collected": int(m.group(2)), "fast": int(m.group(1))}


def time_lane(fast: bool = True) -> dict[str, Any]:
    """Run a lane once as scripts/test.sh does (in parallel: pytest-xdist, a worker per core), the
    fast one (``-m "not slow"``) or the whole suite: its failures, wall time and the mean of the
    1-minute load average sampled every 10 s of it, keyed ``fast_...`` or ``full_...``."""
    key = "fast" if fast else "full"
    with tempfile.TemporaryDirectory() as tmp:
        junit = Path(tmp) / "junit.xml"
        loads = [os.getloadavg()[0]]
        t0 = time.perf_counter()
        lane = ["-m", "not slow"] if fast else []
        run = subprocess.Popen([sys.executable, "-m", "pytest", "-q", "-n", "auto", *lane, "-p",
                                "no:cacheprovider", f"--junitxml={junit}"], cwd=ROOT)
        while run.poll() is None:  # the 1-minute load average every 10 s of the run
            try:
                run.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                loads.append(os.getloadavg()[0])
        wall = time.perf_counter() - t0
        suite = ET.parse(junit).getroot()
        suite = suite if suite.tag == "testsuite" else suite[0]
    load = round(sum(loads) / len(loads), 1)
    return {f"{key}_wall_s": round(wall, 1), f"{key}_load_average": load,
            f"{key}_failures": int(suite.get("failures", 0)) + int(suite.get("errors", 0)),
            f"{key}_skipped": int(suite.get("skipped", 0)), "workers": os.cpu_count() or 1,
            f"{key}_date": time.strftime("%Y-%m-%d")}


def store_compare(folder: Path, measured: dict[str, Any]) -> None:
    """Keep the comparison's ``compare.json`` and its facts (runs, rendered runs, time, load)."""
    doc = json.loads((folder / "compare.json").read_text())
    COMPARE.parent.mkdir(parents=True, exist_ok=True)
    COMPARE.write_text(json.dumps(doc, indent=1) + "\n")
    prov = doc.get("provenance") or {}
    runs = sum(len(r) for r in doc["status"].values())
    cameras = sum(len(r) for c, r in doc["status"].items() if ":" in c)
    measured["compare"] = {"runs": runs, "rendered": cameras if _rendered(doc) else 0,
                           "seeds": len(doc.get("seeds") or [0]), "runs_wall_s": prov.get("runs_wall_s"),
                           "load_average": prov.get("load_average"), "date": str(prov.get("date", ""))[:10],
                           "commit": (doc.get("versions") or {}).get("git_commit"),
                           "report_bytes": (folder / "report.html").stat().st_size,
                           "video": bool(doc.get("videos"))}


def _rendered(doc: dict[str, Any]) -> bool:
    sensors = (doc.get("config") or {}).get("sensors") or []
    return any(s.get("kind") == "camera" and s.get("sensing", "rendered") == "rendered" for s in sensors)


# ------------------------------------------------------------------ what README.md says
def headline_of(doc: dict[str, Any]) -> list[str]:
    """The headline the code computes from the stored comparison's runs."""
    from visionsync.comparison.compare import compare_configs
    from visionsync.comparison.headline import headline
    from visionsync.comparison.rows import counterfactual_rows, document_rows
    from visionsync.config import ExperimentConfig, from_dict

    base = from_dict(ExperimentConfig, doc["config"])
    configs = compare_configs(base, doc["provenance"]["estimators"])
    rows = document_rows(doc, configs)
    return headline(rows, doc.get("skipped"), counterfactual_rows(doc, configs),
                    (doc.get("windows") or {}).get("transient_s"))


def _tests(m: dict[str, Any], doc: dict[str, Any]) -> str:
    t = m.get("tests")
    if t is None:
        return "not measured yet: scripts/readme_numbers.py --tests"
    text = (f"{t['fast']} of the {t['collected']} tests; {t['fast_wall_s']:.0f} s measured on "
            f"{t.get('workers', 1)} workers at load average {t['fast_load_average']:.1f} on "
            f"{t.get('fast_date', t.get('date'))}")
    if "full_wall_s" in t:
        text += (f"; the full suite {t['full_wall_s'] / 60:.1f} min at load average "
                 f"{t['full_load_average']:.1f} on {t['full_date']}")
    return text


def _compare_time(m: dict[str, Any], doc: dict[str, Any]) -> str:
    c = m["compare"]
    seeds = f" × {c['seeds']} seeds" if c["seeds"] > 1 else ""
    return (f"{c['runs_wall_s'] / 60:.1f} min on two cores at load average {c['load_average']:.1f} after the "
            f"install, {c['runs']} runs{seeds}, {c['rendered']} of them rendered; measured {c['date']}")


def _page(m: dict[str, Any], doc: dict[str, Any]) -> str:
    c = m["compare"]
    seeds = f" over {c['seeds']} seeds" if c["seeds"] > 1 else ""
    return f"{c['report_bytes'] / 1e6:.2f} MB{' with its video' if c['video'] else ''}{seeds}"


def _headline(m: dict[str, Any], doc: dict[str, Any]) -> str:
    return "\n" + "\n>\n".join("> " + s for s in headline_of(doc)) + "\n"


def _mm(v: Any) -> str:
    return "—" if v is None else f"{1e3 * v:.3f}" if 1e3 * v < 1 else f"{1e3 * v:.2f}"


def _status(runs: dict[str, Any], run: str) -> str:
    f = runs.get(run, {})
    return "ok" if f.get("status") == "ok" else f"stops at {(f.get('stop') or {}).get('t', 0.0):.2f} s"


def _steady(runs: dict[str, Any], run: str, m: dict[str, Any]) -> str:
    """A finished run's steady RMS sync error (a stopped run's covers part of the window only)."""
    return _mm(m.get("rms_sync_error_steady_m")) if runs.get(run, {}).get("status") == "ok" else "—"


def _table(m: dict[str, Any], doc: dict[str, Any]) -> str:
    rows = ["", "| column | steady RMS sync error, sync / nosync [mm] | transient peak, sync [mm] | "
            "peak internal force, sync [N] | status, sync / nosync |", "|---|---:|---:|---:|---|"]
    from visionsync.comparison.report import number

    for col, runs in doc["status"].items():
        ms = doc["modes"].get(col, {})
        s, n = ms.get("sync", {}), ms.get("nosync", {})
        force = s.get("max_abs_internal_force_N")

        rows.append(f"| `{col}` | {_steady(runs, 'sync', s)} / {_steady(runs, 'nosync', n)} | "
                    f"{_mm(s.get('max_abs_sync_error_transient_m'))} | "
                    f"{'—' if force is None else number(force, 1)} | {_status(runs, 'sync')} / "
                    f"{_status(runs, 'nosync')} |")
    return "\n".join(rows) + "\n"


RENDER: dict[str, Callable[[dict[str, Any], dict[str, Any]], str]] = {
    "tests": _tests, "compare-time": _compare_time, "compare-headline": _headline, "compare-table": _table,
    "compare-page": _page,
}


def render(readme: str, measured: dict[str, Any], doc: dict[str, Any]) -> str:
    """``readme`` with every marked passage written from the measurements."""
    def one(m: re.Match[str]) -> str:
        name = m.group("name")
        if name not in RENDER:
            raise SystemExit(f"readme_numbers: README.md marks {name!r}; known: {', '.join(RENDER)}")
        return f"<!-- measured:{name} -->{RENDER[name](measured, doc)}<!-- /measured:{name} -->"

    return _MARK.sub(one, readme)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="write README.md's measured numbers")
    p.add_argument("--compare", type=Path, help="a compare folder of the default comparison to store")
    p.add_argument("--tests", action="store_true", help="collect the test lanes and time the fast lane")
    p.add_argument("--full", action="store_true", help="with --tests: time the full suite as well")
    p.add_argument("--check", action="store_true", help="write nothing; exit 1 when README.md differs")
    args = p.parse_args(argv)
    measured = json.loads(MEASURED.read_text()) if MEASURED.exists() else {}
    if args.compare is not None:
        store_compare(args.compare, measured)
    if args.tests:
        full = time_lane(fast=False) if args.full else {}
        # a lane not timed now keeps its last measurement (and its date)
        measured["tests"] = measured.get("tests", {}) | collect_counts() | time_lane(fast=True) | full
    doc = json.loads(COMPARE.read_text())
    text = render(README.read_text(), measured, doc)
    if args.check:
        same = text == README.read_text() and doc["headline"] == headline_of(doc)
        print("README.md is what the measurements write" if same
              else "README.md differs from the measurements")
        return 0 if same else 1
    doc["headline"] = headline_of(doc)  # the stored runs in the words of the code of today
    COMPARE.write_text(json.dumps(doc, indent=1) + "\n")
    MEASURED.write_text(json.dumps(measured, indent=1) + "\n")
    README.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
