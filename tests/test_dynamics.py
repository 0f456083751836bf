"""Planar arm model and regressor against first principles (eqs. 3.4–3.13 as corrected).

Every check runs at >= 50 seeded random states. Tolerances follow from float round-off
(eps = 2.2e-16 times the size of the terms) or, for finite differences, from the truncation error
of a central difference, h²/6 · |f'''|, plus its round-off, eps · |f| / h.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from visionsync.dynamics import (
    PLANAR3,
    PLANAR5,
    TABLE_3_1,
    TABLE_4_1_ARM2,
    TABLE_5_2,
    ArmParams,
    PlanarArm,
    PlanarKinematics,
    regressor_model,
)
from visionsync.errors import ConfigError, SingularityError, TrajectoryError

EPS = np.finfo(float).eps
N_STATES = 60
TABLES = {"table_3_1": TABLE_3_1, "table_4_1_arm2": TABLE_4_1_ARM2, "table_5_2": TABLE_5_2}


def _random_params(rng: np.random.Generator) -> ArmParams:
    l1, l2 = rng.uniform(0.2, 1.5, 2)
    return ArmParams(
        l1=l1, lc1=l1 * rng.uniform(0.1, 0.9), m1=rng.uniform(0.5, 5.0), I1=rng.uniform(0.01, 0.5),
        l2=l2, lc2=l2 * rng.uniform(0.1, 0.9), m2=rng.uniform(0.5, 8.0), I2=rng.uniform(0.01, 0.5),
    )


def _param_sets(rng: np.random.Generator) -> list[ArmParams]:
    return [*TABLES.values(), *(_random_params(rng) for _ in range(3))]


def _states(rng: np.random.Generator, n: int = N_STATES) -> np.ndarray:
    """Rows (q1, q2, q1_dot, q2_dot, q_r_dot1, q_r_dot2, q_r_ddot1, q_r_ddot2)."""
    q = rng.uniform(-math.pi, math.pi, (n, 2))
    rest = rng.uniform(-5.0, 5.0, (n, 6))
    return np.hstack([q, rest])


def _q_away_from_singularity(rng: np.random.Generator, n: int, margin: float = 0.1) -> np.ndarray:
    q = rng.uniform(-math.pi, math.pi, (4 * n, 2))
    return q[np.abs(np.sin(q[:, 1])) > margin][:n]


# ------------------------------------------------------------------ regressor identity
@pytest.mark.parametrize("model_name", ["planar3", "planar5"])
def test_regressor_identity(model_name: str) -> None:
    """Y(q, q̇, q̇_r, q̈_r) Θ == D q̈_r + C q̇_r + g (eq. 3.3) to round-off."""
    rng = np.random.default_rng(11)
    for params in _param_sets(rng):
        if model_name == "planar3":
            gravity = np.zeros(2)  # planar3 has no gravity terms: horizontal plane
        else:
            angle = rng.uniform(-math.pi, math.pi)
            gravity = 9.81 * np.array([math.cos(angle), math.sin(angle)])  # any in-plane direction
        model = regressor_model(model_name, gravity)
        arm = PlanarArm(params, gravity)
        theta = model.theta(params)
        assert theta.shape == (model.n_params,)
        for row in _states(rng, 20):
            q, qd, vr, ar = row[0:2], row[2:4], row[4:6], row[6:8]
            Y = model.Y(q, qd, vr, ar)
            assert Y.shape == (2, model.n_params)
            D, C, g = arm.mass_matrix(q), arm.coriolis(q, qd), arm.gravity_torque(q)
            expected = D @ ar + C @ vr + g
            scale = np.abs(D) @ np.abs(ar) + np.abs(C) @ np.abs(vr) + np.abs(g) + np.abs(Y) @ np.abs(theta)
            np.testing.assert_array_less(np.abs(Y @ theta - expected), 1e-12 * scale)


def test_planar3_regressor_equals_planar5_without_gravity() -> None:
    """The first three columns of planar5 are planar3; with zero gravity the extra columns vanish."""
    rng = np.random.default_rng(12)
    m5 = PLANAR5((0.0, 0.0))
    for row in _states(rng):
        q, qd, vr, ar = row[0:2], row[2:4], row[4:6], row[6:8]
        Y3, Y5 = PLANAR3.Y(q, qd, vr, ar), m5.Y(q, qd, vr, ar)
        assert np.array_equal(Y5[:, :3], Y3)
        assert np.array_equal(Y5[:, 3:], np.zeros((2, 2)))


def test_regressor_model_rejects_unknown_name() -> None:
    with pytest.raises(ConfigError, match=r"unknown regressor model 'planar7'; valid: planar3, planar5"):
        regressor_model("planar7")


# ------------------------------------------------------------------ D, C, g
def test_mass_matrix_symmetric_positive_definite() -> None:
    rng = np.random.default_rng(13)
    for params in _param_sets(rng):
        arm = PlanarArm(params)
        for q in rng.uniform(-2 * math.pi, 2 * math.pi, (N_STATES, 2)):
            D = arm.mass_matrix(q)
            assert np.array_equal(D, D.T)
            assert np.linalg.eigvalsh(D).min() > 0.0


def test_mass_matrix_dot_and_skew_symmetry() -> None:
    """Ḋ − 2C is skew-symmetric (Remark 1), with Ḋ analytic and by a central difference along q̇."""
    rng = np.random.default_rng(14)
    h = 1e-5
    for params in _param_sets(rng):
        arm = PlanarArm(params)
        theta3 = params.m2 * params.l1 * params.lc2
        for row in _states(rng, 20):
            q, qd = row[0:2], row[2:4]
            D_dot = arm.mass_matrix_dot(q, qd)
            C = arm.coriolis(q, qd)
            N = D_dot - 2 * C
            scale = np.abs(D_dot).max() + 2 * np.abs(C).max()
            np.testing.assert_array_less(np.abs(N + N.T), 4 * EPS * scale + 1e-300)
            # D depends on q only through 2 Θ3 cos q2: |d³D/dσ³| <= 2 Θ3 |q̇2|³ along q + σ q̇.
            D_fd = (arm.mass_matrix(q + h * qd) - arm.mass_matrix(q - h * qd)) / (2 * h)
            tol = h**2 / 6 * 2 * theta3 * abs(qd[1]) ** 3 + 4 * EPS * np.abs(arm.mass_matrix(q)).max() / h
            np.testing.assert_array_less(np.abs(D_fd - D_dot), tol)
            N_fd = D_fd - 2 * C
            np.testing.assert_array_less(np.abs(N_fd + N_fd.T), 2 * tol + 4 * EPS * scale)


def test_coriolis_from_lagrangian() -> None:
    """C q̇ = Ḋ q̇ − ½ ∂(q̇ᵀ D q̇)/∂q (Euler–Lagrange), the gradient by central differences."""
    rng = np.random.default_rng(15)
    h = 1e-5
    for params in _param_sets(rng):
        arm = PlanarArm(params)
        theta3 = params.m2 * params.l1 * params.lc2
        for row in _states(rng, 20):
            q, qd = row[0:2], row[2:4]

            def kinetic2(qq: np.ndarray, qd: np.ndarray = qd, arm: PlanarArm = arm) -> float:
                return float(qd @ arm.mass_matrix(qq) @ qd)

            grad = np.array([(kinetic2(q + h * e) - kinetic2(q - h * e)) / (2 * h) for e in np.eye(2)])
            expected = arm.mass_matrix_dot(q, qd) @ qd - 0.5 * grad
            # |∂³(q̇ᵀDq̇)/∂q2³| <= 2 Θ3 |q̇|²·2 (the cos q2 terms of D); round-off of q̇ᵀDq̇ / h.
            big = np.abs(arm.mass_matrix(q)).sum() * (qd @ qd)
            tol = h**2 / 6 * 4 * theta3 * (qd @ qd) + 4 * EPS * big / h
            np.testing.assert_array_less(np.abs(arm.coriolis(q, qd) @ qd - expected), tol)


def test_gravity_torque_is_gradient_of_potential() -> None:
    """g(q) = ∂P/∂q with P = −m1 gᵀ p_c1 − m2 gᵀ p_c2 (centres of mass in the base frame)."""
    rng = np.random.default_rng(16)
    h = 1e-5
    for params in _param_sets(rng):
        angle = rng.uniform(-math.pi, math.pi)
        gvec = 9.81 * np.array([math.cos(angle), math.sin(angle)])
        arm = PlanarArm(params, gvec)
        p = params

        def potential(q: np.ndarray, p: ArmParams = p, gvec: np.ndarray = gvec) -> float:
            c1 = p.lc1 * np.array([math.cos(q[0]), math.sin(q[0])])
            c2 = p.l1 * np.array([math.cos(q[0]), math.sin(q[0])]) + p.lc2 * np.array(
                [math.cos(q[0] + q[1]), math.sin(q[0] + q[1])]
            )
            return float(-p.m1 * gvec @ c1 - p.m2 * gvec @ c2)

        bound = 9.81 * (p.m1 * p.lc1 + p.m2 * (p.l1 + p.lc2))  # |P| and all its derivatives
        for q in rng.uniform(-math.pi, math.pi, (N_STATES, 2)):
            grad = np.array([(potential(q + h * e) - potential(q - h * e)) / (2 * h) for e in np.eye(2)])
            tol = h**2 / 6 * bound + 4 * EPS * bound / h
            np.testing.assert_array_less(np.abs(arm.gravity_torque(q) - grad), tol)


# ------------------------------------------------------------------ kinematics
def test_jacobian_matches_finite_difference_of_fk() -> None:
    rng = np.random.default_rng(17)
    h = 1e-5
    for params in _param_sets(rng):
        kin = PlanarKinematics(params.l1, params.l2)
        reach = params.l1 + params.l2  # bounds |fk| and every derivative of it
        tol = h**2 / 6 * reach + 4 * EPS * reach / h
        for q in rng.uniform(-math.pi, math.pi, (N_STATES, 2)):
            J_fd = np.column_stack([(kin.fk(q + h * e) - kin.fk(q - h * e)) / (2 * h) for e in np.eye(2)])
            np.testing.assert_array_less(np.abs(kin.jacobian(q) - J_fd), tol)


def test_jacobian_finite_difference_error_is_second_order() -> None:
    """Halving h divides the central-difference error by 4 (truncation dominates at h = 1e-2)."""
    rng = np.random.default_rng(18)
    kin = PlanarKinematics(TABLE_3_1.l1, TABLE_3_1.l2)
    for q in rng.uniform(-math.pi, math.pi, (N_STATES, 2)):
        errs = []
        for h in (1e-2, 5e-3):
            J_fd = np.column_stack([(kin.fk(q + h * e) - kin.fk(q - h * e)) / (2 * h) for e in np.eye(2)])
            errs.append(np.abs(kin.jacobian(q) - J_fd).max())
        assert 3.9 < errs[0] / errs[1] < 4.1


def test_jacobian_dot_matches_finite_difference_of_jacobian() -> None:
    rng = np.random.default_rng(19)
    h = 1e-5
    for params in _param_sets(rng):
        kin = PlanarKinematics(params.l1, params.l2)
        reach = params.l1 + params.l2
        for row in _states(rng):
            q, qd = row[0:2], row[2:4]
            J_fd = (kin.jacobian(q + h * qd) - kin.jacobian(q - h * qd)) / (2 * h)
            w = np.abs(qd).sum()
            tol = h**2 / 6 * reach * w**3 + 4 * EPS * reach / h
            np.testing.assert_array_less(np.abs(kin.jacobian_dot(q, qd) - J_fd), tol)


def test_jacobian_inverse_and_determinant() -> None:
    """J⁻¹ J = I to eps · cond(J); det J = l1 l2 sin q2 (eq. 3.8 corrected: l2, not lc2)."""
    rng = np.random.default_rng(20)
    for params in _param_sets(rng):
        kin = PlanarKinematics(params.l1, params.l2)
        for q in _q_away_from_singularity(rng, N_STATES):
            J = kin.jacobian(q)
            cond = np.linalg.cond(J)
            np.testing.assert_allclose(kin.jacobian_inv(q, 0.05) @ J, np.eye(2), rtol=0, atol=16 * EPS * cond)
            det = kin.det_jacobian(q)
            assert det == pytest.approx(params.l1 * params.l2 * math.sin(q[1]), rel=1e-14)
            assert np.linalg.det(J) == pytest.approx(det, rel=1e-12 * cond, abs=1e-15)


@pytest.mark.parametrize("q2", [0.0, 1e-3, -1e-3, math.pi, math.pi - 1e-3, -math.pi + 1e-3, 2 * math.pi])
def test_jacobian_inverse_raises_near_every_k_pi(q2: float) -> None:
    """Singular at q2 = k π, not only 2 k π as the source's eq. (3.8) states."""
    kin = PlanarKinematics(TABLE_3_1.l1, TABLE_3_1.l2)
    q = np.array([0.3, q2])
    # J itself is singular there: |det J| <= l1 l2 |sin q2|.
    assert abs(np.linalg.det(kin.jacobian(q))) <= kin.l1 * kin.l2 * 1.0001e-3 + 1e-15
    with pytest.raises(SingularityError, match=r"Jacobian is singular: \|sin q2\|"):
        kin.jacobian_inv(q, min_abs_sin_q2=0.05)
    if q2 == 0.0:
        with pytest.raises(SingularityError):
            kin.jacobian_inv(q)  # exactly singular: raises even without a margin


