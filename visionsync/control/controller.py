"""One arm's adaptive (synchronous) sliding controller, composed from parts.

The joint-space (sec. 3.1), task-space (sec. 3.3) and adaptive synchronous (sec. 4.1)
controllers of the thesis are configurations of :class:`ArmController`:

=====================  ===============  =================  ===========================
controller             surface          coupling           eq.
=====================  ===============  =================  ===========================
joint-space adaptive   JointSurface     NoCoupling         3.1, 3.2, 3.22, 3.24
task-space adaptive    TaskSurface      NoCoupling         3.27–3.29, 3.22, 3.24
adaptive synchronous   TaskSurface      CrossCoupling      4.2–4.9
=====================  ===============  =================  ===========================

One control tick is two calls, so that two decentralized controllers can exchange errors over a
:class:`~visionsync.control.link.Link` in between:

1. :meth:`ArmController.measure` — own tracking error from the arm's state (what its estimator
   knows, :class:`~visionsync.measurements.ArmState`) against the desired trajectory at the
   current control time, returned as the timestamped message for the peer;
2. :meth:`ArmController.torque` — the torque law, given the newest message from the peer, then
   the state update (adaptation law, ∫ε).

Torque law (sign convention x̃ = x − x_d, s = q̇ − q̇_r, Θ̃ = Θ̂ − Θ)::

    τ = Y(q, q̇, q̇_r, q̈_r) Θ̂ − K_d s + robust(s) + Mᵀ(−K_ε ε)
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol

from visionsync.control.coupling import CrossCoupling, NoCoupling
from visionsync.control.robust import NoRobust
from visionsync.dynamics.regressor import RegressorModel
from visionsync.errors import ConfigError
from visionsync.gains import Mat2, is_zero
from visionsync.measurements import ArmState, Channel
from visionsync.messages import SyncMessage

__all__ = ["ArmController", "ControllerState", "CHANNELS"]

_ZERO2 = (0.0, 0.0)
#: NamedTuple construction without its Python-level ``__new__`` (once per arm per tick).
_new = tuple.__new__

#: What :meth:`ArmController.torque` computes every tick, in :attr:`ArmController.raw_state`
#: order: the controller's recorded channels (Θ̂ follows, sized by the model).
CHANNELS = (
    Channel("error_meas", (2,), "m or rad"),
    Channel("error_dot_meas", (2,), "m/s or rad/s"),
    Channel("eps", (2,), "m or rad"),
    Channel("eps_int", (2,), "m s or rad s"),
    Channel("s", (2,), "rad/s"),
    Channel("q_r_dot", (2,), "rad/s"),
    Channel("tau", (2,), "N m"),
    Channel("peer_age", (), "s"),
)


class Surface(Protocol):
    space: str

    def error(self, state: ArmState, now: float) -> tuple[float, ...]: ...

    def reference(
        self, state: ArmState, vr1: float, vr2: float, ar1: float, ar2: float
    ) -> tuple[float, float, float, float]: ...

    def to_torque(self, state: ArmState, f1: float, f2: float) -> tuple[float, float]: ...


class Adaptation(Protocol):
    theta_hat: list[float]

    def update(
        self, y1: tuple[float, ...], y2: tuple[float, ...], s1: float, s2: float, dt: float
    ) -> None: ...


class Robust(Protocol):
    def __call__(self, s1: float, s2: float) -> tuple[float, float]: ...


class ControllerState(NamedTuple):
    """What a controller computed in its last tick (for recording and analysis).

    Attributes:
        e: own tracking error x̃ or q̃ in the base frame, shape (2,).
        e_dot: its rate, shape (2,).
        eps: synchronization error ε = e_own − e_peer (4.1), base frame, shape (2,).
        eps_int: ∫ε, shape (2,).
        s: sliding variable s = q̇ − q̇_r, shape (2,), [rad/s].
        q_r_dot: reference joint velocity, shape (2,), [rad/s].
        tau: commanded torque, shape (2,), [N m].
        theta_hat: parameter estimate used for ``tau``, shape (p,).
        peer_age: age of the peer message used [s] (NaN without one).
    """

    e: tuple[float, float]
    e_dot: tuple[float, float]
    eps: tuple[float, float]
    eps_int: tuple[float, float]
    s: tuple[float, float]
    q_r_dot: tuple[float, float]
    tau: tuple[float, float]
    theta_hat: tuple[float, ...]
    peer_age: float


class ArmController:
    """Decentralized controller of one arm.

    Args:
        name: the arm's name (sender of its messages).
        surface: :class:`~visionsync.control.surface.JointSurface` or ``TaskSurface``.
        lam: Λ (2×2 as a flat tuple), symmetric positive definite [1/s].
        k_d: K_d, symmetric positive definite [N m s/rad].
        model: regressor model Y Θ known to the controller.
        adaptation: the law for Θ̂ (its ``theta_hat`` must have ``model.n_params`` entries).
        robust: robust term.
        coupling: :class:`NoCoupling` or :class:`CrossCoupling`.
        heading: base heading in the task frame [rad]; task-space errors are exchanged in the
            task frame and rotated into the base frame here.

    Attributes:
        raw_state: what the last :meth:`torque` computed, as the flat tuple of
            :class:`ControllerState`'s fields without Θ̂, laid out as :data:`CHANNELS` (None
            before the first tick): the recorder's cheap view, :attr:`state` the readable one.
        theta_used: Θ̂ used by the last :meth:`torque`, shape (p,).
    """

    def __init__(
        self,
        name: str,
        surface: Surface,
        lam: Mat2,
        k_d: Mat2,
        model: RegressorModel,
        adaptation: Adaptation,
        robust: Robust,
        coupling: NoCoupling | CrossCoupling,
        heading: float = 0.0,
    ) -> None:
        if len(adaptation.theta_hat) != model.n_params:
            raise ConfigError(
                f"theta_hat0 has {len(adaptation.theta_hat)} entries; model {model.name!r} "
                f"has {model.n_params} parameters"
            )
        self.name = name
        self.surface = surface
        self.lam = lam
        self.k_d = k_d
        self.model = model
        self.adaptation = adaptation
        self.robust = robust
        self.coupling = coupling
        self._rot = (math.cos(heading), math.sin(heading))
        self._rotate = surface.space == "task" and heading != 0.0
        self._k_eps_active = coupling.active and not is_zero(coupling.k_eps)
        self._robust_active = not isinstance(robust, NoRobust)
        self._state: ArmState | None = None
        self._now = 0.0
        self._err: tuple[float, ...] = ()
        self.raw_state: tuple[float, ...] | None = None
        self.theta_used: tuple[float, ...] = ()

    # -------------------------------------------------------------- declared state
    @property
    def frame(self) -> tuple[bool, tuple[float, float]]:
        """(whether the task-space errors are rotated into the base frame, (cos, sin) of the
        heading) (the C loop packs it)."""
        return self._rotate, self._rot

    @property
    def k_eps_active(self) -> bool:
        """Whether the K_ε ε term acts (an active coupling with K_ε not zero)."""
        return self._k_eps_active

    @property
    def measured(self) -> tuple[ArmState | None, float, tuple[float, ...]]:
        """(the state :meth:`measure` was last given, its time [s], the surface's error then)
        (the C loop packs it)."""
        return self._state, self._now, self._err

    @measured.setter
    def measured(self, value: tuple[ArmState | None, float, tuple[float, ...]]) -> None:
        self._state, self._now, self._err = value

    # -------------------------------------------------------------- frames
    def _to_task(self, a: float, b: float) -> tuple[float, float]:
        c, s = self._rot
        return c * a - s * b, s * a + c * b

    def _from_task(self, a: float, b: float) -> tuple[float, float]:
        c, s = self._rot
        return c * a + s * b, -s * a + c * b

    # -------------------------------------------------------------- one tick
    def measure(self, state: ArmState, now: float) -> SyncMessage:
        """Own tracking error of ``state`` at the control time ``now`` [s], as the peer's message.

        The message carries the state's time as its capture time (how old the information is).
        """
        self._state = state
        self._now = now
        err = self._err = self.surface.error(state, now)
        e1, e2, ed1, ed2 = err[0], err[1], err[2], err[3]
        if self._rotate:
            e1, e2 = self._to_task(e1, e2)
            ed1, ed2 = self._to_task(ed1, ed2)
        return _new(SyncMessage, (self.name, state.t, e1, e2, ed1, ed2))

    def torque(self, peer: SyncMessage | None, dt: float) -> tuple[float, float]:
        """Torque for the last measured state, then advance Θ̂ and ∫ε by ``dt`` [s].

        Without a peer message (none yet delivered) the synchronization error is taken as zero.
        """
        st = self._state
        if st is None:
            raise RuntimeError("measure() must be called before torque()")
        e1, e2, ed1, ed2, vd1, vd2, ad1, ad2 = self._err
        L0, L1, L2, L3 = self.lam
        cp = self.coupling
        ei1, ei2 = cp.eps_int
        if cp.active and peer is not None:
            p1, p2, pd1, pd2 = peer.e1, peer.e2, peer.e1_dot, peer.e2_dot
            if self._rotate:
                p1, p2 = self._from_task(p1, p2)
                pd1, pd2 = self._from_task(pd1, pd2)
            eps1, eps2 = e1 - p1, e2 - p2  # (4.1)
            epsd1, epsd2 = ed1 - pd1, ed2 - pd2
            peer_age = self._now - peer.t_capture
        else:
            eps1 = eps2 = epsd1 = epsd2 = 0.0
            peer_age = math.nan
        if cp.active:
            B0, B1, B2, B3 = cp.beta
            be1, be2 = B0 * eps1 + B1 * eps2, B2 * eps1 + B3 * eps2
            bed1, bed2 = B0 * epsd1 + B1 * epsd2, B2 * epsd1 + B3 * epsd2
            E1 = e1 + B0 * ei1 + B1 * ei2  # (4.2)
            E2 = e2 + B2 * ei1 + B3 * ei2
            vr1 = vd1 - be1 - (L0 * E1 + L1 * E2)  # (4.3), for x̃ = x − x_d
            vr2 = vd2 - be2 - (L2 * E1 + L3 * E2)
            g1, g2 = ed1 + be1, ed2 + be2  # d/dt E
            ar1 = ad1 - bed1 - (L0 * g1 + L1 * g2)
            ar2 = ad2 - bed2 - (L2 * g1 + L3 * g2)
        else:
            vr1 = vd1 - (L0 * e1 + L1 * e2)  # (3.2) / (3.27)
            vr2 = vd2 - (L2 * e1 + L3 * e2)
            ar1 = ad1 - (L0 * ed1 + L1 * ed2)  # (3.28)
            ar2 = ad2 - (L2 * ed1 + L3 * ed2)
        qr1, qr2, qrr1, qrr2 = self.surface.reference(st, vr1, vr2, ar1, ar2)
        q1, q2 = st.q
        w1, w2 = st.q_dot
        s1, s2 = w1 - qr1, w2 - qr2  # (3.1)
        y1, y2 = self.model.rows(q1, q2, w1, w2, qr1, qr2, qrr1, qrr2)
        th = self.adaptation.theta_hat
        K0, K1, K2, K3 = self.k_d
        r1, r2 = self.robust(s1, s2) if self._robust_active else _ZERO2
        if len(th) == 3:  # Y Θ̂ unrolled for the three-parameter model (the hot path)
            yt1 = y1[0] * th[0] + y1[1] * th[1] + y1[2] * th[2]
            yt2 = y2[0] * th[0] + y2[1] * th[1] + y2[2] * th[2]
        else:
            yt1, yt2 = _dot(y1, th), _dot(y2, th)
        tau1 = yt1 - (K0 * s1 + K1 * s2) + r1  # (3.22) / (4.5)
        tau2 = yt2 - (K2 * s1 + K3 * s2) + r2
        if self._k_eps_active:
            C0, C1, C2, C3 = cp.k_eps
            c1, c2 = self.surface.to_torque(st, -(C0 * eps1 + C1 * eps2), -(C2 * eps1 + C3 * eps2))
            tau1 += c1
            tau2 += c2
        self.raw_state = (e1, e2, ed1, ed2, eps1, eps2, ei1, ei2, s1, s2, qr1, qr2, tau1, tau2, peer_age)
        self.theta_used = tuple(th)
        self.adaptation.update(y1, y2, s1, s2, dt)  # (3.24) / (4.6), sign corrected
        if cp.active:
            cp.integrate(eps1, eps2, dt)
        return tau1, tau2

    # -------------------------------------------------------------- what is recorded
    def channels(self) -> tuple[Channel, ...]:
        """The channels of :meth:`record`: :data:`CHANNELS`, then Θ̂ (shape (p,))."""
        return CHANNELS + (Channel("theta_hat", (self.model.n_params,), "mixed (Θ layout)"),)

    def record(self, out: list[float]) -> None:
        """Append what the last :meth:`torque` computed to ``out``, laid out as :meth:`channels`."""
        raw = self.raw_state
        if raw is None:
            raise RuntimeError("torque() has not run: nothing to record")
        out.extend(raw)
        out.extend(self.theta_used)

    @property
    def state(self) -> ControllerState | None:
        """What the last :meth:`torque` computed (None before the first)."""
        if self.raw_state is None:
            return None
        v = self.raw_state
        return ControllerState(
            (v[0], v[1]),
            (v[2], v[3]),
            (v[4], v[5]),
            (v[6], v[7]),
            (v[8], v[9]),
            (v[10], v[11]),
            (v[12], v[13]),
            self.theta_used,
            v[14],
        )


def _dot(y: tuple[float, ...], th: list[float]) -> float:
    """Y-row · Θ̂ for the 3- and 5-parameter models (unrolled: the hot path)."""
    if len(y) == 3:
        return y[0] * th[0] + y[1] * th[1] + y[2] * th[2]
    return sum([a * b for a, b in zip(y, th)])
