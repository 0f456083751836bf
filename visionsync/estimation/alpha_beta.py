"""The α-β tracker: a fixed-gain filter of one camera point, the steady state of
:class:`~visionsync.estimation.kalman.PointKalman`'s constant-velocity filter
(``estimator.kind = "alpha_beta"``, :mod:`visionsync.kinds.alpha_beta`).

Per axis, at a frame captured T after the last one folded in,

    x⁻ = x + T v,   v⁻ = v,   r = z − x⁻,   x = x⁻ + α r,   v = v⁻ + (β / T) r,

with α = K₀ and β = T K₁ the gain K = P H' (H P H' + σ²)⁻¹ of the prior covariance P that solves
the discrete algebraic Riccati equation of the ``cv`` model,

    P = F P F' − F P H' (H P H' + σ²)⁻¹ H P F' + Q,   F = [[1, T], [0, 1]],   H = [1, 0],
    Q = q [[T³/3, T²/2], [T²/2, T]]

(``q`` a continuous spectral density [m²/s³], so Kalata's closed form of the discrete white-noise
acceleration model does not apply; σ the configured 1-σ or each frame's own). So, on frames at a
steady rate and σ, the Kalman filter's estimate converges to the tracker's
(``tests/test_alpha_beta.py``: within 1e-9 σ after ten frames at 60 Hz). The tracker keeps no
covariance and no history, its gains computed once per (T, σ), T to the nanosecond and each
frame's own σ to 3 significant digits (a configured σ as it is): the cost of a fixed-gain filter,
at the price of a start from two frames (the newest position and their difference, no prior to
weigh them against), of late frames (one captured before the newest folded in is counted too
late, where the Kalman filter re-filters its window) and of any gate. ``predict_to`` carries the
newest estimate to the control time at constant velocity, which compensates the camera's latency
as the Kalman filter's prediction does.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import solve_discrete_are

from visionsync.errors import ConfigError
from visionsync.estimation.lost import CoastClock
from visionsync.estimation.replay import PointEstimate, positive

__all__ = ["AlphaBetaTracker", "steady_gains"]


@lru_cache(maxsize=256)
def steady_gains(T: float, q: float, sigma: float) -> tuple[float, float]:
    """(α, β) of the constant-velocity Kalman filter in its steady state (see the module) for
    frames ``T`` [s] apart, spectral density ``q`` [m²/s³] and measurement 1-σ ``sigma`` [m]."""
    F = np.array([[1.0, T], [0.0, 1.0]])
    H = np.array([[1.0], [0.0]])
    Q = q * np.array([[T**3 / 3.0, T**2 / 2.0], [T**2 / 2.0, T]])
    P = solve_discrete_are(F.T, H, Q, np.array([[sigma * sigma]]))  # the prior covariance
    K = P[:, 0] / (P[0, 0] + sigma * sigma)
    return float(K[0]), float(T * K[1])


class AlphaBetaTracker(CoastClock):
    """The α-β tracker of one point (see the module): the :class:`~visionsync.estimation.kalman.
    PointFilter` interface.

    Args:
        q: white-noise acceleration spectral density [m²/s³].
        sigma: the measurement 1-σ per axis [m]; None: each measurement's own.
        max_coast: coast time after which the point is lost [s] (the next frame starts again).
    """

    def __init__(self, *, q: float, sigma: float | None = None, max_coast: float = 0.25) -> None:
        self.q = positive("q", q, "m^2/s^3")
        self.sigma = None if sigma is None else positive("sigma", sigma, "m")
        self.max_coast = positive("max_coast", max_coast, "s")
        self._t: float | None = None
        self._x: NDArray[np.float64] | None = None
        self._v: NDArray[np.float64] | None = None
        self._frames = 0  # folded in since the start: the velocity is the first difference at 2
        self._start_clock()

    @property
    def t_posterior(self) -> float | None:
        """The time of the newest estimate folded in [s] (the capture time of the newest frame):
        where ``velocity = "encoder"`` carries it from by the encoders."""
        return self._t

    def update(self, t: float, z: ArrayLike | None, sigma: float | None = None) -> None:
        """Fold in the position ``z``, shape (n,), [m] captured at ``t`` [s] (None: not seen), of
        1-σ ``sigma`` [m] where none is configured."""
        t = float(t)
        if z is None:
            self._missing(t)
            return
        zv = np.array(z, dtype=float).ravel()
        if self._t is not None and self.lost(t):
            self._t = self._x = self._v = None
        if self._t is None or self._x is None or self._v is None:
            self._t, self._x, self._v, self._frames = t, zv, np.zeros_like(zv), 1
        elif t <= self._t:
            self._too_late()
            return
        else:
            T = t - self._t
            if self._frames == 1:  # two frames: the newest position, their difference
                self._v, self._x = (zv - self._x) / T, zv
            else:
                alpha, beta = steady_gains(round(T, 9), self.q, self._sigma(sigma))  # T to the ns
                x_prior = self._x + T * self._v
                r = zv - x_prior
                self._x, self._v = x_prior + alpha * r, self._v + (beta / T) * r
            self._t, self._frames = t, self._frames + 1
        self._accepted(t)

    def _sigma(self, sigma: float | None) -> float:
        """The configured σ as it is, else the frame's own to 3 significant digits (the gains' cache)."""
        if self.sigma is not None:
            return self.sigma
        if sigma is None or not (math.isfinite(sigma) and sigma > 0):
            raise ConfigError(f"the α-β tracker needs a measurement 1-σ > 0 [m]: none configured, the "
                              f"measurement gave {sigma!r}")
        return float(f"{sigma:.3g}")

    def predict_to(self, t: float, cov: bool = False) -> PointEstimate | None:
        """The newest estimate carried to ``t`` at constant velocity; no covariance (``P`` None)."""
        if self._t is None or self._x is None or self._v is None:
            return None
        return PointEstimate(float(t), self._x + (t - self._t) * self._v, self._v.copy(), None)
