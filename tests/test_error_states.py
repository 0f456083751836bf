"""The dynamics filter's error states: a camera point's error correlated between frames (a
Gauss-Markov process over the marker's image motion) as a state of the filter.

What follows from the theory: the augmented filter is the exact Kalman filter of a linear-Gaussian
system whose measurement noise is that Gauss-Markov process plus white noise, so its NEES over
independent runs is chi-square of its dimension; the same frames taken as white make the filter
overconfident by about (1 + rho) / (1 - rho) where it averages many frames; and a measurement
without its error's parts folds as before, bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from visionsync.dynamics import TABLE_5_2
from visionsync.dynamics.transition import nominal_model, point, transition
from visionsync.estimation.dynamics import DynamicsKalman
from visionsync.measurements import PointError

DT = 1e-3
EVERY = 17  # a frame every 17 ticks (~60 Hz)
SIGMA = 1e-4  # the correlated part's 1-sigma [m]
RHO = 0.9  # its correlation between successive frames
CORR_PX = 1.0
STEP_PX = CORR_PX * math.sqrt(-math.log(RHO))  # the marker's image motion per frame giving RHO


def _truth(ticks: int, q_torque: float = 0.0, seed: int = 0
           ) -> tuple[list[tuple[float, float]], list[tuple[float, ...]]]:
    """The Table 5.2 arm in the vertical plane stepped by the model itself under a PD + gravity
    torque, its disturbance d a random walk of spectral density ``q_torque`` [N^2 m^2/s] (what
    the filter assumes): the torques and the states."""
    m = nominal_model(TABLE_5_2, (0.0, -9.81))
    rng = np.random.default_rng(1000 + seed)
    x: tuple[float, ...] = (1.2, -1.4, 0.0, 0.0, 0.0, 0.0)
    th = m.theta
    us, xs = [], []
    for k in range(ticks):
        q1, q2, v1, v2 = x[:4]
        qt1, qt2 = 1.2 + 0.2 * math.sin(2 * k * DT), -1.4 + 0.1 * math.sin(3 * k * DT)
        a1, a12 = 9.81 * math.cos(q1), 9.81 * math.cos(q1 + q2)
        u = (th[3] * a1 + th[4] * a12 + 40 * (qt1 - q1) - 8 * v1, th[4] * a12 + 30 * (qt2 - q2) - 6 * v2)
        xs.append(x)
        us.append(u)
        x = transition(m, x, u, DT)
        if q_torque:
            dd = math.sqrt(q_torque * DT) * rng.standard_normal(2)
            x = (*x[:4], x[4] + dd[0], x[5] + dd[1])
    return us, xs


US, XS = _truth(1500)


Q_TORQUE = 1e-2


def _nees(slots: bool, seed: int) -> list[float]:
    """The NEES of [q, q'] at every frame after 0.5 s of one run: frames of the end effector whose
    error is a Gauss-Markov process of correlation RHO between frames, the filter told so (slots)
    or taking each frame's error as white of the same variance; the truth's disturbance the random
    walk the filter assumes."""
    m = nominal_model(TABLE_5_2, (0.0, -9.81))
    us, xs = _truth(1500, Q_TORQUE, seed)
    rng = np.random.default_rng(seed)
    f = DynamicsKalman(m, q_torque=Q_TORQUE, q0=(1.2, -1.4), d0_sigma=1e-3, gate=None, robust="none",
                       error_slots=[("cam", 1)] if slots else ())
    e = SIGMA * rng.standard_normal(2)
    out = []
    for k, u in enumerate(us):
        if k % EVERY == 0:
            n = k // EVERY
            e = RHO * e + math.sqrt(1 - RHO * RHO) * SIGMA * rng.standard_normal(2)
            z = np.array(point(m, 1, xs[k][0], xs[k][1])) + e
            if slots:
                f.update_point(k * DT, 1, z, None, "cam", PointError(n * STEP_PX, 0.0, SIGMA, 0.0, CORR_PX))
            else:
                f.update_point(k * DT, 1, z, SIGMA)
            if k * DT > 0.5:
                est = f.estimate(k * DT, cov=True)
                assert est is not None and est.P is not None
                d = np.array([*est.q, *est.q_dot]) - np.array(xs[k][:4])
                out.append(float(d @ np.linalg.solve(est.P[:4, :4], d)))
        f.predict(k * DT)
        f.command(k * DT, u)
    return out


@pytest.mark.slow  # 80 filter runs of 2 s, 7 s of CPU: the fast lane keeps the two below
def test_with_its_error_states_the_filter_is_consistent_and_as_white_it_is_overconfident() -> None:
    """40 runs: the error-state filter's mean NEES is 4 (the dimension of [q, q']) within 3 standard
    errors of the 40 runs' means (a run's frames are correlated: its mean is the independent
    sample) plus the EKF's linearization (5 %); the white filter's is above 1.5 x 4."""
    runs = 40
    states = [np.mean(_nees(True, s)) for s in range(runs)]
    white = [np.mean(_nees(False, s)) for s in range(runs)]
    mean, sem = float(np.mean(states)), float(np.std(states, ddof=1) / math.sqrt(runs))
    assert abs(mean - 4.0) <= 3.0 * sem + 0.05 * 4.0, (mean, sem)
    assert float(np.mean(white)) > 1.5 * 4.0, np.mean(white)


def test_a_measurement_without_its_parts_folds_as_before() -> None:
    m = nominal_model(TABLE_5_2, (0.0, -9.81))
    a = DynamicsKalman(m, q0=(1.2, -1.4), error_slots=[("cam", 1)])
    b = DynamicsKalman(m, q0=(1.2, -1.4))
    rng = np.random.default_rng(3)
    for k, u in enumerate(US[:400]):
        if k % EVERY == 0:
            z = np.array(point(m, 1, XS[k][0], XS[k][1])) + 1e-4 * rng.standard_normal(2)
            for f in (a, b):
                f.update_point(k * DT, 1, z, 1e-4)
        for f in (a, b):
            f.predict(k * DT)
            f.command(k * DT, u)
    ea, eb = a.estimate(0.399, cov=True), b.estimate(0.399, cov=True)
    assert ea is not None and eb is not None and ea.P is not None and eb.P is not None
    assert (ea.q, ea.q_dot, ea.d) == (eb.q, eb.q_dot, eb.d)
    assert np.array_equal(ea.P[:6, :6], eb.P)
    assert a.n == 8 and a.record_row() == b.record_row()


@pytest.mark.parametrize("late", [False, True])
def test_a_late_frame_relinks_the_chain_of_its_slot(late: bool) -> None:
    """Frames delivered 17 ms late (in order) give the posterior of frames received at their
    capture times (the replay relinks each frame's rho to its slot's previous one), to 1e-12."""
    m = nominal_model(TABLE_5_2, (0.0, -9.81))
    rng = np.random.default_rng(5)
    frames = {k: np.array(point(m, 1, XS[k][0], XS[k][1])) + 1e-4 * rng.standard_normal(2)
              for k in range(0, 800, EVERY)}
    fs = []
    for lag in (0, 17 if late else 0):
        f = DynamicsKalman(m, q0=(1.2, -1.4), error_slots=[("cam", 1)])
        due: dict[int, list[int]] = {}
        for k in frames:
            if k + 17 < 800:
                due.setdefault(k + lag, []).append(k)
        for k, u in enumerate(US[:800]):
            for kc in due.get(k, []):
                f.update_point(kc * DT, 1, frames[kc], None, "cam",
                               PointError((kc // EVERY) * STEP_PX, 0.0, SIGMA, 2e-5, CORR_PX))
            f.predict(k * DT)
            f.command(k * DT, u)
        fs.append(f.estimate(0.799, cov=True))
    a, b = fs
    assert a is not None and b is not None and a.P is not None and b.P is not None
    assert np.abs(np.subtract((*a.q, *a.q_dot, *a.d), (*b.q, *b.q_dot, *b.d))).max() <= 1e-12
    assert np.abs(a.P - b.P).max() <= 1e-12 * np.abs(b.P).max()
