"""The dynamics-model estimator: its process model's Jacobians, its replay of late frames, its
consistency on the model it assumes.

Tolerances: central differences of step e have a truncation error ~ e² |f'''| / 6 and a round-off
~ eps |f| / e (e = 1e-6: ~1e-10 relative on these smooth, O(1..100) functions); the replay performs
the same floating-point operations as a filter that received the frames in capture order, so the
two agree to the last bit; a filter whose model is the truth and whose measurements are exact
converges to the truth to round-off.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from visionsync.dynamics import TABLE_3_1, TABLE_5_2, ArmParams, PlanarArm
from visionsync.dynamics.transition import (
    acceleration,
    acceleration_jacobian,
    nominal_model,
    point,
    point_jacobian,
    transition,
    transition_jacobian,
    transition_series,
    transition_series_rows,
    transition_step,
)
from visionsync.errors import ConfigError
from visionsync.estimation.dynamics import DynamicsKalman

E = 1e-6  # finite-difference step


def _params(rng: np.random.Generator) -> ArmParams:
    l1, l2 = rng.uniform(0.2, 1.5, 2)
    return ArmParams(
        l1=l1, lc1=l1 * rng.uniform(0.1, 0.9), m1=rng.uniform(0.5, 5.0), I1=rng.uniform(0.01, 0.5),
        l2=l2, lc2=l2 * rng.uniform(0.1, 0.9), m2=rng.uniform(0.5, 8.0), I2=rng.uniform(0.01, 0.5),
    )


def _models(rng: np.random.Generator) -> list:
    gravities = [(0.0, 0.0), (0.0, -9.81), tuple(rng.normal(0, 5, 2))]
    return [nominal_model(p, g, err) for p in (TABLE_3_1, TABLE_5_2, _params(rng))
            for g in gravities for err in (0.0, 0.3)]


def _fd(f, x: np.ndarray) -> np.ndarray:
    cols = []
    for j in range(x.size):
        xp, xm = x.copy(), x.copy()
        xp[j] += E
        xm[j] -= E
        cols.append((np.asarray(f(xp)) - np.asarray(f(xm))) / (2 * E))
    return np.stack(cols, axis=-1)


def test_acceleration_is_the_rigid_body_forward_dynamics_of_eq_3_9() -> None:
    rng = np.random.default_rng(0)
    for p in (TABLE_3_1, TABLE_5_2, _params(rng)):
        g = tuple(rng.normal(0, 5, 2))
        m, arm = nominal_model(p, g), PlanarArm(p, g)
        for _ in range(20):
            q, v, tau = rng.uniform(-3, 3, 2), rng.uniform(-4, 4, 2), rng.uniform(-20, 20, 2)
            a = acceleration(m, *q, *v, *tau)
            ref = arm.forward_dynamics(q, v, tau)
            assert np.allclose(a, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


def test_model_error_scales_every_inertial_parameter() -> None:
    base, heavy = nominal_model(TABLE_5_2), nominal_model(TABLE_5_2, model_error=0.1)
    assert np.allclose(heavy.theta, 1.1 * np.asarray(base.theta), rtol=1e-15)
    assert (heavy.l1, heavy.l2) == (base.l1, base.l2)
    for bad in (-1.0, -2.0, math.nan, math.inf):
        with pytest.raises(ConfigError, match="model_error must be a finite number > -1"):
            nominal_model(TABLE_5_2, model_error=bad)


@pytest.mark.parametrize("n", [6, 8])
def test_state_transition_jacobian_against_finite_differences(n: int) -> None:
    rng = np.random.default_rng(1)
    for m in _models(rng):
        for _ in range(5):
            x = np.concatenate([rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 2), rng.uniform(-5, 5, 2),
                                rng.uniform(-0.01, 0.01, n - 6)])
            u, h = tuple(rng.uniform(-10, 10, 2)), float(rng.uniform(1e-4, 2e-2))
            x1, F = transition_jacobian(m, tuple(x), u, h)
            assert np.array_equal(x1, transition(m, tuple(x), u, h))
            Fn = _fd(lambda y, m=m, u=u, h=h: transition(m, tuple(y), u, h), x)
            F = np.array(F).reshape(n, n)
            assert np.abs(F - Fn).max() <= 1e-7 * max(1.0, np.abs(F).max()), np.abs(F - Fn).max()


def test_acceleration_jacobian_against_finite_differences() -> None:
    rng = np.random.default_rng(2)
    for m in _models(rng):
        for _ in range(5):
            x = np.concatenate([rng.uniform(-3, 3, 4), rng.uniform(-5, 5, 2)])
            u = tuple(rng.uniform(-10, 10, 2))
            a1, a2, r1, r2 = acceleration_jacobian(m, tuple(x), u)
            ref = acceleration(m, *x[:4], u[0] + x[4], u[1] + x[5])
            assert (a1, a2) == ref
            An = _fd(lambda y, m=m, u=u: acceleration(m, *y[:4], u[0] + y[4], u[1] + y[5]), x)
            A = np.array([r1, r2])
            assert np.abs(A - An).max() <= 1e-6 * max(1.0, np.abs(A).max())


@pytest.mark.parametrize("n", [6, 8])
def test_multi_step_transition_against_finite_differences_of_the_flow(n: int) -> None:
    """Φ over Δ = 5..50 ms, linearized midway along the span, against central differences of the
    model's flow (1000 steps of Δ/1000 under a constant torque), the arm held near its gravity
    torque as a controller holds it: the series' truncation (Δ⁴ |A_c|⁴ / 24) and the drift of A_c
    along the span (second order about the midpoint, ~Δ²) stay below the stated fractions of |Φ|
    (measured at most 1.9e-5, 9.6e-4 and 1.2e-3 over these states)."""
    rng = np.random.default_rng(6)
    m = nominal_model(TABLE_5_2, (0.0, -9.81))
    th = m.theta
    for span, tol in ((0.005, 1e-4), (0.0167, 3e-3), (0.05, 1e-2)):
        for _ in range(4):
            q = rng.uniform(-2, 2, 2)
            x = np.concatenate([q, rng.uniform(-0.3, 0.3, 2), rng.uniform(-1, 1, 2), np.zeros(n - 6)])
            g12 = 9.81 * math.cos(q[0] + q[1])
            u = (th[3] * 9.81 * math.cos(q[0]) + th[4] * g12 + rng.normal(), th[4] * g12 + rng.normal())

            def flow(y: np.ndarray, u: tuple = u, span: float = span) -> np.ndarray:
                z = tuple(y)
                for _ in range(1000):
                    z = transition(m, z, u, span / 1000)
                return np.array(z)

            mid = tuple(0.5 * (x + flow(x)))
            Phi, Dinv = transition_series(m, mid, u, span)
            Phi = np.array(Phi).reshape(n, n)
            Fn = _fd(flow, x)
            err = np.abs(Phi - Fn).max() / np.abs(Phi).max()
            assert err <= tol, (span, err)
            _, _, r1, r2 = acceleration_jacobian(m, mid, u)
            assert Dinv == (r1[4], r1[5], r2[4], r2[5])  # D⁻¹, for the process noise


@pytest.mark.parametrize("which", [0, 1])
def test_measurement_jacobian_of_the_marker_points_against_finite_differences(which: int) -> None:
    rng = np.random.default_rng(3)
    for m in _models(rng)[:6]:
        for _ in range(10):
            q = rng.uniform(-3, 3, 2)
            H = np.array(point_jacobian(m, which, *q)).reshape(2, 2)
            Hn = _fd(lambda y, m=m: point(m, which, *y), q)
            assert np.abs(H - Hn).max() <= 1e-9
    assert point(m, 0, 0.0, 1.0) == (m.l1, 0.0)


def _reference_process_noise(f: DynamicsKalman, b: tuple, span: float) -> np.ndarray:
    """Q as the filter built it before it was filled into a cached array: rows of Python lists."""
    q = f.q_torque
    b11, b12, b21, b22 = b
    w11, w12, w22 = q * (b11 * b11 + b12 * b12), q * (b11 * b21 + b12 * b22), q * (b21 * b21 + b22 * b22)
    d2, d3 = span * span, span**3
    k5, k4, k3, c3, c2 = d2 * d3 / 20.0, d2 * d2 / 8.0, d3 / 3.0, q * d3 / 6.0, q * d2 / 2.0
    rows = [[k5 * w11, k5 * w12, k4 * w11, k4 * w12, c3 * b11, c3 * b12],
            [k5 * w12, k5 * w22, k4 * w12, k4 * w22, c3 * b21, c3 * b22],
            [k4 * w11, k4 * w12, k3 * w11, k3 * w12, c2 * b11, c2 * b12],
            [k4 * w12, k4 * w22, k3 * w12, k3 * w22, c2 * b21, c2 * b22],
            [c3 * b11, c3 * b21, c2 * b11, c2 * b21, q * span, 0.0],
            [c3 * b12, c3 * b22, c2 * b12, c2 * b22, 0.0, q * span]]
    if f.bias:
        bias_rows = [[0.0] * 6 + [f.q_bias * span, 0.0], [0.0] * 7 + [f.q_bias * span]]
        rows = [r + [0.0, 0.0] for r in rows] + bias_rows
    extra = f.n - f.base_n
    rows = [r + [0.0] * extra for r in rows] + [[0.0] * f.n for _ in range(extra)]
    return np.array(rows)


def test_the_hot_path_kernels_are_the_reference_formulas_bit_for_bit() -> None:
    """The filter's per-tick kernels (the step with the model's constants bound, Φ's rows written
    out on scalars and filled into an identity, Q filled into zeros, the end effector's state from
    one evaluation of the sines) perform the operations of the formulas they stand for in the same
    order: equal to the last bit (repr tells -0.0 from 0.0)."""
    rng = np.random.default_rng(7)
    for m in _models(rng):
        step = transition_step(m)
        for n in (6, 8, 10):
            for _ in range(20):
                x = tuple(np.concatenate([rng.uniform(-3, 3, 4), rng.uniform(-5, 5, 2),
                                          rng.uniform(-0.01, 0.01, n - 6)]).tolist())
                u, h = tuple(rng.uniform(-10, 10, 2).tolist()), float(rng.uniform(0.0, 5e-2))
                assert repr(step(x, u, h)) == repr(transition(m, x, u, h))
                flat, Dinv = transition_series(m, x, u, h)
                rows, Dinv2 = transition_series_rows(m, x[:6], u, h)
                assert repr(Dinv2) == repr(Dinv)
                assert repr(rows) == repr([flat[i * n + j] for i in range(4) for j in range(6)])
    m = nominal_model(TABLE_5_2, (0.0, -9.81))
    for bias, slots in ((False, ()), (True, ()), (True, (("side", 1),))):
        f = DynamicsKalman(m, bias=bias, error_slots=slots)
        for _ in range(20):
            b, span = tuple(rng.normal(0, 3, 4).tolist()), float(rng.uniform(1e-3, 5e-2))
            Q = f._process_noise(b, span)
            assert Q.shape == (f.n, f.n) and Q.tobytes() == _reference_process_noise(f, b, span).tobytes()
    f = DynamicsKalman(m, q0=(1.0, -1.2), bias=True)
    f.update_encoder(0.0, (1.0, -1.2))
    for k in range(1, 30):
        f.predict(k * DT)
        f.command(k * DT, (float(np.sin(k)), 2.0))
        for t in (k * DT, (k + 0.5) * DT):
            got = f.end_effector(t)
            est = f.estimate(t)
            assert est is not None and est.b is not None and got is not None
            px, py = point(m, 1, *est.q)
            j11, j12, j21, j22 = point_jacobian(m, 1, *est.q)
            w1, w2 = est.q_dot
            ref = (est.q, est.q_dot, (px + est.b[0], py + est.b[1]),
                   (j11 * w1 + j12 * w2, j21 * w1 + j22 * w2))
            assert repr(got) == repr(ref)


# ------------------------------------------------------------------ the filter on its own model
DT = 1e-3


def _truth(ticks: int = 1500, d: tuple[float, float] = (0.5, -0.3), sigma: float = 0.0,
           seed: int = 0) -> tuple:
    """The Table 5.2 arm in the vertical plane stepped by the model itself under a PD + gravity
    torque (zero-order hold at 1 kHz), a constant disturbance ``d``; camera points every 4 ticks
    (250 Hz) with noise ``sigma`` [m]."""
    m = nominal_model(TABLE_5_2, (0.0, -9.81))
    rng = np.random.default_rng(seed)
    x = (1.2, -1.4, 0.0, 0.0, *d)
    xs, us, frames = [], [], []
    th = m.theta
    for k in range(ticks):
        q1, q2, v1, v2 = x[:4]
        qt1, qt2 = 1.2 + 0.2 * math.sin(2 * k * DT), -1.4 + 0.1 * math.sin(3 * k * DT)
        a1, a12 = 9.81 * math.cos(q1), 9.81 * math.cos(q1 + q2)
        u = (th[3] * a1 + th[4] * a12 + 40 * (qt1 - q1) - 8 * v1, th[4] * a12 + 30 * (qt2 - q2) - 6 * v2)
        if k % 4 == 0:
            frames.append((k, [np.add(point(m, w, q1, q2), rng.normal(0, sigma, 2) if sigma else 0.0)
                               for w in (0, 1)]))
        xs.append(x)
        us.append(u)
        x = transition(m, x, u, DT)
    return m, xs, us, frames


def _run(f: DynamicsKalman, us: list, frames: list, lag: int, sigma: float | None = None) -> None:
    """Drive ``f`` tick by tick: the frames captured at tick k delivered at tick k + ``lag`` (the
    elbow, then the end effector), then predict and command."""
    due: dict[int, list] = {}
    for k, pts in frames:
        due.setdefault(k + lag, []).append((k, pts))
    for k, u in enumerate(us):
        for kc, pts in due.get(k, []):
            for w in (0, 1):
                f.update_point(kc * DT, w, pts[w], sigma)
        f.predict(k * DT)
        f.command(k * DT, u)


def test_zero_model_error_and_zero_noise_give_the_true_state() -> None:
    m, xs, us, frames = _truth()
    f = DynamicsKalman(m, q_torque=1e-6, q0=(1.2 + 1e-3, -1.4 - 1e-3), sigma=1e-9, gate=None, d0_sigma=2.0)
    _run(f, us, frames, lag=8)
    est = f.estimate((len(us) - 1) * DT)
    assert est is not None
    truth = np.array(xs[-1])
    got = np.array([*est.q, *est.q_dot, *est.d])
    assert np.abs(got - truth).max() < 1e-9, got - truth


@pytest.mark.parametrize("bias", [False, True])
def test_replay_gives_the_posterior_of_the_frames_received_in_capture_order(bias: bool) -> None:
    m, xs, us, frames = _truth(sigma=1e-4, seed=4)
    late = DynamicsKalman(m, q_torque=1.0, q0=(1.2, -1.4), sigma=1e-4, bias=bias)
    in_order = DynamicsKalman(m, q_torque=1.0, q0=(1.2, -1.4), sigma=1e-4, bias=bias)
    frames = [(k, pts) for k, pts in frames if k + 17 < len(us)]  # every frame arrives in time
    _run(late, us, frames, lag=17)  # 17 ms late
    _run(in_order, us, frames, lag=0)
    t = (len(us) - 1) * DT
    a, b = late.estimate(t, cov=True), in_order.estimate(t, cov=True)
    assert a is not None and b is not None and a.P is not None and b.P is not None
    assert np.abs(np.subtract((*a.q, *a.q_dot, *a.d), (*b.q, *b.q_dot, *b.d))).max() <= 1e-12
    assert np.abs(a.P - b.P).max() <= 1e-12 * np.abs(b.P).max()
    assert late.counters == in_order.counters
    assert late.counters.accepted == 2 * len(frames)


def test_a_frame_older_than_the_window_is_counted_too_late_and_not_folded() -> None:
    m, xs, us, frames = _truth(ticks=800)
    f = DynamicsKalman(m, q_torque=1.0, q0=(1.2, -1.4), sigma=1e-4, window=0.1)
    _run(f, us, frames[:100], lag=4)
    t = (len(us) - 1) * DT
    before = f.estimate(t, cov=True)
    n0 = f.counters
    k, pts = frames[-1]
    old = t - 0.1 - 0.02  # captured 20 ms before the window's start
    f.update_point(old, 1, pts[1])
    after = f.estimate(t, cov=True)
    assert f.counters.too_late == n0.too_late + 1 and f.counters.accepted == n0.accepted
    assert before is not None and after is not None and before.P is not None and after.P is not None
    assert after.q == before.q and np.array_equal(after.P, before.P)


def test_the_torque_drives_the_prediction_between_frames() -> None:
    """Without frames the estimate follows the model under the torque applied: one tick's torque
    change moves q by the model's response, bit for bit."""
    m = nominal_model(TABLE_5_2, (0.0, -9.81))
    f = DynamicsKalman(m, q0=(1.0, -1.0))
    for k in range(3):
        f.predict(k * DT)
        f.command(k * DT, (5.0, 1.0) if k == 1 else (0.0, 0.0))
    f.predict(3 * DT)
    x = (1.0, -1.0, 0.0, 0.0, 0.0, 0.0)
    for u in ((0.0, 0.0), (5.0, 1.0), (0.0, 0.0)):
        x = transition(m, x, u, DT)
    est = f.estimate(3 * DT)
    assert est is not None and (*est.q, *est.q_dot) == x[:4]


