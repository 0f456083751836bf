"""The bases believed from evidence: the weighted least-squares fit of a start-up survey's markers
(visionsync.sensors.startup.fit_base_pose) and what a base error does to the joint angles
(base_error_in_q)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from visionsync.dynamics.arm import elbow_from_trig, fk_from_trig, trig
from visionsync.geometry.base_pose import BasePose
from visionsync.sensors.startup import base_error_in_q, fit_base_pose

KIN = (0.5, 0.45)
Z = np.array([0.0, -1.0, 0.0])  # the markers' normal: a vertical plane, as in the pot scenes


def _basis() -> tuple[np.ndarray, np.ndarray]:
    from visionsync.sensors.startup import _in_plane_basis

    return _in_plane_basis(Z)


def _views(b: np.ndarray, psi: float, sigma: float, rng: np.random.Generator, n: int = 9):  # type: ignore[no-untyped-def]
    """A 3 x 3 survey about q0 = (1.2, -1.4) of a base at plane coordinates ``b`` with heading
    ``psi``: the base, elbow and end-effector markers with isotropic in-plane noise ``sigma``."""
    u, v = _basis()
    views = []
    grid = [(1.2 + a, -1.4 + c) for a in (-0.15, 0.0, 0.15) for c in (-0.15, 0.0, 0.15)][:n]
    for q in grid:
        s1, c1, s12, c12 = trig(*q)
        pts = {"base": np.zeros(2), "elbow": np.array(elbow_from_trig(KIN[0], s1, c1)),
               "ee": np.array(fk_from_trig(KIN[0], KIN[1], s1, c1, s12, c12))}
        R = np.array([[math.cos(psi), -math.sin(psi)], [math.sin(psi), math.cos(psi)]])
        meas = {}
        for name, a in pts.items():
            w = b + R @ a + sigma * rng.standard_normal(2)
            meas[f"left/{name}"] = (w[0] * u + w[1] * v + 0.3 * Z, sigma)
        views.append(({"left": q}, [meas]))
    return views


def _initial(b: np.ndarray, psi: float) -> BasePose:
    u, v = _basis()
    x = math.cos(psi) * u + math.sin(psi) * v
    return BasePose(np.column_stack([x, np.cross(Z, x), Z]), b[0] * u + b[1] * v + 0.3 * Z)


def test_exact_markers_give_the_base_exactly() -> None:
    b, psi = np.array([0.81, -0.27]), 0.05
    pose = fit_base_pose("left", KIN, _views(b, psi, 1e-12, np.random.default_rng(0)), Z,
                         _initial(b + [3e-4, -2e-4], psi + 2e-3))
    u, v = _basis()
    p = pose.p_world_base
    assert abs(p @ u - b[0]) < 1e-9 and abs(p @ v - b[1]) < 1e-9 and abs(p @ Z - 0.3) < 1e-12
    x = pose.R_world_base[:, 0]
    assert abs(math.atan2(x @ v, x @ u) - psi) < 1e-9


def test_the_fitted_covariance_is_the_spread_of_the_fit() -> None:
    """Over 400 surveys of 90 um markers the fit's errors (position along the base's own x, y and
    heading) have the covariance it reports: the average NEES of 3 dof within its 99 % chi-square
    interval, and the survey's 19 points bring the heading below 0.1 mrad (one frame's three
    points: ~0.3 mrad)."""
    from scipy.stats import chi2

    rng = np.random.default_rng(1)
    b, psi = np.array([0.81, -0.27]), 0.05
    nees, heading = [], []
    for _ in range(400):
        pose = fit_base_pose("left", KIN, _views(b, psi, 9e-5, rng), Z, _initial(b, psi))
        assert pose.cov is not None
        u, v = _basis()
        x = pose.R_world_base[:, 0]
        d_uv = np.array([pose.p_world_base @ u - b[0], pose.p_world_base @ v - b[1]])
        c, s = math.cos(psi), math.sin(psi)
        e = np.array([c * d_uv[0] + s * d_uv[1], -s * d_uv[0] + c * d_uv[1], math.atan2(x @ v, x @ u) - psi])
        nees.append(float(e @ np.linalg.solve(pose.cov, e)))
        heading.append(math.sqrt(pose.cov[2, 2]))
    lo, hi = chi2.ppf([0.005, 0.995], 3 * 400)
    assert lo / 400 <= np.mean(nees) <= hi / 400, np.mean(nees)
    assert np.mean(heading) < 1e-4


def test_too_few_markers_are_refused() -> None:
    from visionsync.errors import ConfigError

    b, psi = np.array([0.8, -0.3]), 0.0
    views = _views(b, psi, 1e-4, np.random.default_rng(2), n=1)
    views[0][1][0].pop("left/ee")
    views[0][1][0].pop("left/elbow")
    with pytest.raises(ConfigError, match=r"the base of arm 'left' was seen in 1 marker measurement\(s\) "
                       r"over the start-up survey; the fit needs 3"):
        fit_base_pose("left", KIN, views, Z, _initial(b, psi))


def test_a_heading_error_is_a_q1_error_and_a_shift_its_inverse_kinematics() -> None:
    """A base believed turned by d shows the arm turned by -d: dq = (-d, 0) to first order (the
    least-squares step of the linearized points: relative error below d). A base believed
    shifted by s: the least-squares dq of the elbow's and end effector's displacement -s, which is
    J^+ (-s, -s) (checked against the pseudo-inverse of the points' Jacobian)."""
    q0 = (1.2, -1.4)
    d = 1e-3
    dq = base_error_in_q((0.8, 0.0, 0.1), (0.8, 0.0, 0.1 + d), q0, KIN)
    assert dq[0] == pytest.approx(-d, rel=d) and abs(dq[1]) < d * d
    s = np.array([2e-4, -1e-4])
    h = 0.1
    dq = base_error_in_q((0.8, 0.0, h), (0.8 + s[0], s[1], h), q0, KIN)
    l1, l2 = KIN
    s1, c1, s12, c12 = trig(*q0)
    J = np.array([[-l1 * s1, 0.0], [l1 * c1, 0.0], [-l1 * s1 - l2 * s12, -l2 * s12],
                  [l1 * c1 + l2 * c12, l2 * c12]])
    shift = np.array([[math.cos(h), math.sin(h)], [-math.sin(h), math.cos(h)]]) @ (-s)  # in the base frame
    want = np.linalg.pinv(J) @ np.concatenate([shift, shift])
    np.testing.assert_allclose(dq, want, rtol=1e-9)
