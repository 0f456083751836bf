"""The link between two decentralized controllers: a delay line of timestamped messages.

A message posted with capture time ``t`` arrives at ``t + delay``; ``latest`` returns the newest
message (by capture time) that has arrived by the asking time, out-of-order safe. With
``delay = 0`` (the default) the link is ideal.
"""

from __future__ import annotations

import heapq

from visionsync.errors import ConfigError
from visionsync.messages import SyncMessage

__all__ = ["Link"]


class Link:
    """A two-way link between named endpoints.

    Args:
        endpoints: names of the controllers that talk over it.
        delay: one-way transport delay [s], >= 0.
    """

    def __init__(self, endpoints: tuple[str, ...], delay: float = 0.0) -> None:
        if not delay >= 0.0:
            raise ConfigError(f"link delay must be >= 0 s, got {delay}")
        self.delay = float(delay)
        self.endpoints = tuple(endpoints)
        self._in_flight: dict[str, list[tuple[float, int, SyncMessage]]] = {e: [] for e in endpoints}
        self._latest: dict[str, SyncMessage | None] = {e: None for e in endpoints}
        self._seq = 0

    def post(self, msg: SyncMessage) -> None:
        """Send ``msg`` from ``msg.sender`` to every other endpoint."""
        arrival = msg.t_capture + self.delay
        for e in self.endpoints:
            if e != msg.sender:
                self._seq += 1
                heapq.heappush(self._in_flight[e], (arrival, self._seq, msg))

    def latest(self, receiver: str, t: float) -> SyncMessage | None:
        """Newest message (by capture time) delivered to ``receiver`` by time ``t``; None if none."""
        queue = self._in_flight[receiver]
        best = self._latest[receiver]
        while queue and queue[0][0] <= t + 1e-12:
            msg = heapq.heappop(queue)[2]
            if best is None or msg.t_capture >= best.t_capture:
                best = msg
        self._latest[receiver] = best
        return best