def test_covariance_stays_symmetric_positive_definite_over_a_noisy_run() -> None:
    m, xs, us, frames = _truth(ticks=3000, sigma=2e-4, seed=5)
    f = DynamicsKalman(m, q_torque=1.0, q0=(1.2, -1.4), bias=True)
    due: dict[int, list] = {}
    for k, pts in frames:
        due.setdefault(k + 17, []).append((k, pts))
    for k, u in enumerate(us):
        f.update_encoder(k * DT, tuple(np.add(xs[k][:2], 3.5e-6 * np.sin(k))))
        for kc, pts in due.get(k, []):
            f.update_point(kc * DT, 1, pts[1], 2e-4)
        f.predict(k * DT)
        f.command(k * DT, u)
        if k % 97 == 0:
            P = f.estimate(k * DT, cov=True).P  # type: ignore[union-attr]
            assert np.abs(P - P.T).max() <= 1e-12 * np.abs(P).max()
            assert np.linalg.eigvalsh(0.5 * (P + P.T)).min() > 0.0


def test_constructor_rejects_bad_numbers_in_one_line() -> None:
    m = nominal_model(TABLE_5_2)
    cases = (({"q_torque": 0.0}, "q_torque must be a positive"), ({"encoder_period": -1.0}, "encoder_period"),
             ({"d0_sigma": math.nan}, "d0_sigma must be a positive"))
    for kw, match in cases:
        with pytest.raises(ConfigError, match=match) as exc:
            DynamicsKalman(m, **kw)
        assert "\n" not in str(exc.value)
