"""Encoder kinematics and camera in one Kalman filter: the ``fused`` feedback mode.

The encoder kinematics FK(q_enc) arrive every control tick, precise but biased (the arm's path
is planned from a hand-measured base pose); the camera arrives late and slow but unbiased. One
linear filter of [x, v, b] per axis folds both in at their capture times on the history of
:mod:`~visionsync.estimation.replay` (late frames re-filtered, encoder samples re-applied after
them), so the bias b is estimated and x is the camera-consistent position at the control time.
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.common import Q_continuous_white_noise
from numpy.typing import ArrayLike, NDArray

from visionsync.errors import ConfigError
from visionsync.estimation.replay import (
    CAMERA,
    ENCODER,
    Entry,
    PointEstimate,
    ReplayFilter,
    camera_variance,
    positive,
)

__all__ = ["FusedKalman"]


# --------------------------------------------------------------------------- FusedKalman
# One axis of [x, v, b]: F = [[1, dt, 0], [0, 1, 0], [0, 0, 1]], Q = [[q dt^3/3, q dt^2/2, 0],
# [q dt^2/2, q dt, 0], [0, 0, q_b dt]]; P kept as its upper triangle (p00, p01, p02, p11, p12, p22).
_Cov6 = tuple[float, float, float, float, float, float]
_State = tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]  # (x, v, b), n axes each


def _cov3(P: _Cov6) -> NDArray[np.float64]:
    p00, p01, p02, p11, p12, p22 = P
    return np.array([[p00, p01, p02], [p01, p11, p12], [p02, p12, p22]])


class FusedKalman(ReplayFilter):
    """Encoder kinematics and camera in one linear Kalman filter of [x, v, b] per axis.

    The encoder kinematics x_enc = FK(q_enc), read as believed-base coordinates, is x + b (the base
    pose that places the arm is hand-measured; b drifts as a random walk): H_enc = [1 0 1], every
    tick. The camera measures x: H_cam = [1 0 0], folded in at its capture time by re-filtering the
    history, the encoder samples after it re-applied. Every axis has the same F, Q, H and (isotropic)
    R, so one 3x3 covariance serves all axes and the gain is a scalar division: the filter runs on
    Python floats, not filterpy (1 kHz plus a latency's worth of replayed samples per camera frame,
    where NumPy's per-call cost on 3x3 matrices would dominate). The update is the textbook
    P - K S K^T on the symmetric triangle (well conditioned for the noise ratios of a camera and
    an encoder; the tests check P stays positive definite).

    Args:
        dim: number of position axes n.
        q: spectral density of the white acceleration [m^2/s^3].
        q_bias: spectral density of the bias random walk [m^2/s].
        sigma_enc: 1-sigma of the encoder kinematics per axis [m].
        sigma: configured camera 1-sigma per axis [m]; None: each measurement's own sigma.
        bias_sigma0: prior 1-sigma of the bias [m] (the bias starts at zero).
        v0_sigma: initial velocity 1-sigma [m/s].
        window, max_coast, gate, robust: as :class:`PointKalman` (coasting and gating concern the
            camera; after the camera was lost its next measurement is taken without the gate).
    """

    def __init__(
        self,
        *,
        dim: int = 2,
        q: float = 1.0,
        q_bias: float = 1e-10,
        sigma_enc: float = 1e-5,
        sigma: float | None = None,
        bias_sigma0: float = 0.02,
        v0_sigma: float = 1.0,
        window: float = 0.5,
        max_coast: float = 0.25,
        gate: float | None = 0.9999,
        robust: str = "reject",
    ) -> None:
        if isinstance(dim, bool) or not isinstance(dim, int) or dim < 1:
            raise ConfigError(f"dim must be a positive integer, got {dim!r}")
        super().__init__(window, max_coast, gate, dim, robust)
        self.dim = dim
        self.q = positive("q", q, "m^2/s^3")
        self.q_bias = positive("q_bias", q_bias, "m^2/s")
        self._r_enc = positive("sigma_enc", sigma_enc, "m") ** 2
        self._r_cam = None if sigma is None else positive("sigma", sigma, "m") ** 2
        self._b0 = positive("bias_sigma0", bias_sigma0, "m") ** 2
        self._v0 = positive("v0_sigma", v0_sigma, "m/s") ** 2

    def update(self, t: float, z: ArrayLike | None, sigma: float | None = None) -> None:
        """Fold in the camera position ``z``, shape (n,), [m] captured at ``t`` [s]; None: not seen."""
        t = float(t)
        if z is None:
            self._missing(t)
            return
        e = Entry(t, CAMERA, self._vec(z), camera_variance(t, sigma, self._r_cam))
        ok = self._insert(e, gate=not self.lost(t))
        if ok:
            self._n[0] += 1
        self._camera_result(t, ok)

    def update_encoder(self, t: float, z: ArrayLike) -> None:
        """Fold in the encoder kinematics FK(q_enc), shape (n,), [m] at capture time ``t`` [s]."""
        self._insert(Entry(float(t), ENCODER, self._vec(z), self._r_enc), gate=False)

    def _vec(self, z: ArrayLike) -> tuple[float, ...]:
        v = tuple(float(c) for c in np.asarray(z, dtype=float).ravel())
        if len(v) != self.dim:
            raise ValueError(f"expected a position of {self.dim} axes, got {len(v)}")
        return v

    def _initialize(self, e: Entry) -> None:
        # Bias prior N(0, b0), position diffuse: one measurement gives x = z (camera) or
        # x = z - b (encoder, so var x = r + b0 and cov(x, b) = -b0).
        zero = (0.0,) * self.dim
        e.x = (e.z, zero, zero)
        if e.kind == ENCODER:
            e.P = (e.R + self._b0, 0.0, -self._b0, self._v0, 0.0, self._b0)
        else:
            e.P = (e.R, 0.0, 0.0, self._v0, 0.0, self._b0)

    def _fold(
        self, x: _State, P: _Cov6, dt: float, e: Entry, gate: bool, u: object = None
    ) -> tuple[_State, _Cov6] | None:
        p00, p01, p02, p11, p12, p22 = P
        qdt = self.q * dt
        p00 += dt * (2.0 * p01 + dt * p11) + qdt * dt * dt / 3.0
        p01 += dt * p11 + 0.5 * qdt * dt
        p02 += dt * p12
        p11 += qdt
        p22 += self.q_bias * dt
        xs = [xi + dt * vi for xi, vi in zip(x[0], x[1])]
        vs, bs = x[1], x[2]
        r = e.R
        if e.kind == CAMERA:  # h = [1 0 0]
            h0, h1, h2 = p00, p01, p02
            ys = [zi - xi for zi, xi in zip(e.z, xs)]
        else:  # h = [1 0 1]
            h0, h1, h2 = p00 + p02, p01 + p12, p02 + p22
            ys = [zi - xi - bi for zi, xi, bi in zip(e.z, xs, bs)]
        s = (h0 + h2 if e.kind == ENCODER else h0) + r
        if gate or e.weigh:  # every axis has the same S: d^2 = |y|^2 / s
            w = self._outlier(e, sum(y * y for y in ys) / s, gate)
            if w == 0.0:
                return None
            s /= w
        k0, k1, k2 = h0 / s, h1 / s, h2 / s
        X = (
            tuple(xi + k0 * y for xi, y in zip(xs, ys)),
            tuple(vi + k1 * y for vi, y in zip(vs, ys)),
            tuple(bi + k2 * y for bi, y in zip(bs, ys)),
        )
        P6 = (p00 - k0 * h0, p01 - k0 * h1, p02 - k0 * h2, p11 - k1 * h1, p12 - k1 * h2, p22 - k2 * h2)
        return X, P6

    def predict_to(self, t: float, cov: bool = False) -> PointEstimate | None:
        """Position x and velocity v at ``t`` [s] from the posterior (not changed); None before any
        measurement. ``cov=True`` adds the 3x3 covariance of [x, v, b] (every axis)."""
        at = self._posterior_to(t)
        if at is None:
            return None
        post, dt = at
        xs, vs, _ = post.x
        P = None
        if cov:
            d = max(dt, 0.0)
            F = np.array([[1.0, d, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
            Q = np.zeros((3, 3))
            Q[:2, :2] = Q_continuous_white_noise(2, d, self.q)
            Q[2, 2] = self.q_bias * d
            P = F @ _cov3(post.P) @ F.T + Q
        return PointEstimate(float(t), np.array([xi + dt * vi for xi, vi in zip(xs, vs)]), np.array(vs), P)

    @property
    def bias(self) -> NDArray[np.float64] | None:
        """Estimated bias b of the encoder kinematics, shape (n,), [m]; None before any measurement."""
        post = self._posterior()
        return None if post is None else np.array(post.x[2])

    @property
    def bias_sigma(self) -> float:
        """Posterior 1-sigma of each axis of the bias [m] (inf before any measurement)."""
        post = self._posterior()
        return math.inf if post is None else math.sqrt(post.P[5])
