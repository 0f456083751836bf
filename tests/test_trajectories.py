"""Desired trajectories (eqs. 3.25, 3.30–3.32 corrected, 5.1–5.3) and their feasibility check."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from visionsync.dynamics import TABLE_3_1, TABLE_5_2, PlanarKinematics
from visionsync.errors import ConfigError, TrajectoryError
from visionsync.trajectories import Cubic, GraspPoint, Sinusoid, check_task_trajectory, sample

EPS = np.finfo(float).eps

#: The pot's path, eq. (5.1): from p_0 = (-0.05, 0.4) to p_f = (0.2, 0.4) in t_f = 5 s.
POT = Cubic((-0.05, 0.4), (0.2, 0.4), 5.0)


# ------------------------------------------------------------------ cubic
def test_cubic_endpoints_and_rest_to_rest() -> None:
    rng = np.random.default_rng(31)
    for _ in range(20):
        start, end = tuple(rng.uniform(-1, 1, 2)), tuple(rng.uniform(-1, 1, 2))
        t_f = float(rng.uniform(0.5, 10.0))
        c = Cubic(start, end, t_f)  # type: ignore[arg-type]
        p0 = c.evaluate(0.0)
        pf = c.evaluate(t_f)
        np.testing.assert_allclose(p0[0:2], start, rtol=0, atol=4 * EPS)
        np.testing.assert_allclose(p0[2:4], 0.0, atol=0)
        np.testing.assert_allclose(pf[0:2], end, rtol=0, atol=4 * EPS)
        np.testing.assert_allclose(pf[2:4], 0.0, atol=0)
        # Velocity at t_f from the left, still on the polynomial branch, also vanishes.
        just_before = c.evaluate(t_f * (1 - 1e-12))
        np.testing.assert_allclose(just_before[2:4], 0.0, atol=1e-10)
        # Held at the end afterwards.
        assert c.evaluate(t_f + 3.0) == (end[0], end[1], 0.0, 0.0, 0.0, 0.0)


def test_cubic_coefficients_eq_3_31_3_32_corrected() -> None:
    """A = −2Δ/t_f³, B = 3Δ/t_f², constant term = start (the source's 'C t' is a typo)."""
    rng = np.random.default_rng(32)
    for _ in range(20):
        start, end = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
        t_f = float(rng.uniform(0.5, 10.0))
        c = Cubic(tuple(start), tuple(end), t_f)  # type: ignore[arg-type]
        A, B, C = c.coefficients()
        delta = end - start
        np.testing.assert_allclose(A, -2 * delta / t_f**3, rtol=1e-15)
        np.testing.assert_allclose(B, 3 * delta / t_f**2, rtol=1e-15)
        np.testing.assert_array_equal(C, start)
        # (3.31) solved as written: [t³ t²; 3t² 2t] [A; B] = [Δ; 0].
        for i in range(2):
            M = np.array([[t_f**3, t_f**2], [3 * t_f**2, 2 * t_f]])
            np.testing.assert_allclose(np.linalg.solve(M, [delta[i], 0.0]), [A[i], B[i]], rtol=1e-12)
        # Before t_f only: from t_f on the path is held (zero acceleration, a step from −6Δ/t_f²).
        for t in np.linspace(0.0, t_f, 11)[:-1]:
            p = c.evaluate(float(t))
            np.testing.assert_allclose(p[0:2], A * t**3 + B * t**2 + C, rtol=0, atol=8 * EPS)
            np.testing.assert_allclose(p[2:4], 3 * A * t**2 + 2 * B * t, rtol=0, atol=8 * EPS / t_f)
            np.testing.assert_allclose(p[4:6], 6 * A * t + 2 * B, rtol=0, atol=16 * EPS / t_f**2)


def test_pot_path_eq_5_1() -> None:
    """x_pot = −0.004 t³ + 0.03 t² − 0.05, y_pot = 0.4."""
    A, B, C = POT.coefficients()
    np.testing.assert_allclose(A, [-0.004, 0.0], atol=1e-17)
    np.testing.assert_allclose(B, [0.03, 0.0], atol=1e-17)
    np.testing.assert_allclose(C, [-0.05, 0.4], atol=0)
    for t in np.linspace(0.0, 5.0, 51):
        p = POT.evaluate(float(t))
        assert p[0] == pytest.approx(-0.004 * t**3 + 0.03 * t**2 - 0.05, abs=1e-15)
        assert p[1] == pytest.approx(0.4, abs=1e-16)


def test_cubic_rejects_non_positive_duration() -> None:
    with pytest.raises(ConfigError, match=r"t_f must be > 0, got 0"):
        Cubic((0, 0), (1, 1), 0.0)


# ------------------------------------------------------------------ derivatives
def assert_matches_finite_differences(
    traj: object, times: np.ndarray, h: float, third: float, size: float
) -> None:
    """Analytic v, a against central differences of p and v.

    Truncation h²/6 · |p'''| (resp. |p''''|, bounded by ``third`` · ω-like factors folded in the
    caller) plus round-off 4 eps · size / h.
    """
    for t in times:
        pm, p0, pp = (np.array(traj.evaluate(float(t + k * h))) for k in (-1, 0, 1))  # type: ignore[attr-defined]
        v_fd = (pp[0:2] - pm[0:2]) / (2 * h)
        a_fd = (pp[2:4] - pm[2:4]) / (2 * h)
        tol = h**2 / 6 * third + 4 * EPS * size / h
        np.testing.assert_allclose(p0[2:4], v_fd, rtol=0, atol=tol)
        np.testing.assert_allclose(p0[4:6], a_fd, rtol=0, atol=tol)


def test_sinusoid_derivatives() -> None:
    rng = np.random.default_rng(33)
    for _ in range(10):
        amp = tuple(rng.uniform(-1, 1, 2))
        omega = float(rng.uniform(0.5, 5.0))
        s = Sinusoid(amp, omega, float(rng.uniform(-3, 3)), tuple(rng.uniform(-1, 1, 2)))  # type: ignore[arg-type]
        a = max(abs(amp[0]), abs(amp[1]))
        # |p'''| = a ω³, |v'''| = a ω⁴.
        assert_matches_finite_differences(
            s, rng.uniform(0, 10, 10), 1e-4, a * max(omega**3, omega**4), a * omega**2 + 2
        )


def test_sinusoid_eq_3_25() -> None:
    s = Sinusoid((math.radians(30), math.radians(45)), math.pi)
    p = s.evaluate(0.5)
    assert p[0:2] == pytest.approx((math.radians(30), math.radians(45)), abs=1e-15)
    assert p[2:4] == pytest.approx((0.0, 0.0), abs=1e-15)


def test_cubic_derivatives() -> None:
    rng = np.random.default_rng(34)
    for _ in range(10):
        start, end = tuple(rng.uniform(-1, 1, 2)), tuple(rng.uniform(-1, 1, 2))
        t_f = float(rng.uniform(1.0, 10.0))
        c = Cubic(start, end, t_f)  # type: ignore[arg-type]
        d = float(np.abs(np.subtract(end, start)).max())
        # p''' = 6A = 12Δ/t_f³ exactly (no truncation error on p beyond round-off); v''' = 0.
        times = rng.uniform(0.01 * t_f, 0.99 * t_f, 10)
        assert_matches_finite_differences(c, times, 1e-4, 12 * d / t_f**3, 2.0)


def test_grasp_point_derivatives() -> None:
    rng = np.random.default_rng(35)
    for _ in range(10):
        heading = float(rng.uniform(-math.pi, math.pi))
        g = GraspPoint(
            Sinusoid((0.2, 0.1), 2.0, 0.3, (0.1, 0.4)),
            tuple(rng.uniform(-0.2, 0.2, 2)),  # type: ignore[arg-type]
            tuple(rng.uniform(-0.5, 0.5, 2)),  # type: ignore[arg-type]
            heading,
        )
        assert_matches_finite_differences(g, rng.uniform(0, 5, 10), 1e-4, 0.3 * 2.0**4, 0.3 * 4 + 2)


def test_grasp_point_is_rigid_transform_of_object_path() -> None:
    """|x_i(t) − x_i(0)| = |p(t) − p(0)| for any heading (translation + rotation)."""
    heading = 0.7
    g = GraspPoint(POT, (-0.1, 0.0), (-0.4, 0.0), heading)
    x, _, _ = sample(g, np.linspace(0, 5, 21))
    p, _, _ = sample(POT, np.linspace(0, 5, 21))
    np.testing.assert_allclose(np.linalg.norm(x - x[0], axis=1), np.linalg.norm(p - p[0], axis=1), atol=1e-15)


def test_grasp_points_eqs_5_2_and_5_3() -> None:
    """Bases at x = ∓0.4 m, grasps at ∓0.1 m from the pot centre (Table 5.1 corrected)."""
    left = GraspPoint(POT, (-0.1, 0.0), (-0.4, 0.0))
    right = GraspPoint(POT, (0.1, 0.0), (0.4, 0.0))
    for t in np.linspace(0.0, 5.0, 51):
        xl, xr = left.evaluate(float(t)), right.evaluate(float(t))
        assert xl[0] == pytest.approx(-0.004 * t**3 + 0.03 * t**2 + 0.25, abs=1e-15)  # (5.2)
        assert xr[0] == pytest.approx(-0.004 * t**3 + 0.03 * t**2 - 0.35, abs=1e-15)  # (5.3)
        assert xl[1] == pytest.approx(0.4, abs=1e-16)
        assert xr[1] == pytest.approx(0.4, abs=1e-16)
        assert xl[2:] == pytest.approx(xr[2:], abs=1e-16)  # the pot is rigid: same v, a


# ------------------------------------------------------------------ feasibility
_T_MSG = re.compile(r"at t = ([0-9.]+) s")


def test_check_task_trajectory_accepts_thesis_paths() -> None:
    kin = PlanarKinematics(TABLE_3_1.l1, TABLE_3_1.l2)
    sign = check_task_trajectory(
        Cubic((0.594, 0.078), (0.246, 0.472), 10.0),
        kin,
        arm="arm",
        elbow="up",
        duration=10.0,
        min_abs_sin_q2=0.05,
    )
    assert sign == -1.0  # x > 0: the elbow above the line needs q2 < 0
    kin5 = PlanarKinematics(TABLE_5_2.l1, TABLE_5_2.l2)
    for grasp, base in (((-0.1, 0.0), (-0.4, 0.0)), ((0.1, 0.0), (0.4, 0.0))):
        check_task_trajectory(
            GraspPoint(POT, grasp, base),
            kin5,
            arm="x",
            elbow="up",
            duration=5.0,
            min_abs_sin_q2=0.05,
        )


def test_check_task_trajectory_unreachable_names_arm_time_and_point() -> None:
    """A straight path from (0.5, 0.5) to (3, 0.5) leaves the reach l1 + l2 = 2.2 m."""
    kin = PlanarKinematics(TABLE_3_1.l1, TABLE_3_1.l2)
    path = Cubic((0.5, 0.5), (3.0, 0.5), 10.0)
    n = 2001
    expected = r"arm 'left' at t = [0-9.]+ s: point \(.*\) m is out of reach"
    with pytest.raises(TrajectoryError, match=expected) as info:
        check_task_trajectory(
            path, kin, arm="left", elbow="up", duration=10.0, min_abs_sin_q2=0.05, n_samples=n
        )
    t_reported = float(_T_MSG.search(str(info.value)).group(1))  # type: ignore[union-attr]
    # Analytic crossing: x(t) = sqrt(2.2² − 0.5²); the first sample beyond it is reported.
    x_cross = math.sqrt(2.2**2 - 0.5**2)
    tau = np.linspace(0, 1, 100001)
    t_cross = 10.0 * tau[np.argmax(0.5 + 2.5 * tau**2 * (3 - 2 * tau) > x_cross)]
    dt = 10.0 / (n - 1)
    assert t_cross - 1e-4 <= t_reported <= t_cross + dt + 1e-3
    # The reported point is the path's position at that time.
    m = re.search(r"point \(([-0-9.]+), ([-0-9.]+)\) m", str(info.value))
    assert m is not None
    point = [float(m.group(1)), float(m.group(2))]
    np.testing.assert_allclose(point, path.evaluate(t_reported)[:2], atol=1e-3)


@pytest.mark.parametrize(
    ("end", "which"),
    [((2.18, 0.0), "q2 near 0 (stretched)"), ((0.25, 0.0), "q2 near pi (folded)")],
)
def test_check_task_trajectory_singularity_margin(end: tuple[float, float], which: str) -> None:
    """Both singular families are caught: |x| → l1 + l2 (q2 → 0) and |x| → |l1 − l2| (q2 → π)."""
    kin = PlanarKinematics(TABLE_3_1.l1, TABLE_3_1.l2)
    path = Cubic((1.2, 0.8), end, 4.0)
    margin = 0.3
    with pytest.raises(
        TrajectoryError,
        match=r"arm 'right' at t = [0-9.]+ s: x_d = .* needs q = .* deg, "
        r"\|sin q2\| = [0-9.]+ < singularity margin 0\.3",
    ) as info:
        check_task_trajectory(path, kin, arm="right", elbow="up", duration=4.0, min_abs_sin_q2=margin)
    msg = str(info.value)
    t = float(_T_MSG.search(msg).group(1))  # type: ignore[union-attr]
    q_msg = re.search(r"needs q = \(([-0-9.]+), ([-0-9.]+)\) deg", msg)
    assert q_msg is not None
    sign = kin.elbow_sign(path.evaluate(0.0)[:2], "up")
    q = np.degrees(kin.ik(np.array(path.evaluate(t)[:2]), sign))
    np.testing.assert_allclose([float(q_msg.group(1)), float(q_msg.group(2))], q, atol=0.01)
    assert abs(math.sin(math.radians(q[1]))) < margin
    assert (abs(q[1]) < 90.0) == which.startswith("q2 near 0")
    # The sample before the reported one is still clear of the margin.
    t_prev = t - 4.0 / 2000
    q_prev = kin.ik(np.array(path.evaluate(t_prev)[:2]), sign)
    assert abs(math.sin(q_prev[1])) >= margin - 1e-3


# ------------------------------------------------------------------ singularities between samples
def _between_samples(touch: float, sign: float, n: int = 2001, duration: float = 2.0) -> Sinusoid:
    """A periodic path along x whose every extreme falls midway between two of the n samples.

    Period 20 samples: extremes at t = (10.5 + 20 k) dt, where the samples sit at ±dt/2, a phase
    of ±0.157 rad away. ``sign`` +1: the maxima reach |x| = ``touch``; -1: the minima do.
    """
    dt = duration / (n - 1)
    omega = 2 * math.pi / (20 * dt)
    amp = 0.5
    phase = math.pi / 2 - omega * 10.5 * dt  # a maximum of sin at the first midpoint
    return Sinusoid((sign * amp, 0.0), omega, phase, (touch - sign * amp, 0.0))


def _sampled_min_abs_sin_q2(path: Sinusoid, kin: PlanarKinematics, n: int = 2001,
                            duration: float = 2.0) -> float:
    x, _, _ = sample(path, np.linspace(0.0, duration, n))
    c = (np.sum(x * x, axis=1) - kin.l1**2 - kin.l2**2) / (2 * kin.l1 * kin.l2)
    return float(np.sqrt(np.min(1 - c * c)))


@pytest.mark.parametrize(
    ("touch", "sign", "margin", "expect"),
    [
        (2.1999, 1.0, 0.05, r"\|sin q2\| = 0\.019\d < singularity margin 0\.05"),  # inside the margin
        (2.2, 1.0, 0.05, r"(out of reach|\|sin q2\| = 0\.0000 < singularity margin)"),  # touches
        (2.201, 1.0, 0.05, r"point \(2\.2010, 0\.0000\) m is out of reach"),  # 1 mm beyond reach
        (0.2, -1.0, 0.02, r"(out of reach|\|sin q2\| = 0\.0000 < singularity margin 0\.02)"),  # folded
    ],
)
def test_a_singularity_between_two_samples_is_found(
    touch: float, sign: float, margin: float, expect: str
) -> None:
    """Every one of the 2001 samples is clear of the margin; the path between them is not."""
    kin = PlanarKinematics(TABLE_3_1.l1, TABLE_3_1.l2)  # reach 0.2 .. 2.2 m
    path = _between_samples(touch, sign)
    if touch <= 2.2:
        assert _sampled_min_abs_sin_q2(path, kin) > 2 * margin  # the samples alone pass
    with pytest.raises(TrajectoryError, match=rf"^arm 'a' at t = [0-9.]+ s: .*{expect}") as info:
        check_task_trajectory(path, kin, arm="a", elbow="up", duration=2.0, min_abs_sin_q2=margin)
    t = float(_T_MSG.search(str(info.value)).group(1))  # type: ignore[union-attr]
    assert abs(t - 10.5 * 0.001) < 0.001  # the first extreme, between samples 10 and 11


def test_a_path_that_stays_clear_between_samples_passes() -> None:
    """The same periodic path, its peaks 1 mm short of full stretch: |sin q2| >= 0.0605 > 0.05."""
    kin = PlanarKinematics(TABLE_3_1.l1, TABLE_3_1.l2)
    path = _between_samples(2.199, 1.0)
    sign = check_task_trajectory(path, kin, arm="a", elbow="up", duration=2.0, min_abs_sin_q2=0.05)
    assert sign in (-1.0, 1.0)  # it returns the elbow branch instead of raising
    assert _sampled_min_abs_sin_q2(path, kin, n=20001) >= 0.0605  # clear of the margin, finely sampled
