"""Kalman filters of tracked points: late, out-of-order and missing camera measurements.

A camera point reaches the controller ``latency`` seconds after its capture time, sometimes out of
order, sometimes missing (occluded: ``z is None``). The filters here

* fold every measurement in at its *capture time*: one older than the newest folded in is
  inserted into a stored history of ``window`` seconds and the measurements after it are
  re-applied (re-filtering); older than the window it is counted in ``too_late`` and dropped;
* predict the committed posterior to any later time (the control time) without changing it;
* gate each measurement by its squared Mahalanobis distance d^2 = y^T S^-1 y (innovation
  y = z - H x^-, its covariance S = H P^- H^T + R) against a chi-square quantile: beyond it the
  measurement is rejected (``robust = "reject"``) or weighted down (``"huber"``: its gain and
  covariance reduction scaled by w = sqrt(threshold / d^2), the Huber M-estimator's weight of an
  innovation beyond the threshold, as the Kalman update with S / w in place of S);
* coast over missing measurements (the covariance grows with the prediction) and call the point
  *lost* once it has coasted longer than ``max_coast`` [s].

:class:`PointKalman` is a filterpy ``KalmanFilter`` per point (model ``"cv"`` or ``"ca"``) on the
public replay history of :mod:`visionsync.estimation.replay`;
:class:`~visionsync.estimation.fused.FusedKalman` (its own module) fuses encoder kinematics (fast,
biased) with the camera (slow, late, unbiased) on the same history.
"""

from __future__ import annotations

import logging
import math
from functools import lru_cache
from typing import Any, Protocol

import numpy as np
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import KalmanFilter
from numpy.typing import ArrayLike, NDArray

from visionsync.errors import ConfigError
from visionsync.estimation.replay import (
    CAMERA,
    Counters,
    Entry,
    PointEstimate,
    ReplayFilter,
    choice,
    positive,
)

__all__ = ["PointEstimate", "Counters", "PointFilter", "PointKalman", "MODELS"]

log = logging.getLogger(__name__)

#: Motion models of :class:`PointKalman`, with the number of states per axis.
MODELS = {"cv": 2, "ca": 3}


class PointFilter(Protocol):
    """What an arm estimator asks of the filter of one tracked point."""

    #: Coast time after which the point is lost [s].
    max_coast: float

    @property
    def t_last(self) -> float | None:
        """Capture time of the newest accepted measurement [s]; None before the first."""

    @property
    def counters(self) -> Counters: ...

    def update(self, t: float, z: ArrayLike | None, sigma: float | None = None) -> None:
        """Fold in the measurement ``z`` [m] captured at ``t`` [s] (None: not seen)."""

    def predict_to(self, t: float, cov: bool = False) -> PointEstimate | None:
        """The estimate at ``t`` [s]; None before the first measurement."""

    def coast_time(self, t: float) -> float:
        """``t`` minus the capture time of the newest accepted measurement [s] (inf before)."""

    def lost(self, t: float) -> bool:
        """Coasted longer than ``max_coast`` at ``t`` (or never acquired)."""

    def status(self, t: float) -> str:
        """``"tracking"``, ``"coasting"`` or ``"lost"`` at ``t``."""


# --------------------------------------------------------------------------- validation
def _covariance(R: ArrayLike, n: int) -> NDArray[np.float64]:
    a = np.array(R, dtype=float)
    if a.shape != (n, n) or not np.all(np.isfinite(a)):
        raise ConfigError(f"R must be a finite ({n}, {n}) covariance [m^2], got shape {a.shape}")
    if not np.array_equal(a, a.T):
        raise ConfigError(f"R must be symmetric, got {a.tolist()}")
    eig = np.linalg.eigvalsh(a)
    if eig.min() <= 0.0:
        listed = ", ".join(f"{e:.3g}" for e in eig)
        raise ConfigError(f"R must be positive definite; eigenvalues {listed} [m^2]")
    a.setflags(write=False)
    return a


