"""Where a run stops being stable: a k-section over a bracket, and the latency margin it gives."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

__all__ = ["MARGIN_RESOLUTION_S", "MARGIN_FACTOR", "MARGIN_TOP_S", "MARGIN_BATCH", "Holds", "boundaries",
           "Margin", "margin_top"]

#: Resolution of the latency margin [s] (the control period of the camera-loop presets).
MARGIN_RESOLUTION_S = 1e-3
#: The margin's bracket reaches max(MARGIN_FACTOR × L, MARGIN_TOP_S), at most half the run.
MARGIN_FACTOR, MARGIN_TOP_S = 4.0, 0.2
#: Runs per round of the margins' k-section (over the brackets still open and the seeds): fixed,
#: so the points asked, and the margins found, do not depend on the number of workers.
MARGIN_BATCH = 2

Holds = Callable[[list[tuple[int, float]]], list[bool]]


def boundaries(
    brackets: Sequence[tuple[float, float]], holds: Holds, resolution: float, points: int = 1
) -> list[tuple[float, float]]:
    """Shrink each bracket (lo holds, hi fails) to width <= ``resolution`` by k-section.

    Each round asks ``holds`` about ``points`` evenly spaced interior points of every bracket still
    wider than ``resolution``, all in one batch of ``(bracket index, x)``; a bracket becomes
    [the last point that holds below the first that fails, that first failing point]. With a single
    boundary this brackets it; with several, it brackets the first failure found.
    Rounds: ⌈log_{points+1}(width / resolution)⌉.
    """
    if not resolution > 0 or points < 1:
        raise ValueError(f"resolution must be > 0 and points >= 1, got {resolution}, {points}")
    out = [(float(lo), float(hi)) for lo, hi in brackets]
    while True:
        queries = [
            (i, lo + (hi - lo) * j / (points + 1))
            for i, (lo, hi) in enumerate(out)
            if hi - lo > resolution
            for j in range(1, points + 1)
        ]
        if not queries:
            return out
        answers = holds(queries)
        for i in {q[0] for q in queries}:
            lo, hi = out[i]
            for (k, x), ok in zip(queries, answers):
                if k != i:
                    continue
                if not ok:
                    hi = x
                    break
                lo = x
            out[i] = (lo, hi)


class Margin(NamedTuple):
    """The latency margin of one set of gains.

    Attributes:
        latency: the stated latency L [s].
        last_ok: the largest latency found stable [s] (None: unstable at 0).
        first_bad: the smallest latency found unstable [s] (None: stable over the whole bracket).
        top: the bracket's top [s].
        resolution: the bisection's resolution [s].
    """

    latency: float
    last_ok: float | None
    first_bad: float | None
    top: float
    resolution: float

    @property
    def margin(self) -> float | None:
        """last_ok − L [s] (a lower bound when stable over the whole bracket); None: unstable at 0."""
        return None if self.last_ok is None else self.last_ok - self.latency


def margin_top(latency: float, duration: float) -> float:
    """Top of the margin's bracket: max(4 L, 0.2 s), at most half the run [s]."""
    return min(max(MARGIN_FACTOR * latency, MARGIN_TOP_S), duration / 2.0)
