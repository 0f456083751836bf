"""Digest of every array of every run of ``reproduce`` and ``reproduce --sensitivity``.

The seam between sensors, estimators and controllers must change nothing that works: this script
writes (``--write``) or checks the SHA-256 of each run's recorded arrays, so a refactor of the
loop can be proven bit for bit.

    .venv/bin/python scripts/reproduce_digest.py --write tests/data/reproduce_digest.json
    .venv/bin/python scripts/reproduce_digest.py --check tests/data/reproduce_digest.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import numpy as np


def _configs():  # type: ignore[no-untyped-def]
    from visionsync.reproduction.reproduce import VARIANTS, study_configs

    out = {}
    for v in ("baseline", *VARIANTS):
        transform = None if v == "baseline" else VARIANTS[v][1]
        for (sid, run), cfg in study_configs(transform).items():
            out[f"{v}/{sid}/{run}"] = cfg
    return out


#: Arrays compared: the physics and the controller's signals (names kept across the refactor).
KEYS = ("t", "qpos", "tau", "theta_hat", "s", "eps", "eps_int", "q_meas", "q_dot_meas", "internal_force")


def digest_of(arrays: dict[str, np.ndarray], rows: int | None = None) -> str:
    """SHA-256 of the compared arrays, each cut to its first ``rows`` samples (None: all)."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        if name.split("/")[-1] not in KEYS:
            continue
        a = np.ascontiguousarray(arrays[name][:rows], dtype=np.float64)
        h.update(name.encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _one(cfg, rows):  # type: ignore[no-untyped-def]
    from visionsync.experiment.runner import run_experiment

    r = run_experiment(cfg)
    n = len(r.arrays["t"]) if rows is None else rows
    return f"{r.status}:{n}:{digest_of(r.arrays, n)}"


def digests(workers: int = 2, ref: dict[str, str] | None = None) -> dict[str, str]:
    """Digest per run; with ``ref``, a diverged run is cut to the reference's sample count (a
    diverged run may since record the tick that stopped it)."""
    cfgs = _configs()
    rows = {k: int(v.split(":")[1]) if v.startswith("diverged") else None for k, v in (ref or {}).items()}
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
        futs = {k: pool.submit(_one, c, rows.get(k)) for k, c in cfgs.items()}
        return {k: f.result() for k, f in futs.items()}


def read_reference(path: str) -> dict[str, str]:
    """The stored digests: run name -> ``status:samples:sha256``."""
    with open(path) as f:
        return dict(json.load(f))


def main() -> int:
    p = argparse.ArgumentParser()
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--write")
    g.add_argument("--check")
    p.add_argument("--workers", type=int, default=2)
    a = p.parse_args()
    ref = read_reference(a.check) if a.check else None
    d = digests(a.workers, ref)
    if a.write:
        from visionsync.atomic import write_text

        write_text(a.write, json.dumps(d, indent=1, sort_keys=True) + "\n")
        print(f"wrote {len(d)} digests to {a.write}")
        return 0
    assert ref is not None
    bad = [k for k in ref if d.get(k) != ref[k]]
    print(f"{len(ref) - len(bad)} of {len(ref)} runs bit for bit")
    for k in bad:
        print(f"  differs: {k}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
