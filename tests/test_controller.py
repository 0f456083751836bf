"""The composed adaptive (synchronous) controller in closed loop.

Sign conventions (ch. 3, corrected ch. 4): x̃ = x − x_d, s = q̇ − q̇_r, Θ̃ = Θ̂ − Θ,
Θ̂̇ = −Γ Yᵀ s, τ = YΘ̂ − K_d s + robust(s) − Jᵀ K_ε ε, ε₁₂ = x̃₁ − x̃₂ (arm 2 uses −ε₁₂).

Runs are short (0.2–1.5 s of simulated time): the thesis gains (Λ = 200, K_d = 800) make every
transient settle within ~0.1 s, so 1.5 s shows convergence and keeps this file to a few seconds.
"""

from __future__ import annotations

import dataclasses as dc
import math
import re
from pathlib import Path

import numpy as np
import pytest

import visionsync
from visionsync.config import ExperimentConfig, load_config
from visionsync.control.adaptation import GradientAdaptation
from visionsync.control.controller import ArmController
from visionsync.control.coupling import CrossCoupling, NoCoupling
from visionsync.control.robust import NoRobust
from visionsync.control.surface import TaskSurface
from visionsync.dynamics import PLANAR3, TABLE_3_1, ArmParams, PlanarArm, PlanarKinematics
from visionsync.experiment.runner import RunResult, run_experiment, simulate
from visionsync.experiment.setup import build_experiment
from visionsync.gains import mat2
from visionsync.measurements import ArmState
from visionsync.messages import SyncMessage
from visionsync.trajectories import Cubic

PRESETS = Path(visionsync.__file__).parent / "presets"


def preset(name: str) -> ExperimentConfig:
    """A preset in the horizontal plane, where the regressor models the plant exactly.

    The theory below (convergence, Lyapunov decrease) holds for an exact parameterisation; the
    presets' vertical-plane scenes add gravity, which the three-parameter model leaves out.
    """
    cfg = load_config(PRESETS / f"{name}.toml")
    return dc.replace(cfg, scene=cfg.scene.removesuffix("_vertical"))


def with_offsets(cfg: ExperimentConfig, *offsets: tuple[float, float], **kw: object) -> ExperimentConfig:
    arms = tuple(dc.replace(a, q0_offset_deg=o) for a, o in zip(cfg.arms, offsets, strict=True))
    return dc.replace(cfg, arms=arms, **kw)  # type: ignore[arg-type]


def with_controller(cfg: ExperimentConfig, **kw: object) -> ExperimentConfig:
    return dc.replace(cfg, controller=dc.replace(cfg.controller, **kw))  # type: ignore[arg-type]


def with_adaptation(cfg: ExperimentConfig, **kw: object) -> ExperimentConfig:
    return with_controller(cfg, adaptation=dc.replace(cfg.controller.adaptation, **kw))


def with_robust(cfg: ExperimentConfig, **kw: object) -> ExperimentConfig:
    return with_controller(cfg, robust=dc.replace(cfg.controller.robust, **kw))


def with_timing(cfg: ExperimentConfig, **kw: float) -> ExperimentConfig:
    return dc.replace(cfg, timing=dc.replace(cfg.timing, **kw))


# ------------------------------------------------------------------ (a) K_ε = β = 0 is ch. 3
def _hand_made_controller(coupling: NoCoupling | CrossCoupling) -> ArmController:
    traj = Cubic((0.594, 0.078), (0.246, 0.472), 10.0)
    surface = TaskSurface(traj, TABLE_3_1.l1, TABLE_3_1.l2, 0.05)
    return ArmController(
        "arm", surface, mat2((200.0, 200.0), "lambda"), mat2((800.0, 800.0), "k_d"), PLANAR3,
        GradientAdaptation((0.03, 0.05, 0.1), (0.0, 0.0, 0.0)), NoRobust(), coupling,
    )


