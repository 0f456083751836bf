"""Kalman estimators of the camera loop: each test checks a number that follows from theory.

Tolerances: chi-square / binomial intervals at 99 % (seeded generators, so each test is
deterministic and fails only on a regression); Riccati and Lyapunov steady states to round-off;
measured values pinned with their sampling margin where there is no closed form.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.stats import binom, chi2

from visionsync.dynamics import PlanarKinematics
from visionsync.errors import ConfigError
from visionsync.estimation import (
    BasePose,
    CameraArmEstimator,
    FiniteDifferenceLowPass,
    FusedKalman,
    PointKalman,
    joints_from_points,
)
from visionsync.estimation.base import EstimatorLost
from visionsync.measurements import JointMeasurement, PointMeasurement

FPS, LATENCY, TICK = 60.0, 0.033, 1e-3


def _cv(dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    """One axis of the white-acceleration model, written out (independent of the code)."""
    F = np.array([[1.0, dt], [0.0, 1.0]])
    Q = q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    return F, Q


def _closed_loop(filt, truth, T: float, sigma: float, seed: int, warm: float = 1.0):
    """60 Hz captures of ``truth(t) -> (p, v)`` with noise sigma, delivered LATENCY later; a 1 kHz
    controller asks ``predict_to`` every tick. Returns the position and velocity errors, (N, 2),
    and the age of the newest delivered measurement at each tick [s], (N,)."""
    rng = np.random.default_rng(seed)
    caps = np.arange(round(T * FPS)) / FPS
    meas = [(tc, truth(tc)[0] + sigma * rng.standard_normal(2)) for tc in caps]
    k, ep, ev, age = 0, [], [], []
    for i in range(round(T / TICK)):
        t = i * TICK
        while k < len(meas) and meas[k][0] + LATENCY <= t + 1e-12:
            filt.update(meas[k][0], meas[k][1], sigma)
            k += 1
        est = filt.predict_to(t)
        if est is not None and t >= warm:
            p, v = truth(t)
            ep.append(est.p - p)
            ev.append(est.v - v)
            age.append(t - meas[k - 1][0])
    return np.array(ep), np.array(ev), np.array(age)


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt((e**2).sum(axis=1).mean()))


# --------------------------------------------------------------------------- statistics
def test_static_point_posterior_is_the_riccati_steady_state_and_errors_the_lyapunov_one() -> None:
    sigma, q, dt = 1e-3, 1e-3, 1.0 / FPS
    kf = PointKalman("cv", q=q, sigma=sigma)
    rng = np.random.default_rng(1)
    p_true = np.array([0.3, -0.2])
    F, Q = _cv(dt, q)
    H, R = np.array([[1.0, 0.0]]), np.array([[sigma**2]])
    P_prior = sla.solve_discrete_are(F.T, H.T, Q, R)
    K = P_prior @ H.T / (H @ P_prior @ H.T + R)
    P_post = P_prior - K @ H @ P_prior
    # The truth is static (no process noise): e+ = (I - K H) F e + K v, so the actual error
    # covariance solves a Lyapunov equation, smaller than the filter's P.
    A = (np.eye(2) - K @ H) @ F
    P_true = sla.solve_discrete_lyapunov(A, K @ R @ K.T)
    spacing, n_samples = 60, 200  # |eig A| = 0.83: samples 60 frames apart correlate < 1e-4
    errors = []
    for k in range(spacing * (n_samples + 1)):
        t = k / FPS
        kf.update(t, p_true + sigma * rng.standard_normal(2))
        if k >= spacing and k % spacing == 0:
            errors.append(kf.predict_to(t).p - p_true)
    P = kf.predict_to(kf.t_last, cov=True).P
    for axis in (0, 1):
        block = P[2 * axis : 2 * axis + 2, 2 * axis : 2 * axis + 2]
        np.testing.assert_allclose(block, P_post, rtol=1e-9)
    stat = float((np.array(errors) ** 2).sum() / P_true[0, 0])
    dof = 2 * n_samples
    assert chi2.ppf(0.005, dof) < stat < chi2.ppf(0.995, dof), (stat, dof)


def test_nees_over_independent_runs_is_within_the_chi2_interval() -> None:
    """Truth drawn from the filter's own model (white acceleration, q); 100 seeded runs."""
    q, sigma, v0, dt, runs, steps = 0.5, 1e-3, 1.0, 1.0 / FPS, 100, 60
    F, Q = _cv(dt, q)
    L = np.linalg.cholesky(Q)
    rng = np.random.default_rng(2)
    nees_first = nees_last = 0.0
    for _ in range(runs):
        kf = PointKalman("cv", q=q, sigma=sigma, v0_sigma=v0)
        x = np.stack([rng.normal(0.0, 0.1, 2), rng.normal(0.0, v0, 2)])  # (pos, vel) x axes
        for k in range(steps):
            if k:
                x = F @ x + L @ rng.standard_normal((2, 2))
            kf.update(k * dt, x[0] + sigma * rng.standard_normal(2))
            est = kf.predict_to(k * dt, cov=True)
            e = np.array([est.p[0] - x[0, 0], est.v[0] - x[1, 0], est.p[1] - x[0, 1], est.v[1] - x[1, 1]])
            nees = float(e @ np.linalg.solve(est.P, e))
            if k == 1:
                nees_first += nees / runs
            elif k == steps - 1:
                nees_last += nees / runs
    lo, hi = chi2.ppf([0.005, 0.995], 4 * runs) / runs
    assert lo < nees_first < hi, (nees_first, lo, hi)
    assert lo < nees_last < hi, (nees_last, lo, hi)


