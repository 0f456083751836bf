"""`visionsync bench --sweep`: cases per minute of the local spawn pool on 2 workers against 1, the
same cases side by side in one run (:func:`bench_sweep`). Never in unit tests: machines are shared.
"""

from __future__ import annotations

import math
import os
import resource
import time
from typing import Any

__all__ = ["bench_sweep", "SWEEP_BENCH_CASES"]


#: Case families of the sweep benchmark: name -> spec mapping. ``encoder``: the pot carry on
#: encoders, 5 s at 1 kHz (~0.2 s a case); ``fast``: the pot carry closed through the 60 Hz side
#: camera in the fast sensing mode, fused, on the lumped scene (~1 s a case).
SWEEP_BENCH_CASES: dict[str, dict[str, Any]] = {
    "encoder": {"base": "pot_carry_encoder", "seeds": [0]},
    "fast": {"base": "pot_carry_vision", "seeds": [0],
             "set": {"scene": "pot_carry_vertical", "cameras.0.sensing": "fast", "feedback.kind": "fused"}},
}


def _bench_jobs(kind: str, cases: int) -> list[Any]:
    from visionsync.config import to_dict
    from visionsync.sweep.spec import expand, parse_spec
    from visionsync.sweep.task import CaseJob

    # distinct stable cases of equal cost: one-way link delays 0, 1, 2, ... ms
    spec = parse_spec({**SWEEP_BENCH_CASES[kind], "name": f"bench_{kind}",
                       "grid": {"link.delay": [round(i * 1e-3, 6) for i in range(cases)]}}, "bench")
    return [CaseJob(c.key, to_dict(c.config)) for c in expand(spec)]


def bench_sweep(cases: int = 80, repeats: int = 1, workers: tuple[int, ...] = (1, 2),
                kind: str = "encoder") -> dict[str, Any]:
    """Cases per minute of :class:`~visionsync.sweep.backends.LocalBackend` for each worker count.

    The same jobs run on each pool in turn (repeated ``repeats`` times, alternating, the fastest
    kept). Two rates per pool: end to end (pool start-up included: spawned workers import numpy,
    MuJoCo, SciPy, ... before their first case) and steady (from the moment every worker has
    returned its first case to the last case: what a long sweep sees). Speed-ups are against the
    first worker count. ``cpus_used`` (the workers' CPU time over the wall time) and the load
    average before the run show when other processes took the cores the pool was given; ``tasks``
    and ``largest_batch`` what the pool's batching of short cases made of the jobs.
    """
    from visionsync.sweep.backends import LocalBackend

    jobs = _bench_jobs(kind, cases)
    load = os.getloadavg()[0]
    best: dict[int, dict[str, float]] = {}
    for _ in range(repeats):
        for w in workers:
            be = LocalBackend(w)
            stamps: list[float] = []
            statuses: list[str] = []

            def on_row(
                row: dict[str, Any], stamps: list[float] = stamps, statuses: list[str] = statuses
            ) -> None:
                stamps.append(time.perf_counter())
                statuses.append(row["status"])

            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            be.run(jobs, on_row)  # returns once the pool's workers have exited (their CPU time counted)
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            if any(s != "ok" for s in statuses):
                raise RuntimeError(f"sweep benchmark: {statuses.count('ok')} of {len(jobs)} cases ok")
            total = stamps[-1] - t0
            steady = (len(jobs) - w) / (stamps[-1] - stamps[w - 1]) * 60.0 if len(jobs) > w else math.nan
            cpu = (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime)
            run = {"wall_s": total, "cases_per_min": len(jobs) / total * 60.0, "steady_cases_per_min": steady,
                   "startup_s": stamps[w - 1] - t0, "cpus_used": cpu / (time.perf_counter() - t0),
                   "tasks": len(be.batches), "largest_batch": max(be.batches)}
            if w not in best or run["steady_cases_per_min"] > best[w]["steady_cases_per_min"]:
                best[w] = run
    ref = best[workers[0]]
    return {
        "kind": kind, "cases": len(jobs), "repeats": repeats, "cpus": os.cpu_count(),
        "load_before": load,
        "pools": {str(w): best[w] for w in workers},
        "speedup": {str(w): best[w]["cases_per_min"] / ref["cases_per_min"] for w in workers},
        "steady_speedup": {
            str(w): best[w]["steady_cases_per_min"] / ref["steady_cases_per_min"] for w in workers
        },
    }