def test_jacobian_inverse_accepts_configuration_just_outside_margin() -> None:
    kin = PlanarKinematics(TABLE_3_1.l1, TABLE_3_1.l2)
    for q2 in (math.asin(0.051), math.pi - math.asin(0.051), -math.asin(0.051)):
        A = kin.jacobian_inv([0.3, q2], min_abs_sin_q2=0.05)
        assert np.all(np.isfinite(A))


def test_inverse_kinematics_round_trip_on_both_branches() -> None:
    rng = np.random.default_rng(21)
    for params in _param_sets(rng):
        kin = PlanarKinematics(params.l1, params.l2)
        reach = params.l1 + params.l2
        for q_true in _q_away_from_singularity(rng, N_STATES, margin=0.05):
            x = kin.fk(q_true)
            for sign in (1.0, -1.0):
                q = kin.ik(x, sign)
                assert math.copysign(1.0, q[1]) == sign
                # Round-off of c2 = cos q2 moves q2 by eps / |sin q2| <= eps / margin, so x by
                # reach · eps / margin; budget 8x that.
                np.testing.assert_allclose(kin.fk(q), x, rtol=0, atol=8 * EPS * reach / 0.05)
            q_same = kin.ik(x, math.copysign(1.0, q_true[1]))
            dq = (q_same - q_true + math.pi) % (2 * math.pi) - math.pi  # equal modulo 2π
            np.testing.assert_allclose(dq, 0.0, atol=1e-9)