def test_zero_coupling_gains_reproduce_task_space_controller_bit_for_bit() -> None:
    """CrossCoupling(K_ε = 0, β = 0) gives the same torques (==) as NoCoupling over a run."""
    rng = np.random.default_rng(41)
    plain = _hand_made_controller(NoCoupling())
    zero = _hand_made_controller(CrossCoupling((0.0, 0.0), (0.0, 0.0)))
    arm = PlanarArm(TABLE_3_1)
    kin = PlanarKinematics(TABLE_3_1.l1, TABLE_3_1.l2)
    q = kin.ik([0.594, 0.078], -1.0) + np.radians([3.0, -2.0])
    qd = np.zeros(2)
    dt = 1e-4  # 0.2 s at the thesis control rate: covers the whole start transient
    for k in range(2000):
        t = k * dt
        obs = ArmState(t, (float(q[0]), float(q[1])), (float(qd[0]), float(qd[1])))
        m1, m2 = plain.measure(obs, t), zero.measure(obs, t)
        assert m1 == m2
        # A peer whose errors are random: ε ≠ 0 reaches the zero-gain coupling every tick.
        e = rng.normal(0.0, 0.01, 4)
        peer = SyncMessage("peer", t, *(float(v) for v in e))
        tau_plain = plain.torque(peer, dt)
        tau_zero = zero.torque(peer, dt)
        assert tau_plain == tau_zero, k
        assert plain.adaptation.theta_hat == zero.adaptation.theta_hat
        assert zero.state is not None and zero.state.eps != (0.0, 0.0)
        # Plant: the rigid-body model, semi-implicit Euler.
        qdd = arm.forward_dynamics(q, qd, tau_plain)
        qd = qd + dt * qdd
        q = q + dt * qd
    x_err = kin.fk(q) - np.array(plain.surface.trajectory.evaluate(0.2)[:2])  # type: ignore[attr-defined]
    assert np.linalg.norm(x_err) < 1e-4  # and it tracked (3 deg ≈ 5 cm at the start)


def test_zero_coupling_gains_in_the_runner_bit_for_bit() -> None:
    """Same through run_experiment: 'cross' with zero gains vs 'none' on the dual-arm scene."""
    base = with_offsets(preset("dual_arm"), (3.0, 0.0), (0.0, -2.0), duration=0.2)
    none = with_controller(base, coupling=dc.replace(base.controller.coupling, kind="none"))
    zero = with_controller(
        base, coupling=dc.replace(base.controller.coupling, k_eps=(0.0, 0.0), beta=(0.0, 0.0))
    )
    a, b = run_experiment(none), run_experiment(zero)
    assert a.status == b.status == "ok"
    for key in a.arrays:
        if key.endswith(("/eps", "/eps_int", "/peer_age")):
            continue  # NoCoupling does not compute ε (nor use the peer's message)
        assert np.array_equal(a.arrays[key], b.arrays[key], equal_nan=True), key
    assert np.abs(b.arrays["left/eps"]).max() > 1e-3


# ------------------------------------------------------------------ (b) convergence
CASES = {
    "joint_space": lambda: preset("joint_space"),
    "task_space": lambda: preset("task_space"),
    "synchronous": lambda: preset("dual_arm"),
    "sign_robust": lambda: with_robust(preset("task_space"), kind="sign", k=(5.0, 5.0)),
    "saturation_robust": lambda: with_robust(
        preset("task_space"), kind="saturation", k=(20.0, 20.0), phi=(0.05, 0.05)
    ),
    "dead_zone": lambda: with_adaptation(preset("task_space"), dead_zone=0.2),
    "projection": lambda: with_adaptation(
        preset("task_space"), theta_min=(0.0, 0.0, 0.0), theta_max=(4.0, 0.2, 1.5)
    ),
}

#: RMSE after 1 s in the thesis (Tables 3.2, 3.3, 4.2), per error component; the thesis starts
#: on the trajectory, these runs start 2–3 deg off it and must still do at least as well.
THESIS_RMSE_AFTER_1S = {
    "joint": (math.radians(0.0357), math.radians(0.0185)),
    "task": (7.572e-5, 8.994e-5),
    "synchronous": (7.022e-4, 1.149e-4, 1e-3, 1e-3),
}