# --------------------------------------------------------------------------- latency
def test_prediction_to_the_control_time_removes_the_latency_error() -> None:
    v = np.array([0.3, -0.4])  # |v| = 0.5 m/s

    def line(t: float) -> tuple[np.ndarray, np.ndarray]:
        return np.array([0.3, 0.1]) + v * t, v

    sigma = 1e-4
    ep, _, _ = _closed_loop(PointKalman("cv", q=1e-2), line, 4.0, sigma, seed=3)
    held, _, age = _closed_loop(FiniteDifferenceLowPass(), line, 4.0, sigma, seed=3)
    lag_v = LATENCY * 0.5
    # Uncompensated: the error is |v| times the age of the newest measurement (33 to 50 ms), plus
    # the measurement noise.
    expected_held = math.sqrt(0.25 * float(np.mean(age**2)) + 2 * sigma**2)
    assert _rms(held) == pytest.approx(expected_held, rel=0.01)
    compensated = _rms(ep)
    assert compensated < 0.2 * lag_v
    assert compensated == pytest.approx(4.4e-4, rel=0.25)  # measured 0.44 mm = 0.027 lag |v|


class _StampedOnArrival:
    """A filter fed each measurement with its arrival time for its capture time (what
    ``estimator.compensate_latency = false`` does to the camera's frames)."""

    def __init__(self, filt: PointKalman) -> None:
        self.filt = filt

    def update(self, t: float, z: np.ndarray, sigma: float) -> None:
        self.filt.update(t + LATENCY, z, sigma)

    def predict_to(self, t: float):  # noqa: ANN201 - the filter's own estimate type
        return self.filt.predict_to(t)


def test_without_its_compensation_the_filter_lags_by_the_latency() -> None:
    """Stamped on arrival, a constant-velocity filter tracks the line shifted by the latency:
    its steady error is |v| LATENCY (16.5 mm here) to within the noise, 40x the compensated one."""
    v = np.array([0.3, -0.4])

    def line(t: float) -> tuple[np.ndarray, np.ndarray]:
        return np.array([0.3, 0.1]) + v * t, v

    sigma = 1e-4
    ep, _, _ = _closed_loop(_StampedOnArrival(PointKalman("cv", q=1e-2)), line, 4.0, sigma, seed=3)
    assert _rms(ep) == pytest.approx(LATENCY * 0.5, rel=0.03)
    comp, _, _ = _closed_loop(PointKalman("cv", q=1e-2), line, 4.0, sigma, seed=3)
    assert _rms(comp) < _rms(ep) / 20


