"""The arm as an estimator's process model: a discrete state transition and its Jacobians.

A model-based estimator of one planar two-link arm carries the state

    x = [q1, q2, q1', q2', d1, d2]

(relative joint angles [rad], their rates [rad/s], and a joint-torque disturbance d [N m]) and
propagates it over a step h [s] with the torque τ [N m] the controller applied (held over the
step) through the rigid-body dynamics of eq. (3.9),

    D(q) q'' + C(q, q') q' + g(q) = τ + d,      q'' = a(x, τ) = D⁻¹ (τ + d − C q' − g),

by the second-order Taylor step (exact for a constant acceleration over the step)::

    q⁺ = q + h q' + (h²/2) a,     q'⁺ = q' + h a,     d⁺ = d.

Its Jacobian is F = ∂x⁺/∂x = [[I, hI, 0], [0, I, 0], [0, 0, I]] + [(h²/2) A; h A; 0] with
A = ∂a/∂x (2 x 6), written out below from D, C, g (their derivatives in q2 and q1, the Coriolis
terms' in q'; :func:`acceleration_jacobian`). The measurement functions are the marker points in
the base frame: the elbow l1 (c1, s1) and the end effector (eq. 3.4), with their Jacobians
(eq. 3.5).

The dynamics are the Θ layout of the gravity-extended regressor (eq. 3.10 and ``planar5``,
:mod:`visionsync.dynamics.regressor`): D = [[Θ1 + 2 Θ3 c2, Θ2 + Θ3 c2], [Θ2 + Θ3 c2, Θ2]],
C q' = Θ3 s2 [−(2 q1' q2' + q2'²), q1'²],
g = [Θ4 a1 + Θ5 a12, Θ5 a12] with
a1 = gx s1 − gy c1, a12 = gx s12 − gy c12. Everything runs on Python floats: it is called at every
control tick and again for every replayed tick of a late frame, where NumPy's per-call cost on
2 x 2 matrices would dominate.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

from visionsync.dynamics.arm import (
    ArmParams,
    elbow_from_trig,
    elbow_jacobian_from_trig,
    fk_from_trig,
    jacobian_from_trig,
    trig,
)
from visionsync.errors import ConfigError

__all__ = [
    "NominalModel",
    "nominal_model",
    "acceleration",
    "transition",
    "transition_step",
    "transition_jacobian",
    "acceleration_jacobian",
    "transition_series",
    "transition_series_rows",
    "POINTS",
    "point",
    "point_jacobian",
]

#: The marker points a camera measures of an arm, in measurement-function order.
POINTS = ("elbow", "ee")


class NominalModel(NamedTuple):
    """What an estimator believes of its arm: the dynamics' Θ (planar5 layout), the in-plane
    gravity of its base frame and the link lengths.

    Attributes:
        theta: (Θ1, Θ2, Θ3) [kg m²] and (Θ4, Θ5) [kg m] (eq. 3.10 extended).
        gx, gy: gravity in the base frame [m/s²] ((0, 0) when the model omits it).
        l1, l2: link lengths [m].
    """

    theta: tuple[float, float, float, float, float]
    gx: float
    gy: float
    l1: float
    l2: float


def nominal_model(
    params: ArmParams, gravity: tuple[float, float] = (0.0, 0.0), model_error: float = 0.0
) -> NominalModel:
    """The model of an arm with parameters ``params`` and in-plane ``gravity`` [m/s²], every
    inertial parameter (m1, I1, m2, I2) scaled by 1 + ``model_error`` (0.1: all 10 % heavy); the
    lengths and centres of mass are kinematic and kept.

    Raises:
        ConfigError: ``model_error`` not finite or <= -1 (a mass would be zero or negative).
    """
    if isinstance(model_error, bool) or not isinstance(model_error, (int, float)) or not (
        math.isfinite(model_error) and model_error > -1.0
    ):
        raise ConfigError(f"model_error must be a finite number > -1, got {model_error!r}")
    k = 1.0 + float(model_error)
    p = params
    m1, I1, m2, I2 = k * p.m1, k * p.I1, k * p.m2, k * p.I2
    theta = (
        I1 + m1 * p.lc1**2 + I2 + m2 * p.lc2**2 + m2 * p.l1**2,
        I2 + m2 * p.lc2**2,
        m2 * p.l1 * p.lc2,
        m1 * p.lc1 + m2 * p.l1,
        m2 * p.lc2,
    )
    return NominalModel(theta, float(gravity[0]), float(gravity[1]), p.l1, p.l2)


def acceleration(
    m: NominalModel, q1: float, q2: float, v1: float, v2: float, t1: float, t2: float
) -> tuple[float, float]:
    """q'' = D⁻¹ (τ − C q' − g) for the joint torque (t1, t2) [N m] (disturbance included)."""
    th1, th2, th3, th4, th5 = m.theta
    s2, c2 = math.sin(q2), math.cos(q2)
    q12 = q1 + q2
    gx, gy = m.gx, m.gy
    a12 = gx * math.sin(q12) - gy * math.cos(q12)
    h = th3 * s2
    r1 = t1 + h * (2.0 * v1 * v2 + v2 * v2) - th4 * (gx * math.sin(q1) - gy * math.cos(q1)) - th5 * a12
    r2 = t2 - h * v1 * v1 - th5 * a12
    d11, d12, d22 = th1 + 2.0 * th3 * c2, th2 + th3 * c2, th2
    inv = 1.0 / (d11 * d22 - d12 * d12)
    i11, i12, i22 = d22 * inv, -d12 * inv, d11 * inv  # D⁻¹ (as acceleration_jacobian: the same bits)
    return i11 * r1 + i12 * r2, i12 * r1 + i22 * r2


def transition(
    m: NominalModel, x: tuple[float, ...], u: tuple[float, float], h: float
) -> tuple[float, ...]:
    """x⁺ after a step ``h`` [s] with the torque ``u`` [N m] held (entries after the sixth, if
    any, are constants and kept)."""
    q1, q2, v1, v2, d1, d2 = x[:6]
    a1, a2 = acceleration(m, q1, q2, v1, v2, u[0] + d1, u[1] + d2)
    hh = 0.5 * h * h
    return (q1 + h * v1 + hh * a1, q2 + h * v2 + hh * a2, v1 + h * a1, v2 + h * a2, d1, d2, *x[6:])


Step = Callable[[tuple[float, ...], tuple[float, float], float], tuple[float, ...]]


def transition_step(m: NominalModel) -> Step:
    """:func:`transition` of model ``m`` as a function of (x, u, h) with the model's constants bound:
    the same operations in the same order (the same bits), for the filter's hot path (a control
    tick's step, again at every replay of a late frame)."""
    th1, th2, th3, th4, th5 = m.theta
    gx, gy = m.gx, m.gy
    th3x2 = 2.0 * th3  # 2.0 * th3 * c2 is (2.0 * th3) * c2
    sin, cos = math.sin, math.cos

    def step(x: tuple[float, ...], u: tuple[float, float], h: float) -> tuple[float, ...]:
        q1, q2, v1, v2, d1, d2 = x[:6]
        t1, t2 = u[0] + d1, u[1] + d2
        s2, c2 = sin(q2), cos(q2)
        q12 = q1 + q2
        a12 = gx * sin(q12) - gy * cos(q12)
        k = th3 * s2
        r1 = t1 + k * (2.0 * v1 * v2 + v2 * v2) - th4 * (gx * sin(q1) - gy * cos(q1)) - th5 * a12
        r2 = t2 - k * v1 * v1 - th5 * a12
        d11, d12 = th1 + th3x2 * c2, th2 + th3 * c2
        inv = 1.0 / (d11 * th2 - d12 * d12)
        i11, i12, i22 = th2 * inv, -d12 * inv, d11 * inv
        a1, a2 = i11 * r1 + i12 * r2, i12 * r1 + i22 * r2
        hh = 0.5 * h * h
        return (q1 + h * v1 + hh * a1, q2 + h * v2 + hh * a2, v1 + h * a1, v2 + h * a2, d1, d2, *x[6:])

    return step


def transition_jacobian(
    m: NominalModel, x: tuple[float, ...], u: tuple[float, float], h: float
) -> tuple[tuple[float, ...], list[float]]:
    """x⁺ (as :func:`transition`) and F = ∂x⁺/∂x, flat row-major, n x n for a state of n >= 6
    entries (those after the sixth constant: identity rows).

    F = [[I, hI, 0], [0, I, 0], [0, 0, I]] + [(h²/2) A; h A; 0] with A = ∂a/∂[q, q', d], two
    rows of six (:func:`acceleration_jacobian`).
    """
    a1, a2, r1, r2 = acceleration_jacobian(m, x, u)
    q1, q2, v1, v2, d1, d2 = x[:6]
    hh = 0.5 * h * h
    x_next = (q1 + h * v1 + hh * a1, q2 + h * v2 + hh * a2, v1 + h * a1, v2 + h * a2, d1, d2, *x[6:])
    n = len(x)
    b0, b1, b2, b3, b4, b5 = r1
    c0, c1, c2, c3, c4, c5 = r2
    if n == 6:
        return x_next, [
            1.0 + hh * b0, hh * b1, h + hh * b2, hh * b3, hh * b4, hh * b5,
            hh * c0, 1.0 + hh * c1, hh * c2, h + hh * c3, hh * c4, hh * c5,
            h * b0, h * b1, 1.0 + h * b2, h * b3, h * b4, h * b5,
            h * c0, h * c1, h * c2, 1.0 + h * c3, h * c4, h * c5,
            0.0, 0.0, 0.0, 0.0, 1.0, 0.0,
            0.0, 0.0, 0.0, 0.0, 0.0, 1.0,
        ]
    if n < 6:
        raise ValueError(f"the state has at least 6 entries, got {n}")
    pad = [0.0] * (n - 6)
    F = [1.0 + hh * b0, hh * b1, h + hh * b2, hh * b3, hh * b4, hh * b5, *pad,
         hh * c0, 1.0 + hh * c1, hh * c2, h + hh * c3, hh * c4, hh * c5, *pad,
         h * b0, h * b1, 1.0 + h * b2, h * b3, h * b4, h * b5, *pad,
         h * c0, h * c1, h * c2, 1.0 + h * c3, h * c4, h * c5, *pad]
    for i in range(4, n):
        row = [0.0] * n
        row[i] = 1.0
        F += row
    return x_next, F


def acceleration_jacobian(
    m: NominalModel, x: tuple[float, ...], u: tuple[float, float]
) -> tuple[float, float, tuple[float, ...], tuple[float, ...]]:
    """q'' = a(x, u) and the two rows of A = ∂a/∂[q1, q2, q1', q2', d1, d2].

    With r = τ + d − n(q, q'), n = C q' + g, a = D⁻¹ r:
    ∂a/∂d = D⁻¹, ∂a/∂q'_j = −D⁻¹ ∂n/∂q'_j, ∂a/∂q_j = −D⁻¹ (∂D/∂q_j a + ∂n/∂q_j), where only
    ∂D/∂q2 = −Θ3 s2 [[2, 1], [1, 0]] is non-zero.
    """
    th1, th2, th3, th4, th5 = m.theta
    q1, q2, v1, v2, d1, d2 = x[:6]
    s1, c1 = math.sin(q1), math.cos(q1)
    s2, c2 = math.sin(q2), math.cos(q2)
    q12 = q1 + q2
    s12, c12 = math.sin(q12), math.cos(q12)
    gx, gy = m.gx, m.gy
    a12 = gx * s12 - gy * c12
    da12 = th5 * (gx * c12 + gy * s12)  # Θ5 ∂a12/∂q1 = Θ5 ∂a12/∂q2
    h_ = th3 * s2
    k = 2.0 * v1 * v2 + v2 * v2
    r1 = u[0] + d1 + h_ * k - th4 * (gx * s1 - gy * c1) - th5 * a12
    r2 = u[1] + d2 - h_ * v1 * v1 - th5 * a12
    d11, d12, d22 = th1 + 2.0 * th3 * c2, th2 + th3 * c2, th2
    inv = 1.0 / (d11 * d22 - d12 * d12)
    i11, i12, i22 = d22 * inv, -d12 * inv, d11 * inv  # D⁻¹
    a1, a2 = i11 * r1 + i12 * r2, i12 * r1 + i22 * r2
    # ∂n/∂q1 (gravity only), ∂n/∂q2 (Coriolis, gravity) + ∂D/∂q2 a, ∂n/∂q'
    n1q1 = th4 * (gx * c1 + gy * s1) + da12
    n1q2 = -th3 * c2 * k + da12 - h_ * (2.0 * a1 + a2)
    n2q2 = th3 * c2 * v1 * v1 + da12 - h_ * a1
    n1v1, n2v1 = -2.0 * h_ * v2, 2.0 * h_ * v1
    n1v2 = -2.0 * h_ * (v1 + v2)
    row1 = (
        -(i11 * n1q1 + i12 * da12), -(i11 * n1q2 + i12 * n2q2),
        -(i11 * n1v1 + i12 * n2v1), -i11 * n1v2,
        i11, i12,
    )
    row2 = (
        -(i12 * n1q1 + i22 * da12), -(i12 * n1q2 + i22 * n2q2),
        -(i12 * n1v1 + i22 * n2v1), -i12 * n1v2,
        i12, i22,
    )
    return a1, a2, row1, row2


def _mul(a: tuple[float, float, float, float], b: tuple[float, float, float, float]
         ) -> tuple[float, float, float, float]:
    """2 x 2 product, row-major."""
    return (a[0] * b[0] + a[1] * b[2], a[0] * b[1] + a[1] * b[3],
            a[2] * b[0] + a[3] * b[2], a[2] * b[1] + a[3] * b[3])


def transition_series(
    m: NominalModel, x: tuple[float, ...], u: tuple[float, float], span: float
) -> tuple[list[float], tuple[float, float, float, float]]:
    """Φ = exp(A_c Δ) to third order, Φ = I + Δ A_c + Δ² A_c²/2 + Δ³ A_c³/6, of the model linearized
    at ``x`` under ``u`` over ``span`` = Δ [s] (several control periods, no measurement between);
    flat row-major n x n for a state of n >= 6 entries; and D⁻¹ (row-major), for the process noise.

    A_c = [[0, I, 0], [A_q, A_v, A_d], [0, 0, 0]] in 2 x 2 blocks (A of
    :func:`acceleration_jacobian`); with A_c² = [[A_q, A_v, A_d], [A_v A_q, A_q + A_v², A_v A_d], 0]
    and A_c³'s rows [A_v A_q, A_q + A_v², A_v A_d] and [(A_q + A_v²) A_q, A_v A_q + (A_q + A_v²) A_v,
    (A_q + A_v²) A_d], the blocks of Φ follow on floats (the truncation, Δ⁴ A_c⁴ / 24, is 1e-5 of Φ
    for the pot arms over 50 ms). The rows of q and q' are :func:`transition_series_rows`'; the
    others are the identity's.
    """
    rows, Ad = transition_series_rows(m, x, u, span)
    n = len(x)
    pad = [0.0] * (n - 6)
    Phi = [*rows[0:6], *pad, *rows[6:12], *pad, *rows[12:18], *pad, *rows[18:24], *pad]
    for i in range(4, n):
        row = [0.0] * n
        row[i] = 1.0
        Phi += row
    return Phi, Ad


def transition_series_rows(
    m: NominalModel, x: tuple[float, ...], u: tuple[float, float], span: float
) -> tuple[list[float], tuple[float, float, float, float]]:
    """The first four rows of :func:`transition_series`' Φ (those of q and q'), their first six
    columns, flat row-major (24 floats; the columns after the sixth are zero), and D⁻¹. Only
    ``x[:6]`` is read.

    Written out on scalars: A_v A_q, A_v², A_v A_d, S = A_q + A_v², S A_q, S A_v, S A_d (2 x 2
    products, row-major, each entry a0 b0 + a1 b2 as :func:`_mul`), then each block entry as
    I + Δ A + Δ²/2 A² + Δ³/6 A³ summed left to right, the identity's zeros included (``0.0 +``):
    the same operations in the same order as the blocks of matrices they stand for.
    """
    _, _, r1, r2 = acceleration_jacobian(m, x, u)
    a0, a1, v0, v1, e0, e1 = r1
    a2, a3, v2, v3, e2, e3 = r2
    d1, d2, d3 = span, 0.5 * span * span, span**3 / 6.0
    z = d1 * 0.0  # Δ times the identity's zeros
    # A_v A_q, A_v A_v, A_v A_d
    p0, p1, p2, p3 = v0 * a0 + v1 * a2, v0 * a1 + v1 * a3, v2 * a0 + v3 * a2, v2 * a1 + v3 * a3
    w0, w1, w2, w3 = v0 * v0 + v1 * v2, v0 * v1 + v1 * v3, v2 * v0 + v3 * v2, v2 * v1 + v3 * v3
    f0, f1, f2, f3 = v0 * e0 + v1 * e2, v0 * e1 + v1 * e3, v2 * e0 + v3 * e2, v2 * e1 + v3 * e3
    S0, S1, S2, S3 = a0 + w0, a1 + w1, a2 + w2, a3 + w3  # A_q + A_v²
    # S A_q, S A_v, S A_d
    g0, g1, g2, g3 = S0 * a0 + S1 * a2, S0 * a1 + S1 * a3, S2 * a0 + S3 * a2, S2 * a1 + S3 * a3
    k0, k1, k2, k3 = S0 * v0 + S1 * v2, S0 * v1 + S1 * v3, S2 * v0 + S3 * v2, S2 * v1 + S3 * v3
    m0, m1, m2, m3 = S0 * e0 + S1 * e2, S0 * e1 + S1 * e3, S2 * e0 + S3 * e2, S2 * e1 + S3 * e3
    rows = [
        # q1: qq[0], qq[1], qv[0], qv[1], qd[0], qd[1]
        1.0 + d2 * a0 + d3 * p0, 0.0 + d2 * a1 + d3 * p1,
        d1 + d2 * v0 + d3 * S0, z + d2 * v1 + d3 * S1,
        d2 * e0 + d3 * f0, d2 * e1 + d3 * f1,
        # q2: qq[2], qq[3], qv[2], qv[3], qd[2], qd[3]
        0.0 + d2 * a2 + d3 * p2, 1.0 + d2 * a3 + d3 * p3,
        z + d2 * v2 + d3 * S2, d1 + d2 * v3 + d3 * S3,
        d2 * e2 + d3 * f2, d2 * e3 + d3 * f3,
        # q1': vq[0], vq[1], vv[0], vv[1], vd[0], vd[1]
        d1 * a0 + d2 * p0 + d3 * g0, d1 * a1 + d2 * p1 + d3 * g1,
        1.0 + d1 * v0 + d2 * S0 + d3 * (p0 + k0), 0.0 + d1 * v1 + d2 * S1 + d3 * (p1 + k1),
        d1 * e0 + d2 * f0 + d3 * m0, d1 * e1 + d2 * f1 + d3 * m1,
        # q2': vq[2], vq[3], vv[2], vv[3], vd[2], vd[3]
        d1 * a2 + d2 * p2 + d3 * g2, d1 * a3 + d2 * p3 + d3 * g3,
        0.0 + d1 * v2 + d2 * S2 + d3 * (p2 + k2), 1.0 + d1 * v3 + d2 * S3 + d3 * (p3 + k3),
        d1 * e2 + d2 * f2 + d3 * m2, d1 * e3 + d2 * f3 + d3 * m3,
    ]
    return rows, (e0, e1, e2, e3)


def point(m: NominalModel, which: int, q1: float, q2: float) -> tuple[float, float]:
    """Position of marker point ``which`` (0: elbow, 1: end effector; :data:`POINTS`) in the base
    frame [m] (eq. 3.4)."""
    if which == 0:
        return elbow_from_trig(m.l1, math.sin(q1), math.cos(q1))
    return fk_from_trig(m.l1, m.l2, *trig(q1, q2))


def point_jacobian(
    m: NominalModel, which: int, q1: float, q2: float
) -> tuple[float, float, float, float]:
    """∂point/∂q as (H11, H12, H21, H22) [m/rad]: the elbow's [[−l1 s1, 0], [l1 c1, 0]], the end
    effector's J (eq. 3.5)."""
    if which == 0:
        return elbow_jacobian_from_trig(m.l1, math.sin(q1), math.cos(q1))
    return jacobian_from_trig(m.l1, m.l2, *trig(q1, q2))
