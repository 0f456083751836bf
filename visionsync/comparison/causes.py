"""Why a run of the comparison stopped, from what the comparison itself ran.

A stop is attributed by counterfactual, never by reading its message (:func:`stop_cause`):

1. the reference (``ideal``, the true state) stops in the same run → the controller (its gains,
   the task), not the feedback;
2. the same run with every base error removed (a run the comparison adds for a stopped joint-
   feedback run whose config believes a base pose that is off, :func:`counterfactual_plan`)
   finishes → the base error;
3. the same sensors under another estimator finish (another column of the same feedback mode,
   the same run) → the estimator;
4. no estimator finishes with those sensors (every column of the mode stopped, or there is no
   other) → the sensors (a camera's rate and latency; the encoders);
5. a run that finishes with synchronization and stops without it → synchronization holds it.

Whether synchronization is part of it (the partner run without synchronization finished) is
recorded beside the cause (:attr:`Cause.sync_only`). Everything is computed from rows
(:class:`~visionsync.comparison.rows.RunRow`) over every seed: a row finished only when
every seed did.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from visionsync.comparison.rows import BASE_EXACT, RunRow, partner, variant_config
from visionsync.config import ExperimentConfig

__all__ = ["Cause", "CAUSES", "stop_cause", "counterfactual_plan", "variant_config", "has_base_error"]

#: The parts a stop is attributed to, each with what shows it.
CAUSES = {
    "error": "the run raised an error (its message)",
    "controller": "the reference (the true state) stops in the same run",
    "base_error": "the same run with the base error removed finishes",
    "estimator": "the same sensors under another estimator finish",
    "sensors": "no estimator the comparison ran finishes with these sensors",
    "synchronization": "the run finishes with synchronization and stops without it",
}


@dataclass(frozen=True)
class Cause:
    """The part a stop is attributed to, and the runs that show it.

    Attributes:
        part: a key of :data:`CAUSES`.
        evidence: the runs that show it (the finishing ones for ``base_error`` and
            ``estimator``; the other estimators' stopped runs for ``sensors``; the reference for
            ``controller``; the partner for ``synchronization``).
        sync_only: the partner run without synchronization finished (the coupling is part of it).
    """

    part: str
    evidence: tuple[RunRow, ...] = ()
    sync_only: bool = False


def has_base_error(cfg: ExperimentConfig) -> bool:
    """Whether an arm of ``cfg`` believes a base pose that is off (``arms[].base_error``)."""
    return any(any(v != 0.0 for v in a.base_error) for a in cfg.arms)


def counterfactual_plan(rows: Sequence[RunRow]) -> list[tuple[str, str, str]]:
    """(column, run, variant) of each run the comparison adds to attribute a stop: a joint-feedback
    run of real feedback that stopped (not with an error) while its config believes a base pose
    that is off, with the base error removed (camera modes measure their base pose)."""
    return [(r.column, r.run, BASE_EXACT) for r in rows
            if not r.finished and r.status != "error" and not r.camera and not r.is_reference
            and not r.variant and has_base_error(r.config)]


def _same_run(rows: Sequence[RunRow], row: RunRow) -> list[RunRow]:
    return [r for r in rows if r.run == row.run and not r.variant and r is not row]


def stop_cause(row: RunRow, rows: Sequence[RunRow], extra: Sequence[RunRow] = ()) -> Cause:
    """The part that the comparison's own runs show stopped ``row`` (see the module).

    Args:
        row: a run that did not finish.
        rows: the comparison's rows.
        extra: the counterfactual runs it added (:func:`counterfactual_plan`).
    """
    other = partner(rows, row)
    sync_only = row.run == "sync" and other is not None and other.finished
    if row.status == "error":
        return Cause("error")
    if row.is_reference:  # the true state: the controller, unless synchronization holds it
        if row.run == "nosync" and other is not None and other.finished:
            return Cause("synchronization", (other,))
        return Cause("controller", (), sync_only)
    same = _same_run(rows, row)
    ref = next((r for r in same if r.is_reference), None)
    if ref is not None and not ref.finished:
        return Cause("controller", (ref,), sync_only)
    exact = next((r for r in extra
                  if r.column == row.column and r.run == row.run and r.variant == BASE_EXACT), None)
    if exact is not None and exact.finished:
        return Cause("base_error", (exact,), sync_only)
    siblings = [r for r in same if r.spec.feed == row.spec.feed and r.column != row.column]
    finishing = tuple(r for r in siblings if r.finished)
    if finishing:
        return Cause("estimator", finishing, sync_only)
    if row.run == "nosync" and other is not None and other.finished:
        return Cause("synchronization", (other,))
    return Cause("sensors", tuple(siblings) + ((exact,) if exact is not None else ()), sync_only)