@pytest.mark.parametrize("case", list(CASES))
def test_convergence_from_offset_start(case: str) -> None:
    cfg = CASES[case]()
    # 2 deg in joint space: at 3 deg the thesis gains command K_d |s(0)| ≈ 1.04e4 N m at t = 0,
    # above the default torque guard (|s(0)| = |q̇_d(0) − Λ q̃(0)| ≈ 2.5 + 200 · 0.052 rad/s).
    off = (2.0, -2.0) if case == "joint_space" else (3.0, -3.0)
    cfg = with_offsets(cfg, *[off] * len(cfg.arms), duration=1.5)
    r = run_experiment(cfg)
    assert r.status == "ok", r.message
    t = r.arrays["t"]
    assert t[-1] == pytest.approx(1.5)
    late = t >= 1.0
    for a in cfg.arms:
        err = r.arrays[f"{a.name}/error"]
        e0 = float(np.linalg.norm(err[0]))
        assert e0 > 0.03  # the offset really is an offset (~5 cm or ~0.05 rad)
        norm = np.linalg.norm(err, axis=1)
        # Budget: after 1 s, at most 1 % of the initial error; at the end, at most 0.5 %.
        assert norm[late].max() <= 0.01 * e0
        assert norm[-1] <= 0.005 * e0
    if case == "joint_space":
        budget = THESIS_RMSE_AFTER_1S["joint"]
        rmse = np.sqrt(np.mean(r.arrays["arm/error"][late] ** 2, axis=0))
    elif case == "synchronous":
        budget = THESIS_RMSE_AFTER_1S["synchronous"]
        rmse = np.concatenate(
            [np.sqrt(np.mean(r.arrays[f"{P}/error"][late] ** 2, axis=0)) for P in ("left", "right")]
        )
        sync = np.linalg.norm(r.arrays["sync_error"], axis=1)
        assert sync[0] > 0.01
        assert sync[late].max() <= 0.01 * sync[0]
    else:
        budget = THESIS_RMSE_AFTER_1S["task"]
        rmse = np.sqrt(np.mean(r.arrays["arm/error"][late] ** 2, axis=0))
    np.testing.assert_array_less(rmse, budget)


def test_dead_zone_freezes_adaptation_exactly_inside_it() -> None:
    """Θ̂ changes from one tick to the next only where ‖s‖ > dead zone; the error stays bounded.

    Inside the dead zone ‖s‖ <= δ, and x̃̇ = −Λ x̃ + J s gives |x̃| <= ‖J‖ δ / λ_min(Λ) ultimately.
    """
    dz = 0.2
    cfg = with_offsets(with_adaptation(preset("task_space"), dead_zone=dz), (3.0, -3.0), duration=0.5)
    cfg = with_timing(cfg, record_dt=cfg.timing.control_dt)  # every tick: the law is checkable
    r = run_experiment(cfg)
    assert r.status == "ok"
    s = np.linalg.norm(r.arrays["arm/s"], axis=1)
    th = r.arrays["arm/theta_hat"]
    frozen = s[:-1] <= dz
    assert frozen.any() and (~frozen).any()
    np.testing.assert_array_equal(th[1:][frozen], th[:-1][frozen])
    moved = np.any(th[1:] != th[:-1], axis=1)
    assert np.all(moved[~frozen])  # and outside it the gradient law moves Θ̂
    bound = (TABLE_3_1.l1 + TABLE_3_1.l2) * dz / 200.0
    assert np.linalg.norm(r.arrays["arm/error"][-1]) <= bound


def test_projection_keeps_estimate_in_box() -> None:
    lo, hi = (0.0, 0.0, 0.0), (4.0, 0.2, 1.5)
    cfg = with_offsets(
        with_adaptation(preset("task_space"), theta_min=lo, theta_max=hi), (3.0, -3.0), duration=0.5
    )
    r = run_experiment(cfg)
    assert r.status == "ok"
    th = r.arrays["arm/theta_hat"]
    assert np.all(th >= np.array(lo)) and np.all(th <= np.array(hi))
    # The box is active: some entries sit on a bound (Θ̂ would leave it otherwise).
    assert np.any(th == np.array(lo)) and np.any(th == np.array(hi))