def test_inverse_kinematics_out_of_reach() -> None:
    kin = PlanarKinematics(TABLE_3_1.l1, TABLE_3_1.l2)
    with pytest.raises(TrajectoryError, match=r"out of reach .*reach 0\.2000\.\.2\.2000 m"):
        kin.ik([2.3, 0.0], 1.0)
    with pytest.raises(TrajectoryError, match="out of reach"):
        kin.ik([0.1, 0.05], 1.0)  # inside the inner radius |l1 - l2| = 0.2 m


@pytest.mark.parametrize("params", list(TABLES.values()), ids=list(TABLES))
def test_elbow_sign_up_puts_elbow_above_base_to_ee_line(params: ArmParams) -> None:
    """'up' puts the elbow on the larger-y side of the line from the base to the end effector."""
    rng = np.random.default_rng(22)
    kin = PlanarKinematics(params.l1, params.l2)
    checked = 0
    for q in _q_away_from_singularity(rng, 4 * N_STATES, margin=0.1):
        x = kin.fk(q)
        if abs(x[0]) < 0.05 * (params.l1 + params.l2):
            continue  # the line is near vertical: "above" is not defined there
        for elbow, above in (("up", True), ("down", False)):
            qe = kin.ik(x, kin.elbow_sign(x, elbow))
            e = kin.elbow(qe)
            line_y = x[1] / x[0] * e[0]  # the base-to-EE line at the elbow's x
            assert (e[1] > line_y) == above, (elbow, x, qe)
        checked += 1
    assert checked >= 50
    with pytest.raises(ConfigError, match=r"elbow must be 'up' or 'down', got 'left'"):
        kin.elbow_sign([1.0, 0.5], "left")  # type: ignore[arg-type]


