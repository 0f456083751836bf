"""The comparison as rows: one :class:`RunRow` per run, keyed by (mode, estimator, run).

Everything a person reads of a comparison — the headline, the mode lines, the tables, the choice
of the video — is computed from these rows, never from the mode names: a row knows its feedback
mode, its estimator (None for joint feedback), whether it ran with synchronization, how it ended,
its metrics (SI, as in ``compare.json``) and its resolved config. :func:`document_rows` builds
them from a ``compare.json`` mapping; a test builds them directly.

The ranking (:func:`best_row`): among the synchronized runs of real feedback (``ideal`` is the
reference, the true state, and never "wins"), a finished run with the grasp held beats one without,
which beats a run that stopped; then the least largest synchronization error; stopped runs by how
long they lasted.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from visionsync.config import CAMERA_FEEDBACK, ExperimentConfig

__all__ = ["RunRow", "document_rows", "best_row", "partner", "columns_of", "finished_pairs",
           "stop_time", "REFERENCE"]

#: The feedback mode that is the reference (the true state), not a contender.
REFERENCE = "ideal"
#: The runs of a column, in order (:data:`visionsync.experiment.compare.RUNS`).
RUNS = ("sync", "nosync")

_STOPPED_AT = re.compile(r"stopped at t = ([0-9.eE+-]+) s")


@dataclass(frozen=True)
class RunRow:
    """One run of a comparison.

    Attributes:
        mode: the feedback mode (``ideal``, ``encoder``, ``vision``, ``vision_only``, ``fused``).
        estimator: the camera mode's estimator kind (None: joint feedback, passed through).
        run: ``"sync"`` (the config's cross coupling) or ``"nosync"`` (coupling ``none``).
        status: ``"ok"``, ``"diverged"``, ``"stopped"`` (a lost point with fallback ``stop``) or
            ``"error"``.
        message: the recorded cause and time of a stop ("" when it finished).
        metrics: the run's metrics, SI units in the names (``compare.json``).
        config: the run's resolved config.
        t_end: the last recorded time [s] (None: nothing recorded).
        wall_s: wall time of the run [s].
        lost_points: the camera points it lost (mappings: arm, point, t_lost, t_regained, fallback).
        base_error: each arm's believed base pose against the true one, [x mm, y mm, heading deg].
    """

    mode: str
    estimator: str | None
    run: str
    status: str
    message: str
    metrics: Mapping[str, float]
    config: ExperimentConfig
    t_end: float | None = None
    wall_s: float = 0.0
    lost_points: tuple[Mapping[str, Any], ...] = ()
    base_error: Mapping[str, Sequence[float]] = field(default_factory=dict)

    @property
    def column(self) -> str:
        """``MODE`` or ``MODE:ESTIMATOR`` (:func:`~visionsync.experiment.compare.column_name`)."""
        return self.mode if self.estimator is None else f"{self.mode}:{self.estimator}"

    @property
    def key(self) -> tuple[str, str]:
        """(column, run), the key of ``compare.json``."""
        return self.column, self.run

    @property
    def finished(self) -> bool:
        """Whether the run reached the end of the task."""
        return self.status == "ok"

    @property
    def camera(self) -> bool:
        """Whether a camera is in the run's loop."""
        return self.mode in CAMERA_FEEDBACK

    @property
    def stopped_at(self) -> float | None:
        """When a run that did not finish stopped [s] (from its message, else its last sample)."""
        return None if self.finished else stop_time(self.message, self.t_end)

    def metric(self, name: str) -> float | None:
        """A metric's finite value, or None (absent, or a diverged run's overflow)."""
        v = self.metrics.get(name)
        if v is None or not isinstance(v, (int, float)) or not math.isfinite(v):
            return None
        return float(v)


def stop_time(message: str, t_end: float | None = None) -> float | None:
    """The time in a run's ``stopped at t = … s`` message, else ``t_end``."""
    m = _STOPPED_AT.search(message or "")
    return float(m.group(1)) if m else t_end


def document_rows(doc: Mapping[str, Any], configs: Mapping[tuple[str, str], ExperimentConfig]
                  ) -> list[RunRow]:
    """The rows of a ``compare.json`` mapping, in its column order, sync before nosync.

    Args:
        doc: the mapping (:func:`~visionsync.experiment.compare.compare_document`).
        configs: each run's resolved config by (column, run), as it ran.
    """
    rows = []
    for column, runs in doc["status"].items():
        mode, _, est = column.partition(":")
        for run in RUNS:
            facts = runs.get(run)
            if facts is None:
                continue
            rows.append(RunRow(
                mode=mode, estimator=est or None, run=run, status=facts["status"],
                message=facts.get("message", ""), metrics=doc["modes"].get(column, {}).get(run, {}),
                config=configs[(column, run)], t_end=facts.get("t_end"),
                wall_s=float(facts.get("wall_s", 0.0)),
                lost_points=tuple(facts.get("lost_points", ())), base_error=facts.get("base_error", {}),
            ))
    return rows


def columns_of(rows: Iterable[RunRow]) -> list[str]:
    """The columns of ``rows`` in their order."""
    return list(dict.fromkeys(r.column for r in rows))


def partner(rows: Sequence[RunRow], row: RunRow) -> RunRow | None:
    """The other run of ``row``'s column (sync ↔ nosync), or None."""
    other = "nosync" if row.run == "sync" else "sync"
    return next((r for r in rows if r.column == row.column and r.run == other), None)


def finished_pairs(rows: Sequence[RunRow]) -> list[tuple[RunRow, RunRow]]:
    """(sync, nosync) of every column whose two runs finished, in column order."""
    out = []
    for r in rows:
        if r.run == "sync" and r.finished:
            p = partner(rows, r)
            if p is not None and p.finished:
                out.append((r, p))
    return out


def _rank(row: RunRow) -> tuple[int, float]:
    if row.finished:
        held = row.metric("grasp_held")
        sync = row.metric("max_abs_sync_error_m")
        return (0 if held is None or held >= 0.5 else 1), (sync if sync is not None else math.inf)
    return 2, -(row.stopped_at or 0.0)


def best_row(rows: Iterable[RunRow], camera: bool = False, finished: bool = True) -> RunRow | None:
    """The synchronized run of real feedback that holds the pot best (see the module), or None.

    Args:
        rows: the comparison's rows.
        camera: only camera modes (the default video).
        finished: only runs that finished; False: the best of the others when none did.
    """
    sync = [r for r in rows if r.run == "sync" and r.mode != REFERENCE and (r.camera or not camera)]
    if finished:
        sync = [r for r in sync if r.finished]
    return min(sync, key=_rank) if sync else None
