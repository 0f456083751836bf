"""Delay lines: timestamped items that arrive late, out of order, or not at all.

One mechanism serves a camera's processing latency and the network between the two
decentralized controllers. An item is posted when it is *sent* (a camera sends a measurement
when it has processed the frame; a controller sends its error when it has computed it) and
arrives at ``t_sent + delay``, so latencies of successive stages add. ``deliver(t)`` hands out
everything that has arrived by ``t``, ordered by capture time.

The delay is ``fixed`` plus an optional log-normal ``jitter`` (median ``jitter``, shape
``jitter_sigma``); items may be dropped independently (probability ``loss``) or in bursts (a
Gilbert–Elliott channel: a good and a bad state with their own loss probabilities and the
probabilities of switching between them). Every draw comes from the component's own generator
(:func:`component_rng`), so adding a component to a run never changes another one's draws.
"""

from __future__ import annotations

import heapq
import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

from visionsync.errors import ConfigError

__all__ = ["DelayModel", "DelayLine", "component_rng", "check_probability", "check_delay"]

T = TypeVar("T")

#: Tolerance of arrival comparisons [s] (below any physics step).
_EPS = 1e-12


def component_rng(seed: int, component: str) -> np.random.Generator:
    """The generator of one stochastic component of a run.

    Its stream is ``SeedSequence(seed, spawn_key=(crc32(component),))``: fixed by the run's seed
    and the component's name alone, independent of which other components exist and of the
    order they are built in.
    """
    key = zlib.crc32(component.encode())
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(key,)))


def check_delay(value: float, name: str) -> float:
    """``value`` as a float, or a ConfigError if it is negative or not finite."""
    v = float(value)
    if not (math.isfinite(v) and v >= 0.0):
        raise ConfigError(f"{name} must be a finite number >= 0 s, got {value!r}")
    return v


def check_probability(value: float, name: str) -> float:
    """``value`` as a float, or a ConfigError if it is outside [0, 1]."""
    v = float(value)
    if not (0.0 <= v <= 1.0):
        raise ConfigError(f"{name} must be a probability in [0, 1], got {value!r}")
    return v


@dataclass(frozen=True)
class DelayModel:
    """How long an item takes and whether it arrives.

    Attributes:
        fixed: constant delay [s], >= 0.
        jitter: median of the extra log-normal delay [s] (0: none).
        jitter_sigma: shape (σ of the underlying normal) of the jitter, > 0.
        loss: probability that an item is dropped (independent losses; the good state's loss of
            a bursty channel).
        burst_loss: loss probability in the bad state of a Gilbert–Elliott channel.
        p_good_bad: probability of switching good → bad per item (0: independent losses).
        p_bad_good: probability of switching bad → good per item.
    """

    fixed: float = 0.0
    jitter: float = 0.0
    jitter_sigma: float = 0.5
    loss: float = 0.0
    burst_loss: float = 1.0
    p_good_bad: float = 0.0
    p_bad_good: float = 1.0

    def __post_init__(self) -> None:
        check_delay(self.fixed, "delay")
        check_delay(self.jitter, "jitter")
        if not (math.isfinite(self.jitter_sigma) and self.jitter_sigma > 0):
            raise ConfigError(f"jitter_sigma must be > 0, got {self.jitter_sigma!r}")
        for name in ("loss", "burst_loss", "p_good_bad", "p_bad_good"):
            check_probability(getattr(self, name), name)
        if self.p_good_bad > 0 and self.p_bad_good == 0:
            raise ConfigError("p_bad_good must be > 0 when p_good_bad > 0 (the channel would never recover)")

    @property
    def ideal(self) -> bool:
        """No delay, no jitter, no loss: the line is the identity."""
        return self.fixed == 0.0 and self.jitter == 0.0 and self.loss == 0.0 and self.p_good_bad == 0.0

    @property
    def random(self) -> bool:
        """Whether the line draws from a generator."""
        return self.jitter > 0.0 or self.loss > 0.0 or self.p_good_bad > 0.0


class DelayLine(Generic[T]):
    """Items posted at their send time, delivered at their arrival, ordered by capture time.

    Args:
        model: delay and loss.
        stamp: capture time of an item [s] (the order of delivery).
        rng: generator of the jitter and the losses (needed when ``model.random``).
        restamp: ``restamp(item, t)`` -> the item stamped with its delivery time ``t``: a receiver
            that timestamps on arrival (it cannot know the capture time). None keeps the stamps.

    Attributes:
        sent, dropped, delivered: counts of items.
    """

    def __init__(
        self,
        model: DelayModel,
        stamp: Callable[[T], float],
        rng: np.random.Generator | None = None,
        restamp: Callable[[T, float], T] | None = None,
    ) -> None:
        if model.random and rng is None:
            raise ConfigError("a delay line with jitter or loss needs a random generator")
        self.model = model
        self.stamp = stamp
        self.rng = rng
        self.restamp = restamp
        self.ideal = model.ideal
        self._queue: list[tuple[float, int, T]] = []
        self._seq = 0
        self._bad = False
        self.sent = self.dropped = self.delivered = 0

    @property
    def queue(self) -> list[tuple[float, int, T]]:
        """The items in flight as (arrival [s], sequence number, item), in arrival order (the C
        loop packs it)."""
        return sorted(self._queue)

    def resume(self, queue: list[tuple[float, int, T]], seq: int) -> None:
        """Put ``queue`` in flight and continue numbering after ``seq`` (the C loop writes its
        state back)."""
        self._queue = sorted(queue)  # a sorted list is a heap
        self._seq = seq

    def post(self, item: T, t_sent: float) -> float | None:
        """Send ``item`` at ``t_sent`` [s]; returns its arrival time, or None if it is dropped."""
        self.sent += 1
        m = self.model
        delay = m.fixed
        if self.rng is not None:
            if self._lost():
                self.dropped += 1
                return None
            if m.jitter > 0.0:
                delay += m.jitter * math.exp(m.jitter_sigma * float(self.rng.standard_normal()))
        arrival = t_sent + delay
        self._seq += 1
        heapq.heappush(self._queue, (arrival, self._seq, item))
        return arrival

    def _lost(self) -> bool:
        m, rng = self.model, self.rng
        assert rng is not None
        if m.p_good_bad > 0.0:  # Gilbert–Elliott: switch state, then lose with the state's probability
            u = float(rng.random())
            self._bad = (u >= m.p_bad_good) if self._bad else (u < m.p_good_bad)
            p = m.burst_loss if self._bad else m.loss
        else:
            p = m.loss
        return p > 0.0 and float(rng.random()) < p

    def deliver(self, t: float) -> list[T]:
        """Every item that has arrived by ``t`` [s] and was not delivered yet, by capture time."""
        q = self._queue
        if not q or q[0][0] > t + _EPS:
            return []
        out = []
        while q and q[0][0] <= t + _EPS:
            out.append(heapq.heappop(q)[2])
        if len(out) > 1:
            out.sort(key=self.stamp)
        self.delivered += len(out)
        if self.restamp is not None:
            return [self.restamp(item, t) for item in out]
        return out

    @property
    def in_flight(self) -> int:
        """Items sent and neither delivered nor dropped."""
        return len(self._queue)
