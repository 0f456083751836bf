"""Why a run stopped, as a record: made where the loop stops, turned into words only at the edge.

A :class:`Stop` is built by the loop that stops (:mod:`~visionsync.experiment.tick` for a torque
that must not reach the plant, a singular Jacobian or a non-finite state;
:mod:`~visionsync.experiment.runner` for a lost point and for the compiled loop's codes), kept in
:attr:`~visionsync.experiment.runner.RunResult.stop` and in ``compare.json``, and read back by the
pages (:mod:`~visionsync.comparison.headline`) without parsing the run's message.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

__all__ = ["Stop", "STOP_KINDS", "runaway_torque", "singular_jacobian", "nonfinite_state", "point_lost",
           "nonfinite"]

#: The kinds of stop, each with what it measures.
STOP_KINDS = {
    "runaway_torque": "a torque above controller.torque_limit",
    "nonfinite_torque": "a torque that is not finite",
    "singular_jacobian": "|sin q2| at or below controller.singularity_margin",
    "nonfinite_state": "a non-finite state of the plant",
    "nonfinite": "a non-finite value inside a part of the loop",
    "point_lost": "a camera point unseen for longer than estimator.max_coast, fallback 'stop'",
}


class Stop(NamedTuple):
    """Why and when a run stopped.

    Attributes:
        kind: one of :data:`STOP_KINDS`.
        t: the time of the tick that stopped it [s].
        arm: the arm whose part stopped it (None: the plant, or unknown).
        quantity: what was measured (``"|tau|"``, ``"|sin q2|"``, ``"coasting of 'left/ee'"``).
        value: its value (None where the loop does not know it: a non-finite value).
        limit: the bound it crossed (None: no bound, e.g. a non-finite value).
        unit: the unit of ``value`` and ``limit`` ("" for a pure number).
    """

    kind: str
    t: float
    arm: str | None = None
    quantity: str = ""
    value: float | None = None
    limit: float | None = None
    unit: str = ""

    def to_dict(self) -> dict[str, Any]:
        """The record as ``compare.json`` keeps it."""
        return self._asdict()

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Stop:
        """The record from its mapping (unknown keys rejected by the constructor)."""
        return cls(**dict(data))


def runaway_torque(t: float, arm: str, tau: tuple[float, float], limit: float) -> Stop:
    """A torque that must not reach the plant: above ``limit`` [N m], or not finite."""
    big = max(abs(tau[0]), abs(tau[1]))
    if big != big or big == float("inf"):
        return Stop("nonfinite_torque", t, arm, "|tau|", None, limit, "N m")
    return Stop("runaway_torque", t, arm, "|tau|", big, limit, "N m")


def singular_jacobian(t: float, arm: str | None, abs_sin_q2: float | None, margin: float) -> Stop:
    """A task-space reference at (or too near) the arm's singular configuration."""
    return Stop("singular_jacobian", t, arm, "|sin q2|", abs_sin_q2, margin, "")


def nonfinite_state(t: float, part: str | None) -> Stop:
    """A non-finite plant state at the start of a tick (``part``: the arm, None: another body)."""
    return Stop("nonfinite_state", t, part, "state", None, None, "")


def nonfinite(t: float, what: str) -> Stop:
    """A non-finite value raised inside a part (an estimator's arithmetic)."""
    return Stop("nonfinite", t, None, what, None, None, "")


def point_lost(t: float, arm: str | None, point: str | None, max_coast: float) -> Stop:
    """A camera point unseen too long, with fallback ``stop``."""
    what = f"coasting of {point!r}" if point else "coasting"
    return Stop("point_lost", t, arm, what, None, max_coast, "s")
