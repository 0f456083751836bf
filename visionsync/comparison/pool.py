"""The comparison's runs in worker processes: each run's outcome, a report per finished run, and
one summary of what the workers would otherwise repeat per run.

A worker logs warnings and errors in the parent's format (errors only under ``--quiet``; everything
under ``--verbose``), not the INFO lines every run of a comparison would repeat (which loop took
it, the GL renderer, the camera model, the base pose the camera measured): what they say is kept
in each :class:`RunOutcome` (``hot_path``, ``gl_renderer``) and the run's facts, and said once by
:func:`loop_summary`.
:func:`run_configs` calls ``on_done`` in the parent as each run finishes, in the order they
finish (the command prints a progress line, or moves a bar).
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import as_completed
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from visionsync.config import ExperimentConfig
from visionsync.errors import ConfigError, VisionSyncError, WriteError
from visionsync.experiment.runner import RunResult, run_experiment
from visionsync.experiment.stops import Stop
from visionsync.signals import worker_pool

__all__ = ["RunOutcome", "Done", "run_configs", "loop_summary", "REPEATED_LOGGERS", "quiet_repeats"]

log = logging.getLogger("visionsync.comparison.compare")

#: Loggers whose INFO lines every run of a comparison repeats (the loop a run takes, the GL
#: renderer of each worker, each camera's model and measured base pose; OpenGL's own): raised to
#: WARNING while the comparison runs (unless the log is at DEBUG), said once instead.
REPEATED_LOGGERS = ("visionsync", "OpenGL")
_LOG_FORMAT = "%(levelname)s %(name)s: %(message)s"


@dataclass
class RunOutcome:
    """One run of the comparison.

    Attributes:
        result: the run (None when it raised before recording anything).
        status: ``"ok"``, ``"diverged"`` (stopped, what it recorded is kept) or ``"error"`` (a
            checked error while building or running).
        message: the cause and time of a stop, or the error.
        wall_s: wall time of the run [s].
        stop: the stop's record (None: it finished, or raised an error).
        hot_path: the loop that ran it and, for the Python loop, why.
        gl_renderer: the worker's ``GL_RENDERER`` ("" where nothing rendered).
    """

    result: RunResult | None
    status: str
    message: str
    wall_s: float
    stop: Stop | None = None
    hot_path: tuple[str, str | None] = ("python", None)
    gl_renderer: str = ""


@dataclass(frozen=True)
class Done:
    """A run that finished: the ``index``-th of ``total`` (1-based), its key and outcome."""

    index: int
    total: int
    key: Any
    outcome: RunOutcome


def _gl_renderer() -> str:
    from visionsync.rendering.render import gl_info

    info = gl_info()
    return f"{info['gl_renderer']} ({info['backend']})" if info.get("gl_renderer") else ""


def _outcome(result: RunResult, t0: float) -> RunOutcome:
    return RunOutcome(result, result.status, result.message, time.perf_counter() - t0, result.stop,
                      result.hot_path, _gl_renderer())


def run_one(cfg: ExperimentConfig) -> RunOutcome:
    """Run ``cfg``; a checked error becomes an ``"error"`` outcome."""
    t0 = time.perf_counter()
    try:
        result = run_experiment(cfg, progress=False)
    except VisionSyncError as exc:
        log.warning("%s: %s", cfg.name, exc)
        return RunOutcome(None, "error", str(exc), time.perf_counter() - t0)
    return _outcome(result, t0)


def run_with_video(cfg: ExperimentConfig, path: Path, camera: str | None, label: str | None = None
                   ) -> RunOutcome:
    """:func:`run_one` with the loop camera's frames drawn into ``path`` (where the sensor has a
    frame hook; see :func:`visionsync.comparison.video.run_with_video`)."""
    from visionsync.comparison.video import run_with_video as film

    t0 = time.perf_counter()
    try:
        result, _ = film(cfg, path, camera, label)
    except WriteError:  # the video could not be written: the command fails, no row hides it
        raise
    except VisionSyncError as exc:
        log.warning("%s: %s", cfg.name, exc)
        return RunOutcome(None, "error", str(exc), time.perf_counter() - t0)
    return _outcome(result, t0)


Runner = Callable[[ExperimentConfig], RunOutcome]


def _worker_logging(level: int) -> None:
    """Worker initializer: log at the parent's level and in its format (``--quiet``: errors only),
    the lines every run repeats left to the parent's summary."""
    logging.basicConfig(level=level, format=_LOG_FORMAT)
    logging.getLogger().setLevel(level)
    if level > logging.DEBUG:
        for name in REPEATED_LOGGERS:
            logging.getLogger(name).setLevel(max(level, logging.WARNING))