def test_kalman_velocity_at_the_control_time_beats_the_finite_difference_baseline() -> None:
    """A circle of 0.1 m at 0.5 Hz (|v| = 0.31 m/s, |a| = 0.99 m/s^2), sigma = 0.1 mm."""
    A, w, sigma = 0.1, 2 * math.pi * 0.5, 1e-4

    def circle(t: float) -> tuple[np.ndarray, np.ndarray]:
        c, s = math.cos(w * t), math.sin(w * t)
        return np.array([A * c, A * s]), np.array([-A * w * s, A * w * c])

    _, ev, age = _closed_loop(PointKalman("ca", q=1.0), circle, 4.0, sigma, seed=4)
    kalman = _rms(ev)
    baselines = {fc: _rms(_closed_loop(FiniteDifferenceLowPass(f_c=fc), circle, 4.0, sigma, seed=4)[1])
                 for fc in (2.0, 5.0, 10.0, 20.0)}
    # A velocity that is not predicted is at best the exact one at the capture time, which on the
    # circle is off by the chord 2 |v| sin(w age / 2): 41 mm/s RMS over ages of 33 to 50 ms.
    floor = float(np.sqrt(np.mean((2 * A * w * np.sin(w * age / 2)) ** 2)))
    assert min(baselines.values()) > floor, baselines
    assert kalman < 0.5 * floor
    assert kalman == pytest.approx(0.0146, rel=0.25)  # measured 14.6 mm/s


# --------------------------------------------------------------------------- history
def test_out_of_order_delivery_gives_the_in_order_posterior_and_old_ones_are_too_late() -> None:
    rng = np.random.default_rng(5)
    caps = np.arange(90) / FPS
    zs = [np.array([0.2 + 0.3 * t, 0.1 * math.sin(3 * t)]) + 1e-4 * rng.standard_normal(2) for t in caps]
    arrival = caps + LATENCY + rng.uniform(0.0, 0.05, caps.size)  # jitter of 3 frames
    arrival[40] += 0.4  # one frame 0.4 s late: still inside the 0.5 s window
    in_order, shuffled = PointKalman("ca", q=1.0, sigma=1e-4), PointKalman("ca", q=1.0, sigma=1e-4)
    for t, z in zip(caps, zs):
        in_order.update(t, z)
    order = np.argsort(arrival, kind="stable")
    assert (np.diff(caps[order]) < 0).sum() > 20  # really out of order
    for i in order:
        shuffled.update(caps[i], zs[i])
    a = in_order.predict_to(caps[-1], cov=True)
    b = shuffled.predict_to(caps[-1], cov=True)
    np.testing.assert_allclose(b.p, a.p, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.v, a.v, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.P, a.P, rtol=1e-12, atol=0)
    assert shuffled.counters.accepted == in_order.counters.accepted == caps.size
    shuffled.update(caps[-1] - 0.6, zs[0])  # older than the window
    assert shuffled.counters.too_late == 1
    np.testing.assert_array_equal(shuffled.predict_to(caps[-1]).p, b.p)


def test_prediction_does_not_change_the_posterior() -> None:
    kf = PointKalman("cv", q=1.0, sigma=1e-3)
    for k in range(10):
        kf.update(k / FPS, [0.01 * k, 0.0])
    before = kf.predict_to(9 / FPS, cov=True)
    for i in range(100):
        kf.predict_to(9 / FPS + i * TICK, cov=True)
    after = kf.predict_to(9 / FPS, cov=True)
    np.testing.assert_array_equal(after.p, before.p)
    np.testing.assert_array_equal(after.P, before.P)
    dt = 0.05
    F = np.kron(np.eye(2), _cv(dt, 1.0)[0])
    np.testing.assert_allclose(kf.predict_to(9 / FPS + dt, cov=True).P,
                               F @ before.P @ F.T + np.kron(np.eye(2), _cv(dt, 1.0)[1]), rtol=1e-12)


