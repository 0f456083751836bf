"""A Kalman filter of an arm's joint state that knows the arm's dynamics and the torque applied.

The state is x = [q1, q2, q1', q2', d1, d2] (joint angles [rad], rates [rad/s], a joint-torque
disturbance [N m]) and, for the ``fused`` mode, also the bias b = [b_x, b_y] [m] of the camera
points against the kinematics of the believed base frame (the hand-measured base's error, as
:class:`~visionsync.estimation.fused.FusedKalman` estimates it). Between measurements it follows
the nominal rigid-body dynamics D(q) q'' + C(q, q') q' + g(q) = τ + d with the torque τ the
controller applied (zero-order hold), d a random walk of spectral density ``q_torque``
[N² m²/s]: :mod:`visionsync.dynamics.transition` holds the step and its Jacobian. It is an
extended Kalman filter: the covariance is propagated through F = ∂x⁺/∂x, the camera's marker
points are the nonlinear forward kinematics (elbow, end effector, plus b), the encoders measure q.

Correlated camera errors (``error_slots``): where a measurement carries its error's parts
(:class:`~visionsync.measurements.PointError`, from the camera's measured error model), the part
correlated between frames is a state of its own per camera point, e = [e_x, e_y] [m], a
first-order Gauss-Markov process over the marker's image motion: from the point's previous frame
to this one, e <- rho e with rho = exp(-(d / corr_px)^2), d the marker's image motion between them,
and var e <- rho^2 var e + (1 - rho^2) corr_sigma^2 (a still marker keeps its error, one that moved
far has a fresh one). The measurement is h(x) + e + w with w the white part (R = white_sigma^2).
A filter that took such errors as white would trust the frames of a slow marker as independent
(Bar-Shalom, Li & Kirubarajan, sec. 8.2: the augmented state is the exact treatment).

Late measurements: the filter keeps, for every control tick within ``window``, its prior and the
torque applied from that tick on (a *tick* entry, :meth:`DynamicsKalman.predict` and
:meth:`DynamicsKalman.command`), beside the measurements folded in. A frame captured at t_c that
arrives later is inserted at t_c and the ticks and measurements after it are folded again with
their stored torques (the re-filtering history of :mod:`visionsync.estimation.replay`, extended to
a filter with an input). A frame older than the window is counted ``too_late`` and dropped.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from visionsync.dynamics.arm import fk_from_trig, jacobian_from_trig
from visionsync.dynamics.transition import (
    NominalModel,
    point,
    point_jacobian,
    transition_jacobian,
    transition_series_rows,
    transition_step,
)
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
from visionsync.measurements import PointError

__all__ = ["DynamicsKalman", "JointEstimate", "TICK", "ELBOW", "NIS_CHANNELS", "estimate_channels"]

#: Entry kinds besides CAMERA (the end effector) and ENCODER: a control tick, the elbow point.
TICK, ELBOW = 2, 3
#: The columns of one row of the ``nis`` stream: capture time [s], arm index, sensor (0 camera,
#: 1 encoder), point (0 elbow, 1 end effector, -1 the joints), NIS, its degrees of freedom.
NIS_CHANNELS = (("t", "s"), ("arm", "index"), ("sensor", "0 camera, 1 encoder"),
                ("point", "0 elbow, 1 ee, -1 joints"), ("value", ""), ("dof", ""))

_ZERO2 = (0.0, 0.0)


def estimate_channels(bias: bool) -> list[tuple[str, tuple[int, ...], str]]:
    """The columns of one row of a filter's ``estimate_log``: (name, shape, unit)."""
    n = 8 if bias else 6
    names = "q, q_dot, d" + (", b" if bias else "")
    return [("t", (), "s"), ("arm", (), "index"), ("x", (n,), f"[{names}]"),
            ("P", (n * (n + 1) // 2,), f"upper triangle of the covariance of [{names}], row by row")]


#: The white part's variance at least [m^2] (1 um): a noise-free camera's frames are no exact fact.
MIN_WHITE_VARIANCE = 1e-12


class _CameraError(NamedTuple):
    """What a camera entry keeps of its error's parts (:class:`~visionsync.measurements.PointError`):
    its error state's index (None: none), pixel [px], correlation length [px], the correlated
    part's variance [m^2], rho to the slot's previous frame, the white part's tail (share,
    variance [m^2])."""

    slot: int | None
    u: float
    v: float
    corr_px: float
    corr_var: float
    rho: float
    tail_p: float
    tail_var: float


def _rho(prev: Entry | None, u: float, v: float, corr_px: float) -> float:
    """exp(-(d / corr_px)^2) of the image motion d from ``prev``'s pixel to (u, v); 0 without
    ``prev`` (the measured model's correlation of successive frames,
    :mod:`visionsync.calibration.error_model`)."""
    if prev is None or corr_px <= 0.0:
        return 0.0
    d = math.hypot(u - prev.aux.u, v - prev.aux.v)
    return math.exp(-((d / corr_px) ** 2))


def _mixture_weight(y0: float, y1: float, s00: float, s01: float, s11: float, r: float, tail_p: float,
                    tail_var: float) -> float:
    """1 - pi, pi the probability that innovation y (its covariance S with the white variance ``r``)
    comes from the tail (S_t = S + (tail_var - r) I) of share ``tail_p`` (see the class)."""
    if tail_p <= 0.0 or tail_var <= r:
        return 1.0
    extra = tail_var - r
    t00, t11 = s00 + extra, s11 + extra
    det_s, det_t = s00 * s11 - s01 * s01, t00 * t11 - s01 * s01
    d_s = (s11 * y0 * y0 - 2.0 * s01 * y0 * y1 + s00 * y1 * y1) / det_s
    d_t = (t11 * y0 * y0 - 2.0 * s01 * y0 * y1 + t00 * y1 * y1) / det_t
    # log of (1 - p) N_core / (p N_tail), each N = exp(-d/2) / (2 pi sqrt(det))
    log_odds = math.log((1.0 - tail_p) / tail_p) - 0.5 * (d_s - d_t) - 0.5 * math.log(det_s / det_t)
    return 1.0 / (1.0 + math.exp(-log_odds)) if log_odds > -700.0 else 0.0


def _gauss_markov(x: tuple[float, ...], P: NDArray[np.float64], aux: _CameraError
                  ) -> tuple[tuple[float, ...], NDArray[np.float64]]:
    """The error state at ``aux.slot`` carried to this frame: e <- rho e, its rows and columns of P
    times rho, its variance plus (1 - rho^2) corr_sigma^2 (see the module)."""
    k, rho, var = aux.slot, aux.rho, aux.corr_var
    assert k is not None
    xs = list(x)
    xs[k] *= rho
    xs[k + 1] *= rho
    P = P.copy()
    P[k:k + 2, :] *= rho
    P[:, k:k + 2] *= rho
    fresh = (1.0 - rho * rho) * var
    P[k, k] += fresh
    P[k + 1, k + 1] += fresh
    return tuple(xs), P


class _Pending(NamedTuple):
    """A covariance not yet propagated (a control tick without a measurement): ``P`` at ``t``
    [s] with the mean ``x``, ``steps`` model steps since, the first under the torque ``u``."""

    P: NDArray[np.float64]
    x: tuple[float, ...]
    t: float
    u: tuple[float, float] | None
    steps: int


_new = tuple.__new__  # _new(_Pending, (P, x, t, u, steps)): a _Pending without its __new__'s frame


def _pending(P: Any, x: Any, t: float, u: Any, step: int) -> Any:
    """The covariance left pending after ``step`` (0 or 1) more model steps from ``t`` [s] under
    ``u``: a posterior ``P`` (with its mean ``x``) starts a :class:`_Pending`; a pending one counts
    the step, keeping the torque of its first."""
    if type(P) is _Pending:
        return _new(_Pending, (P[0], P[1], P[2], u if P[3] is None else P[3], P[4] + 1)) if step else P
    return _new(_Pending, (P, x, t, u if step else None, step))


class JointEstimate(NamedTuple):
    """The filter's estimate at time ``t``.

    Attributes:
        t: time [s].
        q: joint angles, shape (2,), [rad].
        q_dot: joint rates, shape (2,), [rad/s].
        d: joint-torque disturbance, shape (2,), [N m].
        b: camera-point bias, shape (2,), [m] (None without the bias state).
        P: covariance of the state, shape (n, n) in the order [q, q', d, (b)] (None unless asked).
    """

    t: float
    q: tuple[float, float]
    q_dot: tuple[float, float]
    d: tuple[float, float]
    b: tuple[float, float] | None = None
    P: NDArray[np.float64] | None = None


class DynamicsKalman(ReplayFilter):
    """Extended Kalman filter of [q, q', d (, b)] driven by the applied torque (see the module).

    Args:
        model: the nominal dynamics and kinematics (:func:`~visionsync.dynamics.transition.nominal_model`).
        q_torque: spectral density of the disturbance's random walk [N² m²/s].
        q0: prior mean of the joint angles [rad] (the arm's start-up configuration); the rates,
            the disturbance and the bias start at zero.
        q0_sigma, v0_sigma, d0_sigma: prior 1-sigma of q [rad], q' [rad/s], d [N m].
        bias: estimate the camera-point bias b (the ``fused`` mode).
        bias_sigma0: prior 1-sigma of b [m]; q_bias: its random walk [m²/s].
        sigma: configured camera 1-sigma per axis [m]; None: each measurement's own.
        sigma_enc: 1-sigma of an encoder angle [rad].
        encoder_period: the shortest time between two encoder readings folded in [s] (0: every
            one); the others are skipped. A reading carries q to a few µrad, which is what the
            model's own prediction adds over a few milliseconds: folding every 1 kHz reading (and
            again at every replay of a late frame) costs about twice as much per tick for nothing
            the controller sees.
        window: history kept for late measurements [s].
        max_coast: camera coast time after which the arm is lost [s] (the model keeps predicting;
            the next frame is folded in without the gate).
        gate: chi-square probability of the camera gate (None: none).
        error_slots: the camera points whose correlated error is a state (see the module), as
            (camera, point) with point 0 the elbow, 1 the end effector; a measurement of one of
            them that carries its error's parts is folded with it.
        robust: ``"mixture"`` (the default): a camera point that carries its error's tail (the
            measured model's, :class:`~visionsync.measurements.PointError`) is weighted by the
            probability that it is not from the tail, 1 - pi with pi = p N(y; S_t) / (p N(y; S_t) +
            (1 - p) N(y; S)), S_t the innovation covariance with the tail's variance in place of the
            white part's (a point without one: as ``"huber"``); ``"huber"`` weights a point beyond
            the gate down, ``"reject"`` refuses it, ``"none"`` ignores the gate. A filter that
            predicts with a model sees a model error as innovations beyond the gate: refusing those
            frames lets the prediction drift until the arm is lost (measured: a model 50 % heavy or
            light holds the pot carry without the gate and loses both arms within 0.35 s with
            ``"reject"`` at 0.9999); a weight only slows what such a frame moves, and the tail's acts
            only where the camera has a tail. The encoders are never gated.

    Attributes:
        nis_log: where each measurement's normalized innovation squared is appended (a flat list
            of :data:`NIS_CHANNELS` rows, once per measurement, at its first folding); None: not
            logged.
        nis_arm: the arm index written in those rows.
        estimate_log: where every ``estimate_every``-th control tick's estimate is appended (rows
            of :func:`estimate_channels`: time, arm, the state, its covariance's upper triangle);
            None: not logged.
    """

    def __init__(
        self,
        model: NominalModel,
        *,
        q_torque: float = 1.0,
        q0: tuple[float, float] = _ZERO2,
        q0_sigma: float = 0.05,
        v0_sigma: float = 0.01,
        d0_sigma: float = 1.0,
        bias: bool = False,
        bias_sigma0: float = 0.02,
        q_bias: float = 1e-10,
        sigma: float | None = None,
        sigma_enc: float = 3.5e-6,
        encoder_period: float = 0.005,
        window: float = 0.5,
        max_coast: float = 0.25,
        gate: float | None = None,
        robust: str = "mixture",
        error_slots: Sequence[tuple[str, int]] = (),
    ) -> None:
        super().__init__(window, max_coast, gate, 2, robust)
        if not isinstance(model, NominalModel):
            raise ConfigError(f"model must be a NominalModel, got {type(model).__name__}")
        self.model = model
        self.q_torque = positive("q_torque", q_torque, "N^2 m^2/s")
        self.bias = bool(bias)
        self.base_n = 8 if self.bias else 6
        self.slots = {(str(c), int(w)): self.base_n + 2 * k for k, (c, w) in enumerate(error_slots)}
        self.n = self.base_n + 2 * len(self.slots)
        self.q_bias = positive("q_bias", q_bias, "m^2/s")
        self._r_cam = None if sigma is None else positive("sigma", sigma, "m") ** 2
        self._r_enc = positive("sigma_enc", sigma_enc, "rad") ** 2
        if isinstance(encoder_period, bool) or not isinstance(encoder_period, (int, float)) or not (
            math.isfinite(encoder_period) and encoder_period >= 0
        ):
            raise ConfigError(f"encoder_period must be a finite number >= 0 [s], got {encoder_period!r}")
        self.encoder_period = float(encoder_period)
        self._t_enc = -math.inf  # capture time of the newest encoder reading folded in
        var = [positive("q0_sigma", q0_sigma, "rad") ** 2] * 2
        var += [positive("v0_sigma", v0_sigma, "rad/s") ** 2] * 2
        var += [positive("d0_sigma", d0_sigma, "N m") ** 2] * 2
        if self.bias:
            var += [positive("bias_sigma0", bias_sigma0, "m") ** 2] * 2
        var += [0.0] * (2 * len(self.slots))  # each error state's prior comes with its first frame (rho 0)
        self._P0 = np.diag(var)
        q0 = (float(q0[0]), float(q0[1]))
        if not all(math.isfinite(v) for v in q0):
            raise ConfigError(f"q0 must be finite, got {q0}")
        self._x0 = (*q0, 0.0, 0.0, 0.0, 0.0) + (0.0,) * (self.n - 6)
        self._iu = np.triu_indices(self.base_n)
        self._step = transition_step(model)  # transition(model, x, u, h), its constants bound
        n = self.n
        self._eye = np.eye(n)
        self._zeros = np.zeros((n, n))
        # flat indices of Φ's rows of q and q' (their first six columns), of Q's [q, q', d] block
        # and the bias' diagonal
        self._phi_at = np.array([i * n + j for i in range(4) for j in range(6)])
        self._q_at = np.array([i * n + j for i in range(6) for j in range(6)]
                              + ([6 * n + 6, 7 * n + 7] if self.bias else []))
        self.nis_log: list[float] | None = None
        self.nis_arm = 0
        self.estimate_log: list[float] | None = None
        self.estimate_every = 10
        self._ticks = 0

    # -- the input and the ticks
    def predict(self, t: float) -> None:
        """Keep the prior at the control tick ``t`` [s] (the torque applied from it comes with
        :meth:`command`)."""
        t = float(t)
        hist = self._hist
        last = hist[-1] if hist else None
        if last is not None and last.kind == TICK and last.t == t:
            return
        e = Entry(t, TICK, None, None)
        if last is not None and t >= last.t:  # the newest entry: _insert's own path, without its search
            if self._dirty < len(hist):
                self._settle()
            folded = self._fold(last.x, last.P, t - last.t, e, False, last.u)
            assert folded is not None  # a tick is never gated out
            e.x, e.P = folded
            hist.append(e)
            times = self._times
            times.append(t)
            k = bisect_left(times, t - self.window)  # :meth:`_prune`, every entry settled
            if k > 0:
                self._anchor = hist[k - 1]
                del hist[:k], times[:k]
            self._dirty = len(hist)
        else:
            self._insert(e, gate=False)
        log = self.estimate_log
        if log is not None:
            if not self._ticks % self.estimate_every:
                e = self._hist[-1]
                log.append(t)
                log.append(float(self.nis_arm))
                bn = self.base_n
                log.extend(e.x[:bn])
                log.extend(self._covariance_at(e, t, e.x)[:bn, :bn][self._iu].tolist())
            self._ticks += 1

    def command(self, t: float, u: tuple[float, float]) -> None:
        """The torque ``u`` [N m] applied from the control tick ``t`` [s] on (zero-order hold)."""
        t = float(t)
        u = (float(u[0]), float(u[1]))
        hist = self._hist
        if hist:
            e = hist[-1]
            if e.kind == TICK and e.t == t:  # the tick just kept (:meth:`predict`): the loop's first step
                if e.z != u:
                    e.z = e.u = u
                    self._dirty = min(self._dirty, len(hist))
                return
        for j in range(len(hist) - 1, -1, -1):
            e = hist[j]
            if e.t < t:
                break
            if e.kind == TICK and e.t == t:
                if e.z != u:
                    e.z = e.u = u
                    self._dirty = min(self._dirty, j + 1)
                return
        self._insert(Entry(t, TICK, u, None), gate=False)

    # -- measurements
    def update(self, t: float, z: ArrayLike | None, sigma: float | None = None) -> None:
        """The end effector's camera point ``z`` [m] in the believed base frame captured at ``t``
        [s] (the :class:`~visionsync.estimation.kalman.PointFilter` protocol); None: not seen."""
        self.update_point(t, 1, z, sigma)

    def update_point(self, t: float, which: int, z: ArrayLike | None, sigma: float | None = None,
                     camera: str = "", error: PointError | None = None) -> None:
        """Camera point ``which`` (0: elbow, 1: end effector) ``z``, shape (2,), [m] in the believed
        base frame, captured at ``t`` [s] by ``camera``; None: not seen. Late frames are re-filtered
        in. With ``error`` (its parts) and a slot for (camera, which), the correlated part is the
        slot's state and R the white part (see the module)."""
        t = float(t)
        if z is None:
            self._missing(t)
            return
        zv = np.asarray(z, dtype=float).ravel()
        if zv.shape != (2,):
            raise ValueError(f"expected a planar point of 2 axes, got {zv.shape}")
        measured = error is not None and self._r_cam is None
        k = self.slots.get((camera, int(which))) if measured else None
        if k is None:
            r = camera_variance(t, sigma, self._r_cam)
        else:
            assert error is not None
            r = max(error.white_sigma**2, MIN_WHITE_VARIANCE)
        e = Entry(t, CAMERA if which == 1 else ELBOW, (float(zv[0]), float(zv[1])), r)
        if measured:
            assert error is not None
            self._chain(e, k, error, r)
        ok = self._insert(e, gate=not self.lost(t), defer=True)
        if ok:
            self._n[0] += 1
        self._camera_result(t, ok)

    def _chain(self, e: Entry, k: int | None, error: PointError, r: float) -> None:
        """What camera entry ``e`` keeps of its error's parts (:class:`_CameraError`): its tail, and
        with an error state at ``k``, its link to the slot's previous frame in the history (its rho
        from the image motion between them; 0 for the first) and of the slot's next frame to ``e``
        (a late frame inserted between two)."""
        tail = (error.tail_p, max(error.tail_sigma**2, r))
        if k is None:
            e.aux = _CameraError(None, error.u, error.v, error.corr_px, 0.0, 0.0, *tail)
            return
        hist = self._hist
        i = bisect_right(self._times, e.t)
        prev = None
        for j in range(i - 1, -1, -1):
            h = hist[j]
            if h.aux is not None and h.aux.slot == k:
                prev = h
                break
        rho = _rho(prev, error.u, error.v, error.corr_px)
        e.aux = _CameraError(k, error.u, error.v, error.corr_px, error.corr_sigma**2, rho, *tail)
        nxt = None
        for j in range(i, len(hist)):
            h = hist[j]
            if h.aux is not None and h.aux.slot == k:
                nxt = h
                break
        if nxt is not None:
            a = nxt.aux
            nxt.aux = a._replace(rho=_rho(e, a.u, a.v, a.corr_px))

    def update_encoder(self, t: float, q: tuple[float, float]) -> None:
        """The encoders' joint angles ``q`` [rad] captured at ``t`` [s] (skipped within
        ``encoder_period`` of the last one folded in)."""
        t = float(t)
        t_enc = self._t_enc
        if t_enc <= t < t_enc + self.encoder_period - 1e-9:
            return
        self._t_enc = t
        self._insert(Entry(t, ENCODER, (float(q[0]), float(q[1])), self._r_enc), gate=False, defer=True)

    # -- the math
    def _initialize(self, e: Entry) -> None:
        x, P = self._x0, self._P0
        if e.kind == TICK:
            e.x, e.P, e.u = x, P, e.z if e.z is not None else _ZERO2
            return
        post = self._fold(x, P, 0.0, e, False, _ZERO2)
        assert post is not None
        e.x, e.P = post

    def _fold(self, x: Any, P: Any, dt: float, e: Entry, gate: bool, u: Any = None
              ) -> tuple[Any, Any] | None:
        """Predict ``dt`` [s] under ``u`` (the mean by the model's step; the covariance left
        :class:`_Pending` at a tick), then, for a measurement, gate and update (the covariance
        propagated from its last value first, :meth:`_covariance`)."""
        if u is None:
            u = _ZERO2
        if e.kind == TICK:
            z = e.z
            e.u = z if z is not None else u
            if dt > 0.0:
                return self._step(x, u, dt), _pending(P, x, e.t - dt, u, 1)
            return x, _pending(P, x, e.t - dt, u, 0)
        e.u = u
        step = 1 if dt > 0.0 else 0
        pend = _pending(P, x, e.t - dt, u, step)
        if step:
            x = self._step(x, u, dt)
        return self._update(x, self._covariance(pend, e.t, x), e, gate)

    def _settle(self, upto: int | None = None) -> None:
        """:meth:`ReplayFilter._settle` with the control ticks' folds written in (as :meth:`_fold`'s:
        the model's step of the mean, the covariance left pending): a late frame's replay folds
        every tick after it again."""
        hist = self._hist
        end = len(hist) - 1 if upto is None else upto
        start = max(self._dirty, 1)
        if start <= end:
            step, fold = self._step, self._fold
            prev = hist[start - 1]
            x, P, u, tp = prev.x, prev.P, prev.u, prev.t
            for j in range(start, end + 1):
                cur = hist[j]
                t = cur.t
                dt = t - tp
                if u is None:
                    u = _ZERO2
                if cur.kind == TICK:
                    z = cur.z
                    cur.u = z if z is not None else u
                    if dt > 0.0:
                        P = _pending(P, x, t - dt, u, 1)
                        x = step(x, u, dt)
                    else:
                        P = _pending(P, x, t - dt, u, 0)
                else:
                    post = fold(x, P, dt, cur, False, u)
                    assert post is not None
                    x, P = post
                cur.x, cur.P = x, P
                u, tp = cur.u, t
        self._dirty = max(self._dirty, end + 1)

    def _covariance(self, pend: _Pending, t: float, x: tuple[float, ...]) -> NDArray[np.float64]:
        """The covariance at ``t`` [s] from its last value ``pend.P`` at ``pend.t``: P⁺ = Φ P Φᵀ + Q.

        One step of the model since: Φ = F, the step's own Jacobian
        (:func:`~visionsync.dynamics.transition.transition_jacobian`), and Q = q Δ on d (the
        random walk's increment over the step; what it adds to q' and q over one control period
        is O(Δ²) smaller and left to the next step). Several steps (ticks without a measurement):
        Φ = I + Δ A_c + Δ² A_c² / 2 + Δ³ A_c³ / 6 of the model linearized midway, at the mean of
        ``pend.x`` and the mean ``x`` at ``t``, under the torque of the first step, Δ = t - pend.t
        (:func:`~visionsync.dynamics.transition.transition_series`), and Q the random walk through
        the chain d -> q'' = D⁻¹ d -> q' -> q over Δ (the triple integrator's exact Q with D⁻¹
        held). The bias adds its own random walk q_bias Δ.
        """
        span = t - pend.t
        if pend.steps == 0 or span <= 0.0:
            return pend.P
        n = self.n
        u = pend.u if pend.u is not None else _ZERO2
        if pend.steps == 1:
            _, F = transition_jacobian(self.model, pend.x, u, span)
            Phi = np.array(F).reshape(n, n)
            P = Phi @ pend.P @ Phi.T
            qd = self.q_torque * span
            P[4, 4] += qd
            P[5, 5] += qd
            if self.bias:
                qb = self.q_bias * span
                P[6, 6] += qb
                P[7, 7] += qb
            return P
        x0 = pend.x
        mid = (0.5 * (x0[0] + x[0]), 0.5 * (x0[1] + x[1]), 0.5 * (x0[2] + x[2]), 0.5 * (x0[3] + x[3]),
               0.5 * (x0[4] + x[4]), 0.5 * (x0[5] + x[5]))  # the model reads x[:6]
        rows, b = transition_series_rows(self.model, mid, u, span)
        Phi = self._eye.copy()  # the identity but the rows of q and q'
        Phi.ravel()[self._phi_at] = rows
        P = Phi @ pend.P @ Phi.T
        P += self._process_noise(b, span)
        return P

    def _process_noise(self, b: tuple[float, float, float, float], span: float) -> NDArray[np.float64]:
        """Q over ``span`` [s] for D⁻¹ = ``b`` (row-major): with B = D⁻¹, W = q B Bᵀ, blocks
        [[Δ⁵/20 W, Δ⁴/8 W, Δ³/6 q B], [.., Δ³/3 W, Δ²/2 q B], [.., .., Δ q I]] and q_bias Δ I."""
        q = self.q_torque
        b11, b12, b21, b22 = b
        w11, w12, w22 = q * (b11 * b11 + b12 * b12), q * (b11 * b21 + b12 * b22), q * (b21 * b21 + b22 * b22)
        d2, d3 = span * span, span**3
        k5, k4, k3, c3, c2 = d2 * d3 / 20.0, d2 * d2 / 8.0, d3 / 3.0, q * d3 / 6.0, q * d2 / 2.0
        qs = q * span
        block = [
            k5 * w11, k5 * w12, k4 * w11, k4 * w12, c3 * b11, c3 * b12,
            k5 * w12, k5 * w22, k4 * w12, k4 * w22, c3 * b21, c3 * b22,
            k4 * w11, k4 * w12, k3 * w11, k3 * w12, c2 * b11, c2 * b12,
            k4 * w12, k4 * w22, k3 * w12, k3 * w22, c2 * b21, c2 * b22,
            c3 * b11, c3 * b21, c2 * b11, c2 * b21, qs, 0.0,
            c3 * b12, c3 * b22, c2 * b12, c2 * b22, 0.0, qs,
        ]
        if self.bias:
            qb = self.q_bias * span
            block += [qb, qb]
        Q = self._zeros.copy()  # the error states: constant between their frames
        Q.ravel()[self._q_at] = block
        return Q

    def _update(self, x: tuple[float, ...], P: NDArray[np.float64], e: Entry, gate: bool
                ) -> tuple[tuple[float, ...], NDArray[np.float64]] | None:
        """Gate and fold in the measurement of ``e`` at the prior (x, P): the encoders' angles
        (H = [I 0]) or a camera point (H = [∂point/∂q, 0, (I)]); its NIS logged at its first
        folding. P Hᵀ (n x 2) is formed without H, the 2 x 2 innovation covariance S on floats."""
        kind = e.kind
        r = e.R
        if kind == ENCODER:
            y0, y1 = e.z[0] - x[0], e.z[1] - x[1]
            PHt = P[:, :2]
            (p00, p01), (_, p11) = P[:2, :2].tolist()
            s00, s01, s11 = p00 + r, p01, p11 + r
            which = -1
        else:
            which = 1 if kind == CAMERA else 0
            if e.aux is not None and e.aux.slot is not None:
                x, P = _gauss_markov(x, P, e.aux)
            m = self.model
            q1 = x[0]
            if which:  # point and point_jacobian of the end effector, one evaluation of the sines
                q12 = q1 + x[1]
                s1, c1, s12, c12 = math.sin(q1), math.cos(q1), math.sin(q12), math.cos(q12)
                px, py = fk_from_trig(m.l1, m.l2, s1, c1, s12, c12)
                h11, h12, h21, h22 = jacobian_from_trig(m.l1, m.l2, s1, c1, s12, c12)
            else:
                px, py = point(m, 0, q1, x[1])
                h11, h12, h21, h22 = point_jacobian(m, 0, q1, x[1])
            PHt = P[:, :2] @ np.array(((h11, h21), (h12, h22)))
            added = [6] if self.bias else []
            if e.aux is not None and e.aux.slot is not None:
                added.append(e.aux.slot)
            for k in added:  # + b, + e: identity columns of H
                px, py = px + x[k], py + x[k + 1]
                PHt += P[:, k:k + 2]
            y0, y1 = e.z[0] - px, e.z[1] - py
            (g00, g01), (g10, g11) = PHt[:2].tolist()
            s00 = h11 * g00 + h12 * g10 + r
            s01 = h11 * g01 + h12 * g11
            s11 = h21 * g01 + h22 * g11 + r
            for k in added:
                (b00, b01), (_, b11) = PHt[k:k + 2].tolist()
                s00 += b00
                s01 += b01
                s11 += b11
        det = s00 * s11 - s01 * s01
        i00, i01, i11 = s11 / det, -s01 / det, s00 / det
        w0, w1 = i00 * y0 + i01 * y1, i01 * y0 + i11 * y1  # S⁻¹ y
        d2 = y0 * w0 + y1 * w1
        if e.info is None:
            e.info = d2
            log = self.nis_log
            if log is not None:
                log.extend((e.t, float(self.nis_arm), 1.0 if kind == ENCODER else 0.0, float(which), d2, 2.0))
        if kind != ENCODER and (gate or e.weigh):
            if self.robust == "mixture" and e.aux is not None and e.aux.tail_p > 0.0:
                w = _mixture_weight(y0, y1, s00, s01, s11, r, e.aux.tail_p, e.aux.tail_var)
                if gate:
                    e.weigh = True
                    self._n[4] += w < 0.5  # counted where the tail is the likelier
            else:
                w = self._outlier(e, d2, gate)
            if w == 0.0 and self.robust == "reject":
                return None
            if w < 1.0:  # the update with S / w: S⁻¹ scaled by w
                w0, w1, i00, i01, i11 = w * w0, w * w1, w * i00, w * i01, w * i11
        dx = np.dot(PHt, (w0, w1)).tolist()  # K y = P Hᵀ S⁻¹ y
        x = tuple([a + b for a, b in zip(x, dx)])
        KPH = (PHt @ np.array(((i00, i01), (i01, i11)))) @ PHt.T
        P = np.subtract(P, KPH, out=KPH)  # P - K S Kᵀ, into the product's array
        if kind != ENCODER:
            P += P.T  # 0.5 (P + Pᵀ): NumPy buffers the overlapping transpose
            P *= 0.5
        return x, P

    # -- estimates
    def estimate(self, t: float, cov: bool = False) -> JointEstimate | None:
        """The joint state at ``t`` [s] (>= the newest entry) from the newest entry, predicted by the
        model under the torque in effect; the history is not changed. None before any entry."""
        at = self._posterior_to(t)
        if at is None:
            return None
        e, dt = at
        x = e.x if dt <= 0.0 else self._step(e.x, e.u, dt)
        P = None
        if cov:
            P = self._covariance_at(e, float(t), x)
        b = (x[6], x[7]) if self.bias else None
        return JointEstimate(float(t), (x[0], x[1]), (x[2], x[3]), (x[4], x[5]), b, P)

    def end_effector(self, t: float) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float],
                                               tuple[float, float]] | None:
        """q, q' of :meth:`estimate` at ``t`` [s] and the end effector's x = FK(q) (+ b) and
        x' = J(q) q' (as :meth:`predict_to`, without the covariance): one evaluation of the sines
        for both (the same operations as :func:`~visionsync.dynamics.transition.point` and
        :func:`~visionsync.dynamics.transition.point_jacobian`). None before any entry."""
        hist = self._hist
        if not hist:
            return None
        if self._dirty < len(hist):
            self._settle()
        e = hist[-1]
        dt = float(t) - e.t
        if dt > 0.0:
            x = self._step(e.x, e.u, dt)
        elif dt < -1e-9:  # as _posterior_to
            raise ValueError(f"predict_to(t = {t:.6f} s) is before the posterior's time {e.t:.6f} s")
        else:
            x = e.x
        q1, q2, w1, w2 = x[0], x[1], x[2], x[3]
        m = self.model
        l1, l2 = m.l1, m.l2
        q12 = q1 + q2
        s1, c1, s12, c12 = math.sin(q1), math.cos(q1), math.sin(q12), math.cos(q12)
        px, py = l1 * c1 + l2 * c12, l1 * s1 + l2 * s12
        if self.bias:
            px, py = px + x[6], py + x[7]
        j11, j12, j21, j22 = -l1 * s1 - l2 * s12, -l2 * s12, l1 * c1 + l2 * c12, l2 * c12
        return (q1, q2), (w1, w2), (px, py), (j11 * w1 + j12 * w2, j21 * w1 + j22 * w2)

    def _covariance_at(self, e: Entry, t: float, x: tuple[float, ...]) -> NDArray[np.float64]:
        """The covariance at ``t`` >= ``e.t`` of the state predicted from entry ``e`` (to the mean
        ``x``)."""
        P = e.P
        dt = t - e.t
        if type(P) is _Pending:
            pend = P if dt <= 0.0 else P._replace(u=P.u if P.u is not None else e.u, steps=P.steps + 1)
        else:
            pend = _Pending(P, e.x, e.t, e.u if dt > 0.0 else None, 1 if dt > 0.0 else 0)
        return self._covariance(pend, t, x)

    def predict_to(self, t: float, cov: bool = False) -> PointEstimate | None:
        """The end effector at ``t`` [s] in the believed base frame (FK(q) + b, velocity J q'),
        with its (2, 2) covariance when ``cov``; None before any entry."""
        est = self.estimate(t, cov)
        if est is None:
            return None
        m = self.model
        q1, q2 = est.q
        px, py = point(m, 1, q1, q2)
        if est.b is not None:
            px, py = px + est.b[0], py + est.b[1]
        j11, j12, j21, j22 = point_jacobian(m, 1, q1, q2)
        w1, w2 = est.q_dot
        P = None
        if cov and est.P is not None:
            H = np.zeros((2, self.n))
            H[:, :2] = [[j11, j12], [j21, j22]]
            if self.bias:
                H[:, 6:8] = np.eye(2)
            P = H @ est.P @ H.T
        v = np.array([j11 * w1 + j12 * w2, j21 * w1 + j22 * w2])
        return PointEstimate(float(t), np.array([px, py]), v, P)

    def record_channels(self) -> list[tuple[str, tuple[int, ...], str]]:
        """The channels of :meth:`record_row`: (name, shape, unit)."""
        ch: list[tuple[str, tuple[int, ...], str]] = [("d_est", (2,), "N m")]
        if self.bias:
            ch.append(("b_est", (2,), "m"))
        return ch

    def record_row(self) -> tuple[float, ...]:
        """The newest entry (the control tick after :meth:`predict`): d and, with the bias, b."""
        post = self._posterior()
        if post is None:
            return (math.nan,) * (self.base_n - 4)
        return tuple(post.x[4:self.base_n])

    def covariance_row(self, t: float) -> tuple[float, ...]:
        """The covariance at ``t`` [s] (>= the newest entry) as its upper triangle, row by row
        (n (n + 1) / 2 floats; NaN before any entry)."""
        bn = self.base_n
        post = self._posterior()
        if post is None:
            return (math.nan,) * (bn * (bn + 1) // 2)
        est = self.estimate(t, cov=True)
        assert est is not None and est.P is not None
        return tuple(est.P[:bn, :bn][self._iu].tolist())
