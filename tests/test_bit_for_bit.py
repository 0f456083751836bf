"""Every run of ``visionsync reproduce`` and ``reproduce --sensitivity`` is bit for bit the stored
digest (``tests/data/reproduce_digest.json``, written before the sensor seam by
``scripts/reproduce_digest.py --write``).

The digest is the SHA-256 of each run's physics and controller arrays (``KEYS`` of the script); a
run that diverges is compared over the samples the reference recorded. About 50 s with two
worker processes, hence ``slow`` (``scripts/test.sh --fast`` leaves it out).
"""

from __future__ import annotations

import importlib
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "tests" / "data" / "reproduce_digest.json"


def _digest_script(monkeypatch: pytest.MonkeyPatch) -> ModuleType:
    # On sys.path rather than loaded from its file: the worker processes (spawned) import the
    # module by name to unpickle their task, and a spawned child inherits the parent's sys.path.
    monkeypatch.syspath_prepend(str(ROOT / "scripts"))
    return importlib.import_module("reproduce_digest")


@pytest.mark.slow
def test_every_reproduce_and_sensitivity_run_is_bit_for_bit(monkeypatch: pytest.MonkeyPatch) -> None:
    script = _digest_script(monkeypatch)
    ref = script.read_reference(str(REFERENCE))
    now = script.digests(workers=2, ref=ref)
    assert sorted(now) == sorted(ref), "the set of runs changed: rewrite the reference on purpose"
    differ = [k for k in ref if now[k] != ref[k]]
    assert not differ, f"{len(differ)} of {len(ref)} runs differ from the digest: {', '.join(differ)}"