def test_continuous_white_noise_composes_over_split_steps() -> None:
    """Why Q_continuous_white_noise: F(a) Q(b) F(a)^T + Q(a) = Q(a + b) for any split."""
    a, b, q = 0.004, 0.029, 2.0
    Fa, Qa = _cv(a, q)
    _, Qb = _cv(b, q)
    kf = PointKalman("cv", q=q, sigma=1e-3)
    kf.update(0.0, [0.0, 0.0])
    P0 = kf.predict_to(0.0, cov=True).P
    P_ab = kf.predict_to(a + b, cov=True).P
    Fa2, Qa2, Qb2 = (np.kron(np.eye(2), m) for m in (Fa, Qa, Qb))
    Fb2 = np.kron(np.eye(2), _cv(b, q)[0])
    np.testing.assert_allclose(Fa2 @ (Fb2 @ P0 @ Fb2.T + Qb2) @ Fa2.T + Qa2, P_ab, rtol=1e-12)


# --------------------------------------------------------------------------- coasting
def test_coasting_grows_the_covariance_then_the_point_is_lost_and_reacquired() -> None:
    kf = PointKalman("cv", q=1.0, sigma=1e-3, max_coast=0.2)
    for k in range(30):
        kf.update(k / FPS, [0.1, 0.2])
    t_last = 29 / FPS
    traces = []
    for k in range(30, 50):
        kf.update(k / FPS, None)
        traces.append(float(np.trace(kf.predict_to(k / FPS, cov=True).P)))
    assert np.all(np.diff(traces) > 0)
    assert kf.counters.missing == 20
    assert kf.status(t_last + 0.199) == "coasting"
    assert kf.coast_time(t_last + 0.199) == pytest.approx(0.199)
    assert kf.status(t_last + 0.201) == "lost"
    t_new = t_last + 0.5
    kf.update(t_new, [0.9, -0.9])  # 1 m off: would be gated, but the point was lost
    np.testing.assert_array_equal(kf.predict_to(t_new).p, [0.9, -0.9])
    assert kf.status(t_new) == "tracking" and kf.counters.rejected == 0


@pytest.mark.parametrize("fallback", ["encoder", "hold", "stop"])
def test_fallback_once_the_end_effector_is_lost(fallback: str) -> None:
    def factory() -> PointKalman:
        return PointKalman(sigma=1e-3, max_coast=0.25)

    est = CameraArmEstimator("left", (np.eye(3), np.zeros(3)), factory, fallback=fallback)
    assert est.state(0.0) is None and est.status(0.0) == "lost"  # nothing seen yet
    for k in range(20):
        t = k / FPS
        est.update(JointMeasurement(t, "enc", "left", (0.1, 0.2), (0.3, 0.4)))
        est.update(PointMeasurement(t, "cam", "left/ee", (0.5 + 0.01 * k, 0.1, 0.0), 1e-3))
        tracked = est.state(t)
    assert tracked is not None and tracked.x is not None and tracked.x_dot[0] > 0
    est.update(PointMeasurement(20 / FPS, "cam", "left/ee", None))
    assert est.status(20 / FPS) == "coasting"
    t = 19 / FPS + 0.3
    assert est.status(t) == "lost"
    if fallback == "stop":
        with pytest.raises(EstimatorLost, match=r"^arm 'left': point 'left/ee' lost at t = 0\.6167 s "
                                                 r"\(coasted 0\.3000 s > max_coast 0\.2500 s\)$"):
            est.state(t)
        return
    s = est.state(t)
    assert s.q == (0.1, 0.2) and s.q_dot == (0.3, 0.4) and s.t == t
    if fallback == "encoder":
        assert s.x is None and s.x_dot is None
    else:
        assert s.x == tracked.x and s.x_dot == (0.0, 0.0)


