"""Robust updates of the camera estimators (``estimator.robust``): beyond the chi-square gate a
measurement is rejected or weighted down by Huber's weight w = sqrt(threshold / d^2).

What follows from the update with S / w in place of S: the gain is w K, so the step of the mean is
w times the full update's step and the covariance reduction w times the full one's, exactly (to
round-off); inside the gate nothing differs from the filter without one; a late outlier replayed
at its capture time gives the posterior of the frames received in order (the weight is recomputed
at every folding of the same prior)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from visionsync.dynamics import TABLE_5_2
from visionsync.dynamics.transition import nominal_model, point, transition
from visionsync.estimation.dynamics import DynamicsKalman
from visionsync.estimation.fused import FusedKalman
from visionsync.estimation.kalman import PointKalman

DT = 1e-3
GATE = 0.9999
THRESHOLD = float(chi2.ppf(GATE, 2))


def _dynamics(robust: str, gate: float | None = GATE) -> DynamicsKalman:
    m = nominal_model(TABLE_5_2, (0.0, -9.81))
    return DynamicsKalman(m, q_torque=1.0, q0=(1.2, -1.4), sigma=1e-4, gate=gate, robust=robust)


def _truth(ticks: int) -> tuple[list[tuple[float, float]], list[tuple[float, ...]]]:
    """The Table 5.2 arm in the vertical plane stepped by the model itself under a PD + gravity
    torque (zero-order hold at 1 kHz): the torques and the states."""
    m = nominal_model(TABLE_5_2, (0.0, -9.81))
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
    return us, xs


US, XS = _truth(600)


def _drive(f: DynamicsKalman, ticks: int, frames: dict[int, tuple[float, float]], lag: int = 0) -> None:
    """The first ``ticks`` ticks of :data:`US`, the end effector measured at the ticks of ``frames``
    (delivered ``lag`` ticks later)."""
    due: dict[int, list[int]] = {}
    for k in frames:
        due.setdefault(k + lag, []).append(k)
    for k in range(ticks):
        for kc in due.get(k, []):
            f.update_point(kc * DT, 1, frames[kc])
        f.predict(k * DT)
        f.command(k * DT, US[k])


def _frames(n: int, every: int = 17, outlier_at: int | None = None, size: float = 0.0
            ) -> dict[int, tuple[float, float]]:
    """The end effector of :data:`XS` every ``every`` ticks with 0.1 mm of noise, one ``size`` [m]
    off along x at tick ``outlier_at``."""
    m = nominal_model(TABLE_5_2, (0.0, -9.81))
    rng = np.random.default_rng(0)
    out = {}
    for k in range(0, n, every):
        z = np.array(point(m, 1, XS[k][0], XS[k][1])) + 1e-4 * rng.standard_normal(2)
        if k == outlier_at:
            z = z + np.array([size, 0.0])
        out[k] = (float(z[0]), float(z[1]))
    return out


def test_huber_scales_the_step_and_the_covariance_reduction_by_its_weight() -> None:
    frames = _frames(340)
    last = max(frames)
    for robust in ("huber", "none"):
        f = _dynamics(robust)
        _drive(f, last + 1, {k: v for k, v in frames.items() if k < last})
        prior = f.estimate(last * DT, cov=True)
        f.update_point(last * DT, 1, (frames[last][0] + 5e-3, frames[last][1]))  # a 5 mm outlier
        post = f.estimate(last * DT, cov=True)
        assert prior is not None and post is not None and prior.P is not None and post.P is not None
        x0 = np.array([*prior.q, *prior.q_dot, *prior.d])
        step = np.array([*post.q, *post.q_dot, *post.d]) - x0
        if robust == "huber":
            huber = (step, prior.P - post.P, f.counters)
        else:
            full = (step, prior.P - post.P)
            d2 = f._hist[-2].info if f._hist[-1].info is None else f._hist[-1].info  # noqa: SLF001
    w = math.sqrt(THRESHOLD / d2)
    assert d2 > THRESHOLD and 0.0 < w < 1.0
    np.testing.assert_allclose(huber[0], w * full[0], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(huber[1], w * full[1], rtol=1e-9, atol=1e-18)
    assert huber[2].downweighted == 1 and huber[2].rejected == 0


def test_inside_the_gate_a_robust_filter_is_the_filter_without_one() -> None:
    frames = _frames(600)
    a, b, c = _dynamics("huber"), _dynamics("reject"), _dynamics("none")
    for f in (a, b, c):
        _drive(f, 600, frames, lag=17)
    ests = [f.estimate(599 * DT, cov=True) for f in (a, b, c)]
    for e in ests[1:]:
        assert e is not None and ests[0] is not None
        assert (e.q, e.q_dot, e.d) == (ests[0].q, ests[0].q_dot, ests[0].d)
        assert np.array_equal(e.P, ests[0].P)
    assert a.counters.downweighted == 0 and b.counters.rejected == 0


def test_reject_refuses_the_outlier_and_keeps_the_posterior() -> None:
    frames = _frames(400, outlier_at=340, size=5e-3)
    clean = {k: v for k, v in frames.items() if k != 340}
    f, g = _dynamics("reject"), _dynamics("reject")
    _drive(f, 400, frames)
    _drive(g, 400, clean)
    a, b = f.estimate(399 * DT, cov=True), g.estimate(399 * DT, cov=True)
    assert a is not None and b is not None
    assert (a.q, a.q_dot) == (b.q, b.q_dot) and np.array_equal(a.P, b.P)
    assert f.counters.rejected == 1 and f.counters.accepted == g.counters.accepted


def test_a_late_outlier_is_weighted_as_one_received_in_order() -> None:
    frames = _frames(600, outlier_at=340, size=5e-3)
    late, in_order = _dynamics("huber"), _dynamics("huber")
    _drive(late, 600, {k: v for k, v in frames.items() if k + 17 < 600}, lag=17)
    _drive(in_order, 600, {k: v for k, v in frames.items() if k + 17 < 600}, lag=0)
    a, b = late.estimate(599 * DT, cov=True), in_order.estimate(599 * DT, cov=True)
    assert a is not None and b is not None and a.P is not None and b.P is not None
    assert np.abs(np.subtract((*a.q, *a.q_dot, *a.d), (*b.q, *b.q_dot, *b.d))).max() <= 1e-12
    assert np.abs(a.P - b.P).max() <= 1e-12 * np.abs(b.P).max()
    assert late.counters.downweighted == in_order.counters.downweighted == 1


@pytest.mark.parametrize("make", [
    lambda robust: PointKalman("cv", q=1.0, sigma=1e-3, gate=GATE, robust=robust),
    lambda robust: FusedKalman(q=1.0, sigma=1e-3, gate=GATE, robust=robust),
])
def test_the_point_filters_scale_by_the_same_weight(make) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(1)
    zs = [0.1 + 1e-3 * rng.standard_normal(2) for _ in range(40)]
    outlier = np.array([0.1 + 0.03, 0.1])
    res = {}
    for robust in ("huber", "none"):
        f = make(robust)
        for k, z in enumerate(zs):
            f.update(k / 60.0, z)
        prior = f.predict_to(40 / 60.0, cov=True)
        f.update(40 / 60.0, outlier)
        post = f.predict_to(40 / 60.0, cov=True)
        res[robust] = (post.p - prior.p, prior.P - post.P, f.counters)
    f = make("none")
    for k, z in enumerate(zs):
        f.update(k / 60.0, z)
    pr = f.predict_to(40 / 60.0, cov=True)
    y = outlier - pr.p
    if pr.P.shape == (4, 4):  # PointKalman: [x, x', y, y']
        S = pr.P[np.ix_([0, 2], [0, 2])] + 1e-6 * np.eye(2)
    else:  # FusedKalman: one 3x3 per axis, h = [1 0 0]
        S = np.eye(2) * (pr.P[0, 0] + 1e-6)
    d2 = float(y @ np.linalg.solve(S, y))
    w = math.sqrt(THRESHOLD / d2)
    np.testing.assert_allclose(res["huber"][0], w * res["none"][0], rtol=1e-9)
    np.testing.assert_allclose(res["huber"][1], w * res["none"][1], rtol=1e-9, atol=1e-15)
    assert res["huber"][2].downweighted == 1