# ------------------------------------------------------------------ (c) Lyapunov
def _lyapunov(r: RunResult, cfg: ExperimentConfig) -> tuple[np.ndarray, np.ndarray]:
    """V(t) of the corrected (4.10) and its predicted derivative −W(t) from the recorded arrays.

    V = Σ_i [½ s_iᵀ D_i s_i + ½ Θ̃_iᵀ Γ⁻¹ Θ̃_i] + ½ ε₁₂ᵀ K_ε ε₁₂ + (∫ε₁₂)ᵀ K_ε Λ β (∫ε₁₂),
    W = Σ_i s_iᵀ K_d s_i + ε₁₂ᵀ K_ε (2β + Λ) ε₁₂.
    """
    A, c = r.arrays, cfg.controller
    Gi = np.linalg.inv(np.diag(c.adaptation.gamma))
    Kd, Ke = np.diag(c.k_d), np.diag(c.coupling.k_eps)
    L, B = np.diag(c.lam), np.diag(c.coupling.beta)
    V = np.zeros(len(A["t"]))
    W = np.zeros(len(A["t"]))
    for P, info in r.info["arms"].items():
        arm = PlanarArm(ArmParams(**info["params"]))
        s, q = A[f"{P}/s"], A[f"{P}/q"]
        th = A[f"{P}/theta_hat"] - np.array(info["theta_true"])
        Ds = np.einsum("nij,nj->ni", np.array([arm.mass_matrix(qi) for qi in q]), s)
        V += 0.5 * np.einsum("ni,ni->n", s, Ds) + 0.5 * np.einsum("ni,ij,nj->n", th, Gi, th)
        W += np.einsum("ni,ij,nj->n", s, Kd, s)
    eps, eps_int = A["left/eps"], A["left/eps_int"]
    V += 0.5 * np.einsum("ni,ij,nj->n", eps, Ke, eps) + np.einsum("ni,ij,nj->n", eps_int, Ke @ L @ B, eps_int)
    W += np.einsum("ni,ij,nj->n", eps, Ke @ (2 * B + L), eps)
    return V, W


def _lyapunov_run(dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, RunResult]:
    # 0.3 s covers the start transient (s, ε decay in ~0.1 s); recorded at 1e-4 s for V̇.
    cfg = with_offsets(preset("dual_arm"), (3.0, 0.0), (0.0, 0.0), duration=0.3)
    cfg = with_timing(cfg, physics_dt=dt, control_dt=dt, record_dt=1e-4)
    r = run_experiment(cfg)
    assert r.status == "ok"
    V, W = _lyapunov(r, cfg)
    return r.arrays["t"], V, W, r


def _identity_residual(t: np.ndarray, V: np.ndarray, W: np.ndarray) -> np.ndarray:
    """V(t) − V(0) + ∫₀ᵗ W (trapezoid): zero in continuous time."""
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (W[1:] + W[:-1]) * np.diff(t))])
    return V - V[0] + integral


def _local_derivative_error(t: np.ndarray, V: np.ndarray, W: np.ndarray) -> float:
    """max |V̇ + W| relative to the largest W within ±1 ms (V̇ by central differences)."""
    Vd = np.gradient(V, t)
    Wpad = np.pad(W, 10, mode="edge")
    Wloc = np.lib.stride_tricks.sliding_window_view(Wpad, 21).max(axis=1)
    return float((np.abs(Vd + W) / Wloc)[1:-1].max())


def test_lyapunov_function_never_increases() -> None:
    t, V, W, r = _lyapunov_run(1e-4)
    A = r.arrays
    # Each controller integrates its own ε; arm 2's is −ε₁₂, and ε₁₂ is the true x̃₁ − x̃₂.
    np.testing.assert_array_equal(A["right/eps"], -A["left/eps"])
    np.testing.assert_array_equal(A["right/eps_int"], -A["left/eps_int"])
    np.testing.assert_allclose(A["left/eps"], A["sync_error"], rtol=0, atol=1e-15)
    assert np.abs(A["left/eps"][0]).max() > 0.01  # the offset arm starts ~5 cm off
    dV = np.diff(V)
    # V̇ = −W <= 0 in continuous time. A sample is one control period; the zero-order hold and
    # Euler steps perturb V by O(dt²) per step, far below the O(dt) dissipation W·dt of the run,
    # and round-off of V (~1e3 · eps · terms) is far below the allowance of 1e-6 · V(0).
    assert dV.max() <= 1e-6 * V[0]
    # Overall decrease: by at least the integrated dissipation, to the O(dt) residual below.
    assert V[-1] < 0.95 * V[0]
    res = _identity_residual(t, V, W)
    assert np.abs(res).max() <= 0.05 * (V[0] - V[-1])


