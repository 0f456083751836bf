"""The task every backend runs: one case's config in, one result row out.

The task receives the resolved config as plain data and builds everything itself — the MuJoCo
model, the cameras and their renderers — inside the worker process, so no model, data or GL
context ever crosses a process boundary. ``MUJOCO_GL`` is in the worker's environment before it
imports anything: a spawned process inherits the parent's environment, which
:func:`prepare_environment` completes before the pool starts; a Ray worker gets it from the
job's ``runtime_env``.

Statuses of a row: ``ok``; ``diverged`` (the run stopped: its metrics are over what it recorded);
``error`` (a checked error while building or running the case, e.g. a trajectory the arm cannot
reach with that config); ``failed`` (an unexpected exception, or the worker process died).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any, NamedTuple

__all__ = [
    "CaseJob",
    "run_case",
    "run_batch",
    "failed_row",
    "needs_rendering",
    "prepare_environment",
    "quiet_worker",
    "STATUSES",
]

#: Row statuses, from best to worst.
STATUSES = ("ok", "diverged", "error", "failed")

log = logging.getLogger(__name__)


class CaseJob(NamedTuple):
    """What a worker receives.

    Attributes:
        key: the case's hash.
        config: the resolved config as a TOML mapping (:func:`visionsync.config.to_dict`).
    """

    key: str
    config: dict[str, Any]


def failed_row(key: str, message: str, status: str = "failed", wall_s: float = 0.0) -> dict[str, Any]:
    """The row of a case that produced no metrics."""
    return {"case": key, "status": status, "message": message, "wall_s": wall_s, "metrics": {}}


def run_case(job: CaseJob) -> dict[str, Any]:
    """Run one case; never raises for a case's own fault (its row says what happened).

    Returns:
        ``{"case", "status", "message", "wall_s", "metrics"}`` — metrics by name
        (:func:`visionsync.experiment.store.result_metrics`), plain floats.
    """
    from visionsync.config import ExperimentConfig, from_dict
    from visionsync.errors import VisionSyncError
    from visionsync.experiment.runner import run_experiment
    from visionsync.experiment.store import result_metrics

    t0 = time.perf_counter()
    try:
        cfg = from_dict(ExperimentConfig, job.config)
        result = run_experiment(cfg, progress=False)
        metrics = {k: float(v) for k, v in result_metrics(result).items()}
    except VisionSyncError as exc:
        return failed_row(job.key, str(exc), "error", time.perf_counter() - t0)
    except Exception as exc:  # noqa: BLE001 - a bug in one case must not end the sweep
        log.debug("case %s failed", job.key, exc_info=True)
        return failed_row(job.key, f"{type(exc).__name__}: {exc}", "failed", time.perf_counter() - t0)
    return {
        "case": job.key,
        "status": result.status,
        "message": result.message,
        "wall_s": time.perf_counter() - t0,
        "metrics": metrics,
    }


def run_batch(task: Callable[[CaseJob], dict[str, Any]], jobs: Sequence[CaseJob]) -> list[dict[str, Any]]:
    """Several cases in one task, one row each, in order (short cases share the pool's per-task cost)."""
    return [task(job) for job in jobs]


def quiet_worker() -> None:
    """Worker initializer: a case's warnings (a divergence) go into its row, not onto the terminal."""
    logging.getLogger().addHandler(logging.NullHandler())


def needs_rendering(configs: Iterable[Any]) -> bool:
    """Whether any config renders camera frames (a camera in its ``[[sensors]]``)."""
    return any(c.has_cameras for c in configs)


def prepare_environment(render: bool) -> dict[str, str]:
    """Make the workers' environment complete before any worker starts; returns what it set.

    For a sweep that renders, the offscreen GL backend is chosen here (probed in short child
    processes, never by a context in this process) and exported as ``MUJOCO_GL``, which spawned
    workers inherit and Ray workers receive through the job's environment.
    """
    if not render:
        return {}
    from visionsync.rendering.render import ensure_gl_backend

    return {"MUJOCO_GL": ensure_gl_backend()}


#: Signature of a task (a module-level function, so that it pickles by reference).
Task = Callable[[CaseJob], dict[str, Any]]