# ------------------------------------------------------------------ parameters
@pytest.mark.parametrize("field", [f.name for f in dataclasses.fields(ArmParams)])
@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, "1.0"])
def test_arm_params_reject_non_positive(field: str, bad: object) -> None:
    with pytest.raises(ConfigError, match=rf"arm parameter {field} must be a positive number"):
        dataclasses.replace(TABLE_3_1, **{field: bad})


def test_theta_of_table_3_1() -> None:
    """Θ(Table 3.1) = [3.34, 0.97, 1.2] by eq. (3.10).

    The source states Θ1 = 4.98, which does not follow from Table 3.1: I1 + m1 lc1² + I2 +
    m2 lc2² + m2 l1² = 0.12 + 0.25 + 0.25 + 0.72 + 2.0 = 3.34.
    """
    np.testing.assert_allclose(PLANAR3.theta(TABLE_3_1), [3.34, 0.97, 1.2], rtol=1e-14)
    assert PLANAR3.theta(TABLE_3_1)[0] != pytest.approx(4.98, abs=0.5)


def test_theta_of_table_4_1_arm2() -> None:
    """Θ2 = [6.31, 1.94, 2.4], the source's stated value, fixes m2 = 4 kg (Table 4.1 says 2 kg).

    Θ3 = m2 l1 lc2 = 2.4 with l1 = 1, lc2 = 0.6 needs m2 = 4 kg; the table's m2 = 2 kg gives 1.2.
    """
    np.testing.assert_allclose(PLANAR3.theta(TABLE_4_1_ARM2), [6.31, 1.94, 2.4], rtol=1e-14)
    assert TABLE_4_1_ARM2.m2 == 4.0
    as_printed = dataclasses.replace(TABLE_4_1_ARM2, m2=2.0)
    assert PLANAR3.theta(as_printed)[2] == pytest.approx(1.2)


