"""The link between two decentralized controllers: a delay line of their synchronization messages.

A controller sends its tracking error when it has computed it (``t_sent``, the control time);
the message arrives at ``t_sent`` + delay (fixed, jitter, losses: :class:`~visionsync.delay.DelayModel`)
and the receiver uses the newest message by capture time that has arrived. When no newer message
has arrived (late or lost), ``missing`` says what the receiver assumes of its peer:

* ``"hold"`` — the last message as it is (zero-order hold);
* ``"extrapolate"`` — the last error moved on with its rate: x̃(t) = x̃ + (t − t_capture) x̃̇.

With the default model (no delay, no jitter, no loss) the link is ideal.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal

import numpy as np

from visionsync.delay import DelayLine, DelayModel
from visionsync.errors import ConfigError
from visionsync.measurements import Channel
from visionsync.messages import SyncMessage

__all__ = ["Link", "MISSING_POLICIES"]

MissingPolicy = Literal["hold", "extrapolate"]
MISSING_POLICIES: tuple[str, ...] = ("hold", "extrapolate")


def _capture(m: SyncMessage) -> float:
    return m.t_capture


class Link:
    """A link between named endpoints; every message goes to every other endpoint.

    Args:
        endpoints: names of the controllers that talk over it.
        model: delay and loss of each direction.
        rngs: one generator per receiver (needed when ``model.random``), by receiver name.
        missing: what a receiver assumes while no newer message has arrived.

    Attributes:
        lines: the delay line into each receiver (their counts tell what was sent, lost, late).
        log: when a list, every delivered message appends (t delivered [s], receiver index,
            t_capture [s], e1, e2) to it (a non-ideal link only; the recorder's ``link`` stream).
    """

    def __init__(
        self,
        endpoints: tuple[str, ...],
        model: DelayModel | None = None,
        rngs: dict[str, np.random.Generator] | None = None,
        missing: MissingPolicy = "hold",
    ) -> None:
        if missing not in MISSING_POLICIES:
            valid = ", ".join(MISSING_POLICIES)
            raise ConfigError(f"unknown missing-message policy {missing!r}; valid: {valid}")
        self.model = model or DelayModel()
        self.endpoints = tuple(endpoints)
        self.missing = missing
        rngs = rngs or {}
        self.lines: dict[str, DelayLine[SyncMessage]] = {
            e: DelayLine(self.model, _capture, rngs.get(e)) for e in self.endpoints
        }
        self._ideal = self.model.ideal
        self._latest: dict[str, SyncMessage | None] = {e: None for e in self.endpoints}
        self._index = {e: float(i) for i, e in enumerate(self.endpoints)}
        self.log: list[float] | None = None
        self._others = {s: tuple(e for e in self.endpoints if e != s) for s in self.endpoints}
        self._posted = 0  # messages posted on an ideal link (each reaches every other endpoint)
        self._own = dict.fromkeys(self.endpoints, 0)  # of those, posted by each endpoint

    @property
    def posted(self) -> tuple[int, dict[str, int], dict[str, SyncMessage | None]]:
        """(messages posted on an ideal link, those by each endpoint, the newest message each
        endpoint holds) (the C loop packs it); the mappings are the link's own."""
        return self._posted, self._own, self._latest

    @posted.setter
    def posted(self, value: tuple[int, dict[str, int], dict[str, SyncMessage | None]]) -> None:
        n, own, latest = value
        self._posted = n
        self._own.update(own)
        self._latest.update(latest)

    def counts(self, receiver: str) -> dict[str, int]:
        """Messages sent to, dropped on the way to and delivered to ``receiver``."""
        ln = self.lines[receiver]
        if self._ideal:
            n = self._posted - self._own[receiver]
            return {"sent": n, "dropped": 0, "delivered": n}
        return {"sent": ln.sent, "dropped": ln.dropped, "delivered": ln.delivered}

    def log_channels(self) -> tuple[Channel, ...]:
        """The ``link`` stream of a non-ideal link: one row per delivered message (none on an
        ideal link: every message arrives at once)."""
        if self._ideal:
            return ()
        return (Channel("t", (), "s", "link"), Channel("receiver", (), "arm index", "link"),
                Channel("t_capture", (), "s", "link"), Channel("e", (2,), "m or rad", "link"))

    def attach_log(self, buffers: Mapping[str, list[float]]) -> None:
        """Log every delivered message into ``buffers["link"]`` (a non-ideal link)."""
        if not self._ideal:
            self.log = buffers["link"]

    @property
    def delay(self) -> float:
        """The fixed part of the one-way delay [s]."""
        return self.model.fixed

    def post(self, msg: SyncMessage, t_sent: float) -> None:
        """Send ``msg`` from ``msg.sender`` at ``t_sent`` [s] to every other endpoint."""
        if self._ideal:  # arrives at once: the identity line, without its queue
            latest = self._latest
            for e in self._others[msg.sender]:
                best = latest[e]
                if best is None or msg[1] >= best[1]:
                    latest[e] = msg
            self._posted += 1
            self._own[msg[0]] += 1
            return
        for e in self._others[msg.sender]:
            self.lines[e].post(msg, t_sent)

    def latest(self, receiver: str, t: float) -> SyncMessage | None:
        """The peer message ``receiver`` acts on at ``t`` [s]; None before the first arrives."""
        best = self._latest[receiver]
        if not self._ideal:
            log = self.log
            for msg in self.lines[receiver].deliver(t):
                if log is not None:
                    log.extend((t, self._index[receiver], msg.t_capture, msg.e1, msg.e2))
                if best is None or msg.t_capture >= best.t_capture:
                    best = msg
            self._latest[receiver] = best
        if best is not None and self.missing == "extrapolate":
            age = t - best.t_capture
            if age > 0.0:
                return best._replace(e1=best.e1 + age * best.e1_dot, e2=best.e2 + age * best.e2_dot)
        return best