def test_lyapunov_derivative_matches_dissipation_to_first_order_in_dt() -> None:
    """V̇ ≈ −Σ sᵀK_d s − εᵀK_ε(2β + Λ)ε; the mismatch is the O(dt) error of the digital loop.

    Halving the control period (and physics step) halves both the pointwise mismatch of V̇ and
    the residual of the integrated identity V(t) − V(0) = −∫W.
    """
    t1, V1, W1, _ = _lyapunov_run(1e-4)
    t2, V2, W2, _ = _lyapunov_run(5e-5)
    d1, d2 = _local_derivative_error(t1, V1, W1), _local_derivative_error(t2, V2, W2)
    assert d1 < 0.3
    assert 0.4 < d2 / d1 < 0.6
    r1 = np.abs(_identity_residual(t1, V1, W1)).max()
    r2 = np.abs(_identity_residual(t2, V2, W2)).max()
    assert 0.4 < r2 / r1 < 0.6
    # Away from the fast start transient (t > 20 ms) V̇ agrees with −W within 2 %.
    late = (t1 > 0.02)[1:-1]
    Vd = np.gradient(V1, t1)[1:-1]
    np.testing.assert_array_less(np.abs(Vd + W1[1:-1])[late], 0.02 * W1[1:-1][late])


# ------------------------------------------------------------------ (d) determinism
@pytest.mark.parametrize("name", ["pot_carry_encoder", "dual_arm"])
def test_same_seed_same_arrays(name: str) -> None:
    cfg = preset(name)
    cfg = with_offsets(cfg, (2.0, 0.0), (0.0, -1.0), duration=0.2, seed=7)
    a, b = run_experiment(cfg), run_experiment(cfg)
    assert a.status == b.status == "ok"
    assert a.arrays.keys() == b.arrays.keys()
    for key in a.arrays:
        assert np.array_equal(a.arrays[key], b.arrays[key], equal_nan=True), key
    assert a.info == b.info


# ------------------------------------------------------------------ (e) link with delay
def test_link_delay_in_closed_loop() -> None:
    """ε_left(t) = x̃_left(t) − x̃_right(t − delay), zero before the first message arrives."""
    delay = 2e-3
    cfg = with_offsets(preset("dual_arm"), (3.0, 0.0), (0.0, 0.0), duration=0.1)
    cfg = dc.replace(cfg, link=dc.replace(cfg.link, delay=delay))
    exp = build_experiment(cfg)
    r = simulate(exp)
    assert r.status == "ok"
    A = r.arrays
    lag = round(delay / cfg.timing.record_dt)
    np.testing.assert_array_equal(A["left/eps"][:lag], 0.0)
    expected = A["left/error"][lag:] - A["right/error"][:-lag]
    np.testing.assert_allclose(A["left/eps"][lag:], expected, rtol=0, atol=1e-15)
    for a in exp.arms:
        assert a.controller.state is not None
        assert a.controller.state.peer_age == pytest.approx(delay, abs=1e-9)


# ------------------------------------------------------------------ (g) divergence
_STOP = re.compile(r"stopped at t = ([0-9.]+) s: ")


def test_coarse_control_period_diverges_and_reports_it() -> None:
    """Λ = 200, K_d = 800 on the Table 3.1 arm at a 5 ms control period is unstable.

    The fast mode of the loop has a rate of roughly K_d / λ_min(D) ~ 10³ 1/s, far above the
    ~1/(5 ms) a zero-order-hold loop can follow: the torque runs away within tens of ticks.
    """
    cfg = with_timing(preset("task_space"), control_dt=5e-3, record_dt=5e-3)
    cfg = dc.replace(cfg, duration=2.0)
    r = run_experiment(cfg)
    assert r.status == "diverged"
    m = _STOP.match(r.message)
    assert m is not None, r.message
    t_stop = float(m.group(1))
    assert "runaway torque on arm 'arm'" in r.message
    t = r.arrays["t"]
    n_full = round(cfg.duration / cfg.timing.record_dt) + 1
    assert 0 < len(t) < n_full
    assert {len(v) for v in r.arrays.values()} == {len(t)}
    # The tick that stopped the run is the last sample, with the torque that stopped it.
    assert t[-1] == pytest.approx(t_stop, abs=5e-5)
    assert t[-2] < t[-1]
    assert np.abs(r.arrays["arm/tau"][-1]).max() > cfg.controller.torque_limit
    assert np.abs(r.arrays["arm/tau"][:-1]).max() <= cfg.controller.torque_limit
    assert np.all(np.isfinite(r.arrays["arm/q"]))


