"""README.md's measured numbers are written by scripts/readme_numbers.py from measured runs, and
stay what they measured: the passages it marks are what the script writes from docs/measured.json
and the stored default comparison, the quoted headline is what the code computes from those runs,
and (slow) the test counts are those pytest collects now."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
import readme_numbers  # noqa: E402


def _stored() -> tuple[str, dict, dict]:
    return (readme_numbers.README.read_text(), json.loads(readme_numbers.MEASURED.read_text()),
            json.loads(readme_numbers.COMPARE.read_text()))


def test_readme_is_what_the_measurements_write() -> None:
    readme, measured, doc = _stored()
    names = re.findall(r"<!-- measured:([a-z_-]+) -->", readme)
    assert sorted(names) == sorted(readme_numbers.RENDER)  # every measured passage marked, once each
    assert readme_numbers.render(readme, measured, doc) == readme, (
        "README.md's measured passages differ from docs/measured.json: run scripts/readme_numbers.py")


def test_the_quoted_headline_is_what_the_stored_runs_give() -> None:
    readme, _, doc = _stored()
    sentences = readme_numbers.headline_of(doc)
    assert sentences == doc["headline"]  # the code of today on the runs measured
    quoted = re.search(r"<!-- measured:compare-headline -->(.*?)<!-- /measured:compare-headline -->", readme,
                       re.S)
    assert quoted is not None
    assert [p.removeprefix("> ") for p in quoted.group(1).strip().split("\n>\n")] == sentences


def test_a_changed_number_is_found() -> None:
    readme, measured, doc = _stored()
    later = measured["compare"]["runs_wall_s"] + 60
    stale = dict(measured, compare=dict(measured["compare"], runs_wall_s=later))
    assert readme_numbers.render(readme, stale, doc) != readme
    col = next(iter(doc["modes"]))
    doc["modes"][col]["sync"]["rms_sync_error_steady_m"] *= 2  # a measured value, moved
    assert readme_numbers.render(readme, measured, doc) != readme


@pytest.mark.slow
def test_the_test_counts_are_those_pytest_collects() -> None:
    _, measured, _ = _stored()
    counts = readme_numbers.collect_counts()
    assert {k: measured["tests"][k] for k in counts} == counts, "run scripts/readme_numbers.py --tests"
