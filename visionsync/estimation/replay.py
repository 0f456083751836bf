"""The replay history both kinds of filter are built on: late, out-of-order and missing measurements.

A measurement reaches an estimator ``latency`` seconds after its capture time, sometimes out of
order, sometimes missing. :class:`ReplayFilter` keeps a time-ordered history of ``window`` seconds
(:class:`Entry`: the measurement and the posterior after it), folds a late measurement in at its
capture time and folds the entries after it again (re-filtering), counts what it did with each
(:class:`Counters`) and tells when its point has coasted too long. The point filters
(:class:`~visionsync.estimation.kalman.PointKalman`,
:class:`~visionsync.estimation.fused.FusedKalman`) and the dynamics filter
(:class:`~visionsync.estimation.dynamics.DynamicsKalman`) hold only their math: ``_initialize``
and ``_fold``. The small validators every filter uses sit here too.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from collections.abc import Collection
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from visionsync.errors import ConfigError

__all__ = ["ReplayFilter", "Entry", "Counters", "PointEstimate", "CAMERA", "ENCODER", "ROBUST", "positive",
           "choice", "gate_threshold", "camera_variance"]

class PointEstimate(NamedTuple):
    """A point filter's estimate at time ``t``.

    Attributes:
        t: time of the estimate [s].
        p: position, shape (n,), [m].
        v: velocity, shape (n,), [m/s].
        P: state covariance at ``t`` (None unless asked for): :class:`PointKalman`, shape
            (n k, n k) in the order [x, x', (x''), y, y', ...]; :class:`FusedKalman`, shape (3, 3),
            of [x, v, b], the same for every axis.
    """

    t: float
    p: NDArray[np.float64]
    v: NDArray[np.float64]
    P: NDArray[np.float64] | None = None


class Counters(NamedTuple):
    """What a point filter did with the measurements it was given (counts): ``accepted`` (folded
    in, ``downweighted`` of them with a Huber weight below 1), ``rejected`` (gated out),
    ``too_late`` (older than the window), ``missing`` (not seen)."""

    accepted: int
    rejected: int
    too_late: int
    missing: int
    downweighted: int = 0



# --------------------------------------------------------------------------- validation
def positive(name: str, value: object, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
        math.isfinite(value) and value > 0
    ):
        raise ConfigError(f"{name} must be a positive finite number [{unit}], got {value!r}")
    return float(value)


def choice(name: str, value: object, valid: Collection[str]) -> str:
    if value not in valid:
        raise ConfigError(f"unknown {name} {value!r}; valid: {', '.join(valid)}")
    return str(value)


#: What a filter does with a measurement beyond its gate (``"mixture"``: the dynamics filter's
#: weight from the measured tail, :class:`~visionsync.estimation.dynamics.DynamicsKalman`).
ROBUST = ("reject", "huber", "mixture", "none")


def gate_threshold(gate: float | None, dof: int) -> float:
    """chi2.ppf(gate, dof): the squared Mahalanobis distance above which a measurement is rejected."""
    if gate is None:
        return math.inf
    if isinstance(gate, bool) or not isinstance(gate, (int, float)) or not 0.0 < gate < 1.0:
        raise ConfigError(f"gate must be a probability in (0, 1) or None, got {gate!r}")
    return float(chi2.ppf(gate, dof))


def camera_variance(t: float, sigma: float | None, configured: float | None) -> float:
    """The variance [m²] of a camera measurement captured at ``t``: the filter's ``configured``
    one, else its own ``sigma`` [m] squared (ConfigError when it has none)."""
    if configured is not None:
        return configured
    if sigma is None or not (math.isfinite(sigma) and sigma > 0):
        raise ConfigError(
            f"camera measurement at t = {t:.6f} s has no finite positive sigma ({sigma!r}) "
            "and the filter has no configured sigma"
        )
    return sigma * sigma



# --------------------------------------------------------------------------- the history
class Entry:
    """One folded measurement (capture time [s], kind, z, R) and the posterior after it (x, P).

    The types of z, R, x and P are the subclass's (NumPy arrays, or floats and tuples). A filter
    with an input also keeps ``u``, the input in effect from ``t`` on (the one applied at a control
    tick, else the one before it), and may keep what it measured of the entry in ``info``.
    """

    __slots__ = ("t", "kind", "z", "R", "x", "P", "u", "info", "weigh", "aux")

    def __init__(self, t: float, kind: int, z: Any, R: Any) -> None:
        self.t, self.kind, self.z, self.R = t, kind, z, R
        self.x: Any = None
        self.P: Any = None
        self.u: Any = None
        self.info: Any = None
        self.weigh = False  # a Huber weight applies to it (it came in through the gate)
        self.aux: Any = None  # what else the subclass keeps of it


CAMERA, ENCODER = 0, 1


class ReplayFilter:
    """Shared plumbing: the time-ordered history, insertion with re-filtering, coasting, counters.

    Subclasses hold the math: ``_initialize(entry)`` (posterior from a first measurement) and
    ``_fold(x, P, dt, entry, gate, u)`` (predict ``dt`` [s] under the input ``u`` of the entry
    before, gate, update; None when gated out). Only camera entries (``kind == CAMERA``) count as
    acquiring the point.

    A late entry is inserted at its time and the entries after it are folded again from it: at
    once (``_insert(e, gate)``), or, with ``defer=True``, when the history is next read
    (:meth:`_posterior`, or an insertion after them), so that the points of one frame that arrive
    one by one cost one re-filtering, not one each.
    """

    def __init__(self, window: float, max_coast: float, gate: float | None, dof: int,
                 robust: str = "reject") -> None:
        self.window = positive("window", window, "s")
        self.max_coast = positive("max_coast", max_coast, "s")
        self.robust = choice("robust", robust, ROBUST)
        self._gate_d2 = gate_threshold(gate, dof) if robust != "none" else math.inf
        self._hist: list[Entry] = []
        self._times: list[float] = []
        self._anchor: Entry | None = None  # the newest entry pruned from the window
        self._dirty = 0  # index of the first entry to fold again (len(hist): none)
        self._t_last: float | None = None  # newest accepted camera capture time
        self._t_seen = -math.inf  # newest camera capture time delivered (seen or not)
        self._seen_ok = False  # ... and whether it was accepted
        self._n = [0, 0, 0, 0, 0]  # accepted, rejected, too_late, missing, downweighted

    # -- subclass hooks
    def _initialize(self, e: Entry) -> None:
        raise NotImplementedError

    def _fold(
        self, x: Any, P: Any, dt: float, e: Entry, gate: bool, u: Any = None
    ) -> tuple[Any, Any] | None:
        raise NotImplementedError

    def _outlier(self, e: Entry, d2: float, gate: bool) -> float:
        """The weight of measurement ``e`` of squared Mahalanobis distance ``d2`` (0: reject it):
        1 inside the gate; beyond it 0 when ``gate`` (a first folding) and ``robust`` is
        ``"reject"``, sqrt(threshold / d2) for ``"huber"`` on every folding of an entry that came
        in through the gate (``e.weigh``; its first counted as ``downweighted``)."""
        if d2 <= self._gate_d2:
            return 1.0
        if self.robust == "reject":
            return 0.0 if gate else 1.0
        if gate:
            e.weigh = True
            self._n[4] += 1
        return math.sqrt(self._gate_d2 / d2) if e.weigh else 1.0

    # -- public, shared
    @property
    def t_last(self) -> float | None:
        """Capture time of the newest accepted camera measurement [s]; None before the first."""
        return self._t_last

    @property
    def counters(self) -> Counters:
        """accepted, rejected (gated out), too_late (older than the window), missing (None)."""
        return Counters(*self._n)

    def coast_time(self, t: float) -> float:
        """``t`` minus the newest accepted camera capture time [s]; inf before the first."""
        return math.inf if self._t_last is None else t - self._t_last

    def lost(self, t: float) -> bool:
        """True once the point has coasted longer than ``max_coast`` (and before it is acquired)."""
        t_last = self._t_last  # coast_time(t) > max_coast, written in: called every control tick
        return t_last is None or t - t_last > self.max_coast

    def status(self, t: float) -> str:
        """``"lost"`` (coasted > max_coast), ``"coasting"`` (the newest camera measurement delivered
        was missing or gated out) or ``"tracking"``."""
        if self.lost(t):
            return "lost"
        return "tracking" if self._seen_ok else "coasting"

    # -- plumbing
    def _missing(self, t: float) -> None:
        self._n[3] += 1
        if t >= self._t_seen:
            self._t_seen, self._seen_ok = t, False

    def _camera_result(self, t: float, ok: bool) -> None:
        if ok:
            self._t_last = t if self._t_last is None else max(self._t_last, t)
        if t >= self._t_seen:
            self._t_seen, self._seen_ok = t, ok

    def _reset(self) -> None:
        self._hist.clear()
        self._times.clear()
        self._anchor = None
        self._dirty = 0

    def _insert(self, e: Entry, gate: bool, defer: bool = False) -> bool:
        """Fold ``e`` in at its capture time; False if too late or gated out. The entries after
        it are folded again at once, or, with ``defer``, when next needed (:meth:`_settle`)."""
        hist, times = self._hist, self._times
        if not hist:
            self._initialize(e)
            hist.append(e)
            times.append(e.t)
            self._dirty = 1
            return True
        if e.t < times[-1] - self.window:
            self._n[2] += 1
            return False
        i = bisect_right(times, e.t)
        if i - 1 >= self._dirty:  # its predecessor waits for a deferred re-filtering
            self._settle(i - 1)
        if i > 0 or self._anchor is not None:
            prev = hist[i - 1] if i > 0 else self._anchor
            assert prev is not None
            post = self._fold(prev.x, prev.P, e.t - prev.t, e, gate, prev.u)
            if post is None:
                self._n[1] += 1
                return False
            e.x, e.P = post
        else:  # older than everything kept, and nothing was pruned: it becomes the first
            self._initialize(e)
        hist.insert(i, e)
        times.insert(i, e.t)
        self._dirty = i + 1
        if not defer:
            self._settle(len(hist) - 1)
        self._prune()
        return True

    def _settle(self, upto: int | None = None) -> None:
        """Fold again (already accepted: no gate) the entries from the first deferred one to
        index ``upto`` (None: the newest)."""
        hist = self._hist
        end = len(hist) - 1 if upto is None else upto
        for j in range(max(self._dirty, 1), end + 1):
            prev, cur = hist[j - 1], hist[j]
            post = self._fold(prev.x, prev.P, cur.t - prev.t, cur, False, prev.u)
            assert post is not None
            cur.x, cur.P = post
        self._dirty = max(self._dirty, end + 1)

    def _prune(self) -> None:
        """Drop the entries older than the window before the newest (settled ones only); the
        newest dropped is kept as the anchor a later, older entry is folded from."""
        times = self._times
        k = min(bisect_left(times, times[-1] - self.window), self._dirty)
        if k > 0:
            self._anchor = self._hist[k - 1]
            del self._hist[:k], times[:k]
            self._dirty -= k

    def _posterior(self) -> Entry | None:
        if not self._hist:
            return None
        if self._dirty < len(self._hist):
            self._settle()
        return self._hist[-1]

    def _posterior_to(self, t: float) -> tuple[Entry, float] | None:
        """The posterior and the time ``dt`` [s] from it to ``t``, for a prediction to ``t``; None
        before any measurement. ValueError for a ``t`` before the posterior's time."""
        post = self._posterior()
        if post is None:
            return None
        dt = float(t) - post.t
        if dt < -1e-9:
            raise ValueError(f"predict_to(t = {t:.6f} s) is before the posterior's time {post.t:.6f} s")
        return post, dt

    @property
    def t_posterior(self) -> float | None:
        """Time of the newest posterior (the newest capture time folded in) [s]; None before."""
        post = self._posterior()
        return None if post is None else post.t