def test_huge_gains_diverge() -> None:
    cfg = dc.replace(with_controller(preset("task_space"), k_d=(1e5, 1e5)), duration=1.0)
    r = run_experiment(cfg)
    assert r.status == "diverged"
    assert _STOP.match(r.message) is not None
    assert 0 < len(r.arrays["t"]) < 1001


def test_unstable_physics_is_reported_as_divergence_not_reset() -> None:
    """With the torque guard lifted, an unstable loop drives |q̈| past MuJoCo's 1e10 limit.

    MuJoCo then resets mjData by default (time back to 0, q = qpos0) and the run would carry on
    as "ok" with a recorded time that jumps back. The plant disables that auto-reset, so the
    blow-up surfaces as a non-finite state and the run stops as diverged, its time monotone.
    """
    cfg = with_timing(preset("joint_space"), control_dt=5e-3, record_dt=5e-3)
    cfg = with_controller(dc.replace(cfg, duration=1.0), torque_limit=1e300)
    r = run_experiment(cfg)
    assert r.status == "diverged"
    assert "non-finite state of arm 'arm'" in r.message
    t = r.arrays["t"]
    assert 0 < len(t) < 201
    assert np.all(np.diff(t) > 0)
    m = _STOP.match(r.message)
    assert m is not None and t[-1] < float(m.group(1))


# ------------------------------------------------------------------ anti-wind-up of ∫ε (eq. 4.2)
def test_antiwindup_off_is_the_plain_integral_bit_for_bit() -> None:
    plain, off = CrossCoupling((10.0, 10.0), (75.0, 75.0)), CrossCoupling((10.0, 10.0), (75.0, 75.0), "none")
    by_hand = [0.0, 0.0]
    for e1, e2 in np.random.default_rng(3).normal(0.0, 1e-3, (500, 2)).tolist():
        plain.integrate(e1, e2, 1e-3)
        off.integrate(e1, e2, 1e-3)
        by_hand[0] += e1 * 1e-3
        by_hand[1] += e2 * 1e-3
    assert plain.eps_int == off.eps_int == by_hand  # ∫ε += ε dt, the same floats


def test_a_leak_bounds_the_integral_of_a_constant_offset_at_offset_over_sigma() -> None:
    """d/dt I = ε0 − σ I from 0: I(t) = ε0 (1 − e^(−σ t)) / σ; forward Euler at dt within O(σ dt)."""
    sigma, eps0, dt = 4.0, 2e-5, 1e-3
    c = CrossCoupling((10.0, 10.0), (75.0, 75.0), "leak", leak=sigma)
    for _ in range(5000):  # 5 s: twenty time constants
        c.integrate(eps0, -eps0, dt)
    assert c.eps_int[0] == pytest.approx(eps0 / sigma, rel=1e-6)  # the bound, reached
    assert c.eps_int[1] == pytest.approx(-eps0 / sigma, rel=1e-6)
    plain = CrossCoupling((10.0, 10.0), (75.0, 75.0))
    for _ in range(5000):
        plain.integrate(eps0, -eps0, dt)
    assert plain.eps_int[0] == pytest.approx(eps0 * 5.0, rel=1e-9)  # without it: ε0 t, 20× more


def test_a_clamp_holds_each_axis_of_the_integral_within_its_bound() -> None:
    lim = 3e-6
    c = CrossCoupling((10.0, 10.0), (75.0, 75.0), "clamp", eps_int_max=lim)
    for _ in range(1000):
        c.integrate(2e-5, -1e-5, 1e-3)
    assert c.eps_int == [lim, -lim]
    c.integrate(-1e-3, 1e-3, 1e-3)  # back inside at once: (4.2) unchanged there
    assert c.eps_int == pytest.approx([lim - 1e-6, -lim + 1e-6], abs=1e-18)


@pytest.mark.parametrize(("option", "kw", "error"), [
    ("leak", {}, r"coupling\.leak must be > 0 with antiwindup 'leak', got 0"),
    ("clamp", {"eps_int_max": -1.0}, r"coupling\.eps_int_max must be > 0 with antiwindup 'clamp', got -1"),
    ("freeze", {}, r"coupling\.antiwindup 'freeze'; valid: none, leak, clamp"),
])
def test_antiwindup_options_are_checked(option: str, kw: dict[str, float], error: str) -> None:
    from visionsync.errors import ConfigError

    with pytest.raises(ConfigError, match=error):
        CrossCoupling((10.0, 10.0), (75.0, 75.0), option, **kw)