# --------------------------------------------------------------------------- gating
def test_gate_rejects_a_50_sigma_outlier_and_keeps_the_posterior() -> None:
    sigma = 1e-3
    kf = PointKalman("cv", q=1.0, sigma=sigma)
    rng = np.random.default_rng(6)
    for k in range(60):
        kf.update(k / FPS, 0.1 + sigma * rng.standard_normal(2))
    before = kf.predict_to(59 / FPS, cov=True)
    kf.update(60 / FPS, [0.1 + 50 * sigma, 0.1])
    assert kf.counters.rejected == 1 and kf.status(60 / FPS) == "coasting"
    np.testing.assert_array_equal(kf.predict_to(59 / FPS, cov=True).P, before.P)
    kf.update(61 / FPS, 0.1 + sigma * rng.standard_normal(2))
    assert kf.counters == (61, 1, 0, 0, 0) and kf.status(61 / FPS) == "tracking"


@pytest.mark.parametrize("gate", [0.99, 0.9999])
def test_gate_rejects_ordinary_measurements_at_the_chi2_rate(gate: float) -> None:
    """Truth from the model: after an accepted measurement d^2 ~ chi2(2), so these "fresh"
    rejections ~ Binomial(trials, 1 - gate). (A rejection is often followed by more: the state
    really deviated, and rejecting it conditions the next innovation on that; not counted.)"""
    q, sigma, dt, n = 0.5, 1e-3, 1.0 / FPS, 3000
    F, Q = _cv(dt, q)
    L = np.linalg.cholesky(Q)
    rng = np.random.default_rng(7)
    kf = PointKalman("cv", q=q, sigma=sigma, gate=gate)
    x = np.zeros((2, 2))
    fresh = trials = 0
    prev_accepted = False
    for k in range(n + 1):
        x = F @ x + L @ rng.standard_normal((2, 2))
        before = kf.counters
        kf.update(k * dt, x[0] + sigma * rng.standard_normal(2))
        if prev_accepted and k >= 2:  # the first two pass ungated (two-point initiation)
            trials += 1
            fresh += kf.counters.rejected - before.rejected
        prev_accepted = kf.counters.accepted > before.accepted
    lo, hi = binom.interval(0.99, trials, 1 - gate)
    assert trials > 0.95 * n and lo <= fresh <= hi, (fresh, trials, lo, hi)


# --------------------------------------------------------------------------- baseline
def test_baseline_low_pass_follows_a_velocity_step_with_its_time_constant() -> None:
    f_c, dt = 5.0, 1.0 / FPS
    fd = FiniteDifferenceLowPass(f_c=f_c)
    p = 0.0
    for k in range(10):  # at rest, then 0.2 m/s from frame 10 on
        fd.update(k * dt, [p, 0.0])
    alpha = 1 - math.exp(-2 * math.pi * f_c * dt)
    for j in range(1, 8):
        p += 0.2 * dt
        fd.update((9 + j) * dt, [p, 0.0])
        assert fd.predict_to(1.0).v[0] == pytest.approx(0.2 * (1 - (1 - alpha) ** j), rel=1e-9)
    assert fd.predict_to(1.0).p[0] == p  # zero-order hold
    fd.update(0.0, [0.0, 0.0])
    assert fd.counters.too_late == 1


# --------------------------------------------------------------------------- arm estimators
def _rotation(rng: np.random.Generator) -> np.ndarray:
    Q, R = np.linalg.qr(rng.standard_normal((3, 3)))
    Q = Q @ np.diag(np.sign(np.diag(R)))
    return Q if np.linalg.det(Q) > 0 else -Q