@contextlib.contextmanager
def quiet_repeats() -> Iterator[None]:
    """The repeated loggers at WARNING in this process while runs run here (``workers = 1``) or
    while every run's experiment is built to check it (the comparison's plan)."""
    loggers = [logging.getLogger(n) for n in REPEATED_LOGGERS]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        if lg.getEffectiveLevel() > logging.DEBUG:
            lg.setLevel(max(lg.getEffectiveLevel(), logging.WARNING))
    try:
        yield
    finally:
        for lg, lv in zip(loggers, levels):
            lg.setLevel(lv)


def run_configs(
    configs: Mapping[Any, ExperimentConfig],
    workers: int = 2,
    runners: Mapping[Any, Runner] | None = None,
    on_done: Callable[[Done], None] | None = None,
) -> dict[Any, RunOutcome]:
    """Run configs in ``workers`` spawned processes (1: in this process), camera modes first
    (they render, so they are the longest); results by the configs' keys, in their order.

    ``runners`` gives a key its own run function (picklable: a module-level function or a
    ``functools.partial`` of one); the others run :func:`run_one`. ``on_done`` is called here as
    each run finishes. The workers end with this process (:func:`visionsync.signals.worker_pool`).
    """
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    runners = runners or {}
    keys = sorted(configs, key=lambda k: not configs[k].has_cameras)
    out: dict[Any, RunOutcome] = {}

    def done(k: Any, o: RunOutcome) -> None:
        out[k] = o
        if on_done is not None:
            on_done(Done(len(out), len(keys), k, o))

    if workers == 1:
        with quiet_repeats():
            for k in keys:
                done(k, runners.get(k, run_one)(configs[k]))
    else:
        level = logging.getLogger().getEffectiveLevel()
        with worker_pool(min(workers, len(keys)) or 1, partial(_worker_logging, level)) as pool:
            futures = {pool.submit(runners.get(k, run_one), configs[k]): k for k in keys}
            for f in as_completed(futures):
                done(futures[f], f.result())
    return {k: out[k] for k in configs}


def loop_summary(outcomes: Mapping[Any, RunOutcome]) -> str:
    """One line for the loops and renderers the runs used: ``16 runs: 12 on the Python loop
    (feedback 'vision' …: 12), 4 compiled; GL_RENDERER llvmpipe … (egl)``."""
    python: dict[str, int] = {}
    compiled = 0
    for o in outcomes.values():
        if o.result is None:
            continue
        loop, why = o.hot_path
        if loop == "compiled":
            compiled += 1
        else:
            python[why or "the Python loop"] = python.get(why or "the Python loop", 0) + 1
    parts = []
    n_py = sum(python.values())
    if n_py:
        whys = "; ".join(f"{w}: {n}" for w, n in python.items())
        parts.append(f"{n_py} on the Python loop ({whys})")
    if compiled:
        parts.append(f"{compiled} compiled")
    gl = sorted({o.gl_renderer for o in outcomes.values() if o.gl_renderer})
    tail = f"; GL_RENDERER {', '.join(gl)}" if gl else ""
    return f"{len(outcomes)} runs: {', '.join(parts) or 'none recorded'}{tail}"
