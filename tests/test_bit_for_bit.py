"""Every run of ``visionsync reproduce`` and ``reproduce --sensitivity`` against the portable
reference (``tests/data/reproduce_reference.json`` and ``.npz``, written by
``scripts/reproduce_digest.py --write``; docs/reproduction.md, "A portable reference").

Every run here is on the reference loop (``timing.hot_path = "python"``); the compiled loop is
held to the same digests by ``tests/test_compiled.py``. Two comparisons, and the test report says
which one was made (``-ra`` prints the skip reason):

- in the environment that wrote the reference (the same Python, every installed version, the same
  processor), every run is bit for bit the stored SHA-256 of its physics and controller arrays;
- anywhere else, every run within its class's relative tolerances (``TOLERANCES`` of the script:
  sample by sample for a smooth run; the state sample by sample and every array's RMS for a run
  through the encoder's quantizer), derived from how far the runs move across library releases
  and processors; the log says how many were bit for bit anyway.

A change that moves a number beyond the tolerance fails in both. The 66 runs take about 2.5 min
with two worker processes, once for the module, hence ``slow``.
"""

from __future__ import annotations

import dataclasses as dc
import importlib
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = str(ROOT / "tests" / "data" / "reproduce_reference")


def _script() -> ModuleType:
    # On sys.path rather than loaded from its file: the worker processes (spawned) import the
    # module by name to unpickle their task, and a spawned child inherits the parent's sys.path.
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(ROOT / "scripts"))
        return importlib.import_module("reproduce_digest")


@pytest.fixture(scope="module")
def reference() -> tuple[ModuleType, dict[str, Any], dict[str, np.ndarray]]:
    script = _script()
    record, arrays = script.read_reference(REFERENCE)
    return script, record, arrays


@pytest.fixture(scope="module")
def comparison(reference: tuple[ModuleType, dict[str, Any], dict[str, np.ndarray]]) -> dict[str, Any]:
    script, record, arrays = reference
    now = script.runs(workers=2, ref=record["runs"], hot_path="python")  # the reference loop
    assert sorted(now) == sorted(record["runs"]), "the set of runs changed: rewrite the reference on purpose"
    return {"result": script.compare(record, arrays, now),
            "differences": script.environment_differences(record["environment"], script.environment())}


@pytest.mark.slow
def test_bit_for_bit_in_the_reference_environment(comparison: dict[str, Any]) -> None:
    if comparison["differences"]:
        shown = "; ".join(comparison["differences"][:4])
        more = len(comparison["differences"]) - 4
        pytest.skip("not the reference's environment, so the tolerance is checked instead: " + shown
                    + (f" (and {more} more)" if more > 0 else ""))
    differ = [k for k, (same, _, what) in comparison["result"].items() if not same]
    assert not differ, (f"{len(differ)} of {len(comparison['result'])} runs differ in the reference's own "
                        f"environment: " + ", ".join(f"{k} ({comparison['result'][k][2]})" for k in differ))


@pytest.mark.slow
def test_every_run_within_the_portable_tolerance(
    reference: tuple[ModuleType, dict[str, Any], dict[str, np.ndarray]], comparison: dict[str, Any]
) -> None:
    result = comparison["result"]
    beyond = sorted((k for k, v in result.items() if not v[1] <= 1.0), key=lambda k: -result[k][1])
    assert not beyond, (f"{len(beyond)} of {len(result)} runs move beyond their tolerance: "
                        + ", ".join(f"{k} ({result[k][2]})" for k in beyond[:8]))
    same = sum(v[0] for v in result.values())
    worst = max(result, key=lambda k: result[k][1])
    # What was compared, in the test log (pytest -rP): bit-for-bit count and the largest deviation.
    print(f"{same} of {len(result)} runs bit for bit; closest to its tolerance: {worst} ({result[worst][2]})")


@pytest.mark.slow
@pytest.mark.parametrize(("run", "change", "beyond"), [
    ("baseline/pot_carry/sync", 1e-6, 5.0),  # measured 10.3x its tolerance
    ("encoder/pot_carry/sync", 1e-2, 1.5),  # measured 2.7x: the quantizer hides a smaller change
])
def test_a_change_beyond_the_tolerance_fails(
    reference: tuple[ModuleType, dict[str, Any], dict[str, np.ndarray]],
    run: str,
    change: float,
    beyond: float,
) -> None:
    """The tolerance is not vacuous: the case study with Λ larger by ``change`` moves beyond it."""
    script, record, arrays = reference
    cfg = script._configs("python")[run]
    ctrl = cfg.controller
    nudged = dc.replace(cfg, controller=dc.replace(ctrl, lam=tuple(v * (1 + change) for v in ctrl.lam)))
    digest, kept = script._one(nudged, None)
    moved = script.compare({**record, "runs": {run: record["runs"][run]}}, arrays, {run: (digest, kept)})[run]
    assert not moved[0]
    assert moved[1] > beyond, moved


@pytest.mark.slow
def test_another_processor_moves_runs_within_the_tolerance() -> None:
    """glibc's libm without its FMA variants, as a processor without FMA runs it
    (``GLIBC_TUNABLES``): the runs that move most off the reference's processor are no longer bit
    for bit (the processor matters), and still within their tolerance."""
    import subprocess
    import sys

    runs = ["horizontal/dual_arm/sync", "encoder/dual_arm/sync", "coupled_pot/pot_carry/sync"]
    code = (
        "import sys, json; sys.path.insert(0, sys.argv[1]); import reproduce_digest as r\n"
        "rec, arr = r.read_reference(sys.argv[2]); cfgs = r._configs('python')\n"
        "now = {k: r._one(cfgs[k], None) for k in sys.argv[3:]}\n"
        "res = r.compare({**rec, 'runs': {k: rec['runs'][k] for k in now}}, arr, now)\n"
        "print(json.dumps({k: [v[0], v[1], v[2]] for k, v in res.items()}))\n"
    )
    env = {**__import__("os").environ, "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA"}
    done = subprocess.run([sys.executable, "-c", code, str(ROOT / "scripts"), REFERENCE, *runs],
                          capture_output=True, text=True, env=env, check=True, timeout=600)
    result = __import__("json").loads(done.stdout.strip().splitlines()[-1])
    assert [result[k][0] for k in runs] == [False] * len(runs), result
    assert all(result[k][1] <= 1.0 for k in runs), result
    # the measurement behind the tolerance (docs/reproduction.md): it holds a margin of at least 3
    assert max(result[k][1] for k in runs) < 1 / 3, result