def test_theta_planar5_first_moments() -> None:
    p = TABLE_5_2
    theta = PLANAR5().theta(p)
    np.testing.assert_allclose(theta[:3], PLANAR3.theta(p), rtol=0)
    np.testing.assert_allclose(theta[3:], [p.m1 * p.lc1 + p.m2 * p.l1, p.m2 * p.lc2], rtol=1e-15)


# ------------------------------------------------------------------ one kinematics
def test_the_kernels_give_floats_and_arrays_the_same_bits() -> None:
    """fk, J, J̇, J⁻¹ and the elbow are one formula each: on NumPy arrays (a recorded run) they
    give what they give on floats (the hot path), wherever the sines agree; the NumPy API agrees."""
    from visionsync.dynamics.arm import (
        ee_velocity_from_trig,
        elbow_from_trig,
        fk_from_trig,
        jacobian_dot_from_trig,
        jacobian_from_trig,
        jacobian_inverse_from_trig,
        trig,
    )

    rng = np.random.default_rng(4)
    q, w = rng.uniform(-3.0, 3.0, (200, 2)), rng.normal(0.0, 2.0, (200, 2))
    l1, l2 = 0.316, 0.384
    sines = [trig(float(a), float(b)) for a, b in q]
    arr = tuple(np.array(c) for c in zip(*sines))  # the same sines, as arrays
    kin = PlanarKinematics(l1, l2)
    rates = (w[:, 0], w[:, 1])
    for kernel, extra in ((fk_from_trig, ()), (jacobian_from_trig, ()), (ee_velocity_from_trig, rates),
                          (jacobian_dot_from_trig, rates), (jacobian_inverse_from_trig, (np.sin(q[:, 1]),))):
        vec = np.stack(kernel(l1, l2, *arr, *extra), axis=-1)
        for k, s in enumerate(sines):
            scalar = kernel(l1, l2, *s, *(float(e[k]) for e in extra))
            assert tuple(vec[k].tolist()) == scalar, kernel.__name__
    for k in range(len(q)):
        assert kin.fk(q[k]).tolist() == list(fk_from_trig(l1, l2, *sines[k]))
        assert kin.elbow(q[k]).tolist() == list(elbow_from_trig(l1, sines[k][0], sines[k][1]))
        assert kin.jacobian(q[k]).ravel().tolist() == list(jacobian_from_trig(l1, l2, *sines[k]))
    assert np.allclose(kin.ee_velocity_array(q, w), np.einsum("nij,nj->ni", [kin.jacobian(x) for x in q], w),
                       rtol=0, atol=1e-12)