def test_vision_only_angles_from_exact_points_and_rates_from_the_inverse_jacobian() -> None:
    rng = np.random.default_rng(8)
    kin = PlanarKinematics(0.316, 0.384)
    R, p0 = _rotation(rng), rng.normal(0.0, 1.0, 3)
    for i in range(20):
        q = rng.uniform(-math.pi, math.pi, 2)
        q_dot = rng.normal(0.0, 1.0, 2)
        est = CameraArmEstimator("right", BasePose(R, p0), lambda: PointKalman(sigma=1e-3), encoders=False,
                                 fallback="hold")
        for name, pb in (("right/elbow", kin.elbow(q)), ("right/ee", kin.fk(q))):
            est.update(PointMeasurement(0.1, "cam", name, tuple(p0 + R @ np.r_[pb, 0.0]), 1e-3))
        s = est.state(0.1)
        np.testing.assert_allclose(s.q, q, rtol=0, atol=1e-12, err_msg=f"config {i}")
        np.testing.assert_allclose(s.x, kin.fk(q), rtol=0, atol=1e-12)
        e_dot = kin.l1 * q_dot[0] * np.array([-math.sin(q[0]), math.cos(q[0])])
        x_dot = kin.jacobian(q) @ q_dot
        _, w = joints_from_points(kin.elbow(q), kin.fk(q), e_dot, x_dot)
        np.testing.assert_allclose(w, kin.jacobian_inv(q) @ x_dot, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("factory", [FiniteDifferenceLowPass, lambda: PointKalman(sigma=1e-3)])
def test_either_point_filter_plugs_in_and_sees_its_point_in_the_believed_base_frame(factory) -> None:
    rng = np.random.default_rng(10)
    R, p0 = _rotation(rng), np.array([0.4, -0.3, 0.9])
    est = CameraArmEstimator("left", BasePose(R, p0), factory)
    x_base = np.array([0.25, 0.35])
    est.update(JointMeasurement(0.0, "enc", "left", (0.5, 0.6), (0.0, 0.0)))
    est.update(JointMeasurement(0.0, "enc", "right", (9.0, 9.0), (9.0, 9.0)))  # not this arm
    est.update(PointMeasurement(0.0, "cam", "left/ee", tuple(p0 + R @ np.r_[x_base, 0.0]), 1e-3))
    est.update(PointMeasurement(0.0, "cam", "right/ee", (5.0, 5.0, 5.0), 1e-3))  # not this arm
    s = est.state(0.01)
    assert s.q == (0.5, 0.6) and s.t == 0.01
    np.testing.assert_allclose(s.x, x_base, rtol=0, atol=1e-15)
    assert est.counters == {"left/ee": (1, 0, 0, 0, 0)}


def test_fused_filter_estimates_a_5_mm_encoder_bias_within_a_second() -> None:
    kin = PlanarKinematics(0.316, 0.384)
    b = np.array([4e-3, -3e-3])  # |b| = 5 mm
    sigma_cam, rng = 5e-4, np.random.default_rng(9)
    R, p0 = _rotation(rng), np.array([0.5, 0.2, 0.8])

    def q_of(t: float) -> np.ndarray:
        return np.array([0.4 + 0.5 * math.sin(math.pi * t), 1.2 + 0.4 * math.cos(1.4 * math.pi * t)])

    est = CameraArmEstimator("left", BasePose(R, p0), lambda: FusedKalman(q=100.0, sigma_enc=1e-5), bias=True,
                             kinematics=kin)
    frames = []
    for k in range(round(1.2 * FPS)):
        tc = k / FPS
        p_world = p0 + R @ np.r_[kin.fk(q_of(tc)) - b, 0.0] + sigma_cam * rng.standard_normal(3)
        frames.append(PointMeasurement(tc, "cam", "left/ee", tuple(p_world), sigma_cam))
    j, errors, P_min_eig = 0, [], math.inf
    filt = est.filters["left/ee"]
    for i in range(round((1.0 + LATENCY) / TICK) + 1):
        t = i * TICK
        est.update(JointMeasurement(t, "enc", "left", tuple(q_of(t))))
        while frames[j].t + LATENCY <= t + 1e-12:
            est.update(frames[j])
            j += 1
        s = est.state(t)
        P_min_eig = min(P_min_eig, float(np.linalg.eigvalsh(filt.predict_to(t, cov=True).P).min()))
        if t >= 0.5:
            errors.append(np.array(s.x) - (kin.fk(q_of(t)) - b))
    n_cam = filt.counters.accepted
    assert n_cam == 61 and P_min_eig > 0
    # The encoder fixes x + b to 10 um, so each frame measures b with sigma_cam: sigma_b ~ sigma/sqrt(n).
    assert filt.bias_sigma == pytest.approx(sigma_cam / math.sqrt(n_cam), rel=0.05)
    e_b = filt.bias - b
    assert float(e_b @ e_b) / filt.bias_sigma**2 < chi2.ppf(0.999, 2), e_b
    x_rms = _rms(np.array(errors))
    assert x_rms < 0.03 * np.linalg.norm(b)  # far below the 5 mm of the encoder alone
    assert x_rms == pytest.approx(7e-5, rel=0.5)


# --------------------------------------------------------------------------- configuration
@pytest.mark.parametrize(
    ("build", "match"),
    [
        (lambda: PointKalman("cj"), r"^unknown model 'cj'; valid: cv, ca$"),
        (lambda: PointKalman(q=0.0), r"^q must be a positive finite number \[m\^2/s\^3\], got 0\.0$"),
        (lambda: PointKalman(sigma=-1e-3), r"^sigma must be a positive finite number \[m\], got -0\.001$"),
        (lambda: PointKalman(max_coast=0), r"^max_coast must be a positive finite number \[s\], got 0$"),
        (lambda: PointKalman(gate=1.5), r"^gate must be a probability in \(0, 1\) or None, got 1\.5$"),
        (lambda: PointKalman(R=[[1e-6, 2e-6], [2e-6, 1e-6]]),
         r"^R must be positive definite; eigenvalues -1e-06, 3e-06 \[m\^2\]$"),
        (lambda: PointKalman(R=[[1e-6, 0.0], [1e-9, 1e-6]]), r"^R must be symmetric, got "),
        (lambda: FusedKalman(q_bias=-1.0), r"^q_bias must be a positive finite number \[m\^2/s\], got -1\.0"),
        (lambda: FiniteDifferenceLowPass(f_c=0.0), r"^f_c must be a positive finite number \[Hz\]"),
        (lambda: CameraArmEstimator("a", (np.eye(3), np.zeros(3)), PointKalman, encoders=False, bias=True,
                                    fallback="hold"),
         r"^bias \(the hand-measured base's bias a state\) needs the encoders' q: encoders=True$"),
        (lambda: CameraArmEstimator("a", (np.eye(3), np.zeros(3)), PointKalman, fallback="brake"),
         r"^unknown fallback 'brake'; valid: encoder, hold, stop$"),
        (lambda: CameraArmEstimator("a", (np.eye(3), np.zeros(3)), PointKalman, encoders=False),
         r"^fallback 'encoder' needs encoders, which the arm's sensors have not; valid: hold, stop$"),
        (lambda: CameraArmEstimator("a", (np.eye(3), np.zeros(3)), PointKalman, bias=True,
                                    kinematics=PlanarKinematics(1.0, 1.0)),
         r"^bias \(the hand-measured base's bias a state\) needs a point_filter_factory that builds "
         r"FusedKalman, got PointKalman$"),
        (lambda: CameraArmEstimator("a", (np.eye(3), np.zeros(3)), FusedKalman, bias=True),
         r"^bias \(the hand-measured base's bias a state\) needs the arm's kinematics"),
        (lambda: BasePose(2 * np.eye(3), np.zeros(3)), r"^R_world_base is not a rotation"),
    ],
)
def test_constructors_reject_bad_arguments_with_one_line(build, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        build()


def test_a_measurement_without_sigma_needs_a_configured_one() -> None:
    with pytest.raises(ConfigError, match=r"no finite positive sigma \(inf\)"):
        PointKalman().update(0.0, [0.0, 0.0], float("inf"))