# --------------------------------------------------------------------------- PointKalman
@lru_cache(maxsize=512)
def _cv_ca(k: int, n: int, dt: float, q: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """F(dt), Q(dt) of a k-th order integrator per axis, n axes, ordered by axis (read-only)."""
    f = np.eye(k)
    for i in range(1, k):
        f += np.diag(np.full(k - i, dt**i / math.factorial(i)), i)
    F = np.kron(np.eye(n), f).astype(np.float64)
    Q: NDArray[np.float64] = Q_continuous_white_noise(k, dt, q, block_size=n, order_by_dim=True)
    F.setflags(write=False)
    Q.setflags(write=False)
    return F, Q


class PointKalman(ReplayFilter):
    """A filterpy ``KalmanFilter`` of one point's n-D position, with history and gating.

    State per axis [x, x'] (``"cv"``) or [x, x', x''] (``"ca"``), ordered by axis. The process noise
    is the white-noise derivative of the highest state (white acceleration for ``"cv"``, white jerk
    for ``"ca"``) of spectral density ``q``, discretised exactly over each step by filterpy's
    ``Q_continuous_white_noise`` (e.g. Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]] per axis for cv).
    This departs from the piecewise-constant ``Q_discrete_white_noise``: here dt varies (frame
    jitter, re-filtering, predictions to any control time) and the continuous model composes
    (two steps of dt/2 give exactly the covariance of one step of dt), the discrete one does not.

    Args:
        model: ``"cv"`` (constant velocity) or ``"ca"`` (constant acceleration).
        dim: number of position axes n.
        q: spectral density of the process noise per axis: [m^2/s^3] (cv) or [m^2/s^5] (ca).
        sigma: configured measurement 1-sigma per axis [m]; None: each measurement's own sigma.
        R: configured measurement covariance, shape (n, n), [m^2] (instead of ``sigma``).
        window: history length [s]: a measurement captured more than ``window`` before the newest
            one folded in is counted in ``too_late`` and dropped; later ones are re-filtered in.
        max_coast: coast time [s] after which the point is lost (include the camera latency and
            a frame period); the next measurement then re-initialises the filter.
        gate: chi-square probability of the gate (0.9999: threshold chi2.ppf(0.9999, n)); None:
            no gating. The first 2 (cv) or 3 (ca) measurements after an initialisation pass
            ungated: until then the velocity (acceleration) is not observed, only assumed zero,
            and a target faster than ~3 ``v0_sigma`` would be gated out for ever.
        robust: beyond the gate, ``"reject"`` the measurement or weight it down (``"huber"``);
            ``"none"``: no gate.
        v0_sigma: initial velocity 1-sigma [m/s] (the velocity starts at zero).
        a0_sigma: initial acceleration 1-sigma [m/s^2] (``"ca"`` only; starts at zero).
    """

    def __init__(
        self,
        model: str = "cv",
        *,
        dim: int = 2,
        q: float = 1.0,
        sigma: float | None = None,
        R: ArrayLike | None = None,
        window: float = 0.5,
        max_coast: float = 0.25,
        gate: float | None = 0.9999,
        v0_sigma: float = 1.0,
        a0_sigma: float = 10.0,
        robust: str = "reject",
    ) -> None:
        self.model = choice("model", model, MODELS)
        if isinstance(dim, bool) or not isinstance(dim, int) or dim < 1:
            raise ConfigError(f"dim must be a positive integer, got {dim!r}")
        super().__init__(window, max_coast, gate, dim, robust)
        self.dim, self._k = dim, MODELS[model]
        self.q = positive("q", q, "m^2/s^3" if model == "cv" else "m^2/s^5")
        if sigma is not None and R is not None:
            raise ConfigError("give sigma or R, not both")
        self._R: NDArray[np.float64] | None = None
        if sigma is not None:
            self._R = _covariance(np.eye(dim) * positive("sigma", sigma, "m") ** 2, dim)
        elif R is not None:
            self._R = _covariance(R, dim)
        init = [0.0, positive("v0_sigma", v0_sigma, "m/s") ** 2]
        if self._k == 3:
            init.append(positive("a0_sigma", a0_sigma, "m/s^2") ** 2)
        self._init_var = np.array(init)
        self._pos = np.arange(dim) * self._k  # state indices of the positions
        self._kf = KalmanFilter(dim_x=dim * self._k, dim_z=dim)
        self._kf.H = np.zeros((dim, dim * self._k))
        self._kf.H[np.arange(dim), self._pos] = 1.0
        self._H = self._kf.H
        self._since_init = 0  # measurements accepted since the filter was (re)initialised

    def _meas_cov(self, t: float, sigma: float | None) -> NDArray[np.float64]:
        if self._R is not None:
            return self._R
        if sigma is None or not (math.isfinite(sigma) and sigma > 0):
            raise ConfigError(
                f"measurement at t = {t:.6f} s has no finite positive sigma ({sigma!r}) "
                "and the filter has no configured sigma or R"
            )
        return np.eye(self.dim) * (sigma * sigma)

    def update(self, t: float, z: ArrayLike | None, sigma: float | None = None) -> None:
        """Fold in the position ``z``, shape (n,), [m] captured at ``t`` [s]; None keeps the prior.

        ``sigma`` [m] is the measurement's 1-sigma per axis (ignored when the filter has a
        configured ``sigma``/``R``).
        """
        t = float(t)
        if z is None:
            self._missing(t)
            return
        zv = np.asarray(z, dtype=float).reshape(self.dim)
        e = Entry(t, CAMERA, zv, self._meas_cov(t, sigma))
        if self._hist and self.lost(t):
            log.info("point filter re-initialised at t = %.4f s after coasting %.3f s", t, self.coast_time(t))
            self._reset()
        ok = self._insert(e, gate=self._since_init >= self._k)
        if ok:
            self._n[0] += 1
            self._since_init += 1
        self._camera_result(t, ok)

    def _reset(self) -> None:
        super()._reset()
        self._since_init = 0

    def _initialize(self, e: Entry) -> None:
        k, n = self._k, self.dim
        x = np.zeros(n * k)
        x[self._pos] = e.z
        P = np.diag(np.tile(self._init_var, n))
        P[np.ix_(self._pos, self._pos)] = e.R  # the position covariance is the measurement's
        e.x, e.P = x, P

    def _fold(
        self, x: NDArray[np.float64], P: NDArray[np.float64], dt: float, e: Entry, gate: bool,
        u: Any = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        F, Q = _cv_ca(self._k, self.dim, dt, self.q)
        kf = self._kf
        kf.x, kf.P = x, P
        kf.predict(F=F, Q=Q)
        R = e.R
        if gate or e.weigh:
            y = e.z - self._H @ kf.x
            HPH = self._H @ kf.P @ self._H.T
            w = self._outlier(e, float(y @ np.linalg.solve(HPH + R, y)), gate)
            if w == 0.0:
                return None
            if w < 1.0:  # S / w: R / w + (1 / w - 1) H P H^T
                R = R / w + (1.0 / w - 1.0) * HPH
        kf.update(e.z, R=R)
        x_post: NDArray[np.float64] = kf.x
        P_post: NDArray[np.float64] = kf.P
        return x_post, P_post

    def predict_to(self, t: float, cov: bool = False) -> PointEstimate | None:
        """The estimate at ``t`` [s] (>= the newest capture time folded in) from the posterior.

        The committed posterior is not changed. The mean costs a few flops (x + x' dt
        (+ x'' dt^2 / 2)); ``cov=True`` adds P(t) = F P F^T + Q. None before the first measurement.
        """
        at = self._posterior_to(t)
        if at is None:
            return None
        post, dt = at
        xr = post.x.reshape(self.dim, self._k)
        if self._k == 2:
            p, v = xr[:, 0] + dt * xr[:, 1], xr[:, 1].copy()
        else:
            p = xr[:, 0] + dt * xr[:, 1] + (0.5 * dt * dt) * xr[:, 2]
            v = xr[:, 1] + dt * xr[:, 2]
        P = None
        if cov:
            F, Q = _cv_ca(self._k, self.dim, max(dt, 0.0), self.q)
            P = F @ post.P @ F.T + Q
        return PointEstimate(float(t), p, v, P)