def test_the_task_surface_unrolls_the_kernels_bit_for_bit() -> None:
    """The controller's hot path writes fk, J q̇, J⁻¹, J̇ and Jᵀ out on its cached sines (a call per
    kernel would cost the 1 kHz loop ~5 %): it gives exactly what the kernels give."""
    from visionsync.control.surface import TaskSurface
    from visionsync.dynamics.arm import (
        ee_velocity_from_trig,
        fk_from_trig,
        jacobian_dot_from_trig,
        jacobian_from_trig,
        jacobian_inverse_from_trig,
        trig,
    )
    from visionsync.measurements import ArmState
    from visionsync.trajectories import Sinusoid

    rng = np.random.default_rng(11)
    l1, l2 = 1.0, 1.2
    path = Sinusoid((0.1, 0.2), 1.5, 0.3, (0.6, 0.8))
    surface = TaskSurface(path, l1, l2, 0.0)
    for _ in range(300):
        q1, q2 = rng.uniform(-3.0, 3.0, 2)
        w1, w2, vr1, vr2, ar1, ar2, f1, f2 = rng.normal(0.0, 2.0, 8)
        now = float(rng.uniform(0.0, 5.0))
        st = ArmState(0.0, (float(q1), float(q2)), (float(w1), float(w2)))
        s = trig(st.q[0], st.q[1])
        p1, p2, v1, v2, _, _ = path.evaluate(now)
        x, xd = fk_from_trig(l1, l2, *s), ee_velocity_from_trig(l1, l2, *s, st.q_dot[0], st.q_dot[1])
        assert surface.error(st, now)[:4] == (x[0] - p1, x[1] - p2, xd[0] - v1, xd[1] - v2)
        A0, A1, A2, A3 = jacobian_inverse_from_trig(l1, l2, *s, math.sin(st.q[1]))
        D0, D1, D2, D3 = jacobian_dot_from_trig(l1, l2, *s, st.q_dot[0], st.q_dot[1])
        qr1, qr2 = A0 * vr1 + A1 * vr2, A2 * vr1 + A3 * vr2
        b1, b2 = ar1 - (D0 * qr1 + D1 * qr2), ar2 - (D2 * qr1 + D3 * qr2)
        assert surface.reference(st, vr1, vr2, ar1, ar2) == (qr1, qr2, A0 * b1 + A1 * b2, A2 * b1 + A3 * b2)
        J11, J12, J21, J22 = jacobian_from_trig(l1, l2, *s)
        assert surface.to_torque(st, f1, f2) == (J11 * f1 + J21 * f2, J12 * f1 + J22 * f2)
