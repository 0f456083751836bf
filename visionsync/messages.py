"""Timestamped messages between the two decentralized controllers.

What sensors measure is in :mod:`visionsync.measurements`.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["SyncMessage"]


class SyncMessage(NamedTuple):
    """One arm's tracking error, sent to its peer (eq. 4.1 needs the peer's x̃ and its rate).

    Errors are expressed in the task frame O_0 so that arms with differently oriented bases
    compare like with like.

    Attributes:
        sender: arm name.
        t_capture: time of the measurement the error was computed from [s].
        e1, e2: tracking error x̃ = x - x_d (or q̃ in joint space) [m or rad].
        e1_dot, e2_dot: its rate [m/s or rad/s].
    """

    sender: str
    t_capture: float
    e1: float
    e2: float
    e1_dot: float
    e2_dot: float
