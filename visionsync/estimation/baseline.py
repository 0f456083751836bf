"""The baseline point filter: finite differences through a first-order low-pass, no prediction.

What the thesis suggests for a velocity from positions: the backward difference of successive
measurements (by capture time) smoothed by a first-order low-pass of cut-off f_c,

    v_raw,k = (z_k - z_{k-1}) / dt_k,    v_k = v_{k-1} + alpha_k (v_raw,k - v_{k-1}),
    alpha_k = 1 - exp(-2 pi f_c dt_k),

and the position is the newest measurement. It has the shape of
:class:`~visionsync.estimation.kalman.PointKalman` (``update``/``predict_to``/``status``) so either can
be plugged into an arm estimator.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from visionsync.estimation.lost import CoastClock
from visionsync.estimation.replay import PointEstimate, positive

__all__ = ["FiniteDifferenceLowPass"]


class FiniteDifferenceLowPass(CoastClock):
    """Newest position, low-passed backward-difference velocity, zero-order hold to any time.

    ``predict_to(t)`` returns the newest measurement and the filtered velocity unchanged (a
    zero-order hold: no latency compensation). There is no history: a measurement captured
    before the newest one folded in cannot be differenced in order and is counted in
    ``too_late``; there is no gate (``rejected`` stays 0). The first difference initialises the
    velocity (no start-up transient from zero); after the point was lost (coasted longer than
    ``max_coast``) the filter starts again.

    Args:
        f_c: cut-off frequency of the velocity low-pass [Hz].
        max_coast: coast time after which the point is lost [s].
    """

    def __init__(self, *, f_c: float = 5.0, max_coast: float = 0.25) -> None:
        self.f_c = positive("f_c", f_c, "Hz")
        self.max_coast = positive("max_coast", max_coast, "s")
        self._t: float | None = None
        self._z: NDArray[np.float64] | None = None
        self._v: NDArray[np.float64] | None = None
        self._first = False  # True until the first difference initialises the velocity
        self._start_clock()

    def update(self, t: float, z: ArrayLike | None, sigma: float | None = None) -> None:
        """Fold in the position ``z``, shape (n,), [m] captured at ``t`` [s]; None: not seen.

        ``sigma`` is accepted for the shape of the interface and not used.
        """
        t = float(t)
        if z is None:
            self._missing(t)
            return
        zv = np.array(z, dtype=float).ravel()
        if self._t is not None and self.lost(t):
            self._t = self._z = self._v = None
        if self._t is None or self._z is None or self._v is None:
            self._t, self._z, self._v = t, zv, np.zeros_like(zv)
            self._first = True
        elif t <= self._t:
            self._too_late()
            return
        else:
            dt = t - self._t
            v_raw = (zv - self._z) / dt
            if self._first:
                self._v, self._first = v_raw, False
            else:
                alpha = 1.0 - math.exp(-2.0 * math.pi * self.f_c * dt)
                self._v = self._v + alpha * (v_raw - self._v)
            self._t, self._z = t, zv
        self._accepted(t)

    def predict_to(self, t: float, cov: bool = False) -> PointEstimate | None:
        """The newest position and the filtered velocity (held), stamped ``t``; no covariance
        (``P`` is None). None before the first measurement."""
        if self._z is None or self._v is None:
            return None
        return PointEstimate(float(t), self._z.copy(), self._v.copy(), None)
