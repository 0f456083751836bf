"""`visionsync bench --reproduce`: ``reproduce`` on the Python loop and on the compiled loop, side by
side in one run, and whether the two give the same numbers.

Each repeat runs ``reproduce --no-figures`` on ``workers`` processes once per hot path, in turn;
the fastest repeat of each is reported. The compiled path's ``summary.json`` numbers are compared
with the Python path's: the largest relative difference must be within the portable reference's
tolerance of a smooth run (``scripts/reproduce_digest.py``: 1e-7; ``--check --hot-path compiled``
checks every array of all 66 runs against ``tests/data/reproduce_reference``). Never in unit tests.
"""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path
from typing import Any

from visionsync.experiment.compiled import available

__all__ = ["bench_reproduce", "SMOOTH_TOLERANCE"]

#: The portable reference's pointwise tolerance of a smooth run (scripts/reproduce_digest.py).
SMOOTH_TOLERANCE = 1e-7


def _numbers(summ: dict[str, Any]) -> dict[str, float]:
    return {f"{sid}/{m}": v["ours"] for sid, s in summ.items() for m, v in s["metrics"].items()}


def _largest_difference(a: dict[str, float], b: dict[str, float]) -> float:
    if a.keys() != b.keys():
        return math.inf
    worst = 0.0
    for k, x in a.items():
        y = b[k]
        if x == y:
            continue
        scale = max(abs(x), abs(y))
        worst = max(worst, abs(x - y) / scale if scale > 0 and math.isfinite(scale) else math.inf)
    return worst


def bench_reproduce(workers: int = 1, repeats: int = 1, figures: bool = False) -> dict[str, Any]:
    """Wall time [s] of ``reproduce`` on each hot path, their ratio and the largest difference."""
    from visionsync.reproduction.reproduce import reproduce

    missing = available()
    paths = ("python",) if missing else ("python", "compiled")
    best: dict[str, float] = {}
    summaries: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(repeats):
            for hp in paths:
                t0 = time.perf_counter()
                summ = reproduce(Path(tmp) / f"{hp}{r}", workers=workers, progress=False, figures=figures,
                                 hot_path=hp)
                best[hp] = min(best.get(hp, math.inf), time.perf_counter() - t0)
                summaries[hp] = summ
    out: dict[str, Any] = {"workers": workers, "repeats": repeats, "figures": figures,
                           "python_s": best["python"], "compiled_missing": missing}
    if "compiled" in best:
        out["compiled_s"] = best["compiled"]
        out["speedup"] = best["python"] / best["compiled"]
        out["largest_relative_difference"] = _largest_difference(
            _numbers(summaries["python"]), _numbers(summaries["compiled"]))
        out["tolerance"] = SMOOTH_TOLERANCE
        out["numbers"] = len(_numbers(summaries["python"]))
    return out
