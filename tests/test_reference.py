"""An independent reference: the continuous-time closed loop of the thesis, integrated by SciPy.

The reference is written here from the equations (3.27)–(3.29), (3.22), (3.24) and, for two arms,
(4.1)–(4.5) with the sign conventions of docs/reproduction.md — it shares no code with
visionsync.control. The plant is the analytic model (itself checked against MuJoCo to 1e-9 in
test_scenes.py), integrated by an implicit stiff solver at tight tolerance. The MuJoCo runs
(semi-implicit Euler, digital controller with zero-order hold) must agree with it up to their
first-order discretization error, which the tests measure by halving the step.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from visionsync.config import ExperimentConfig
from visionsync.dynamics import PLANAR3, PlanarArm
from visionsync.experiment.runner import run_experiment
from visionsync.experiment.setup import build_experiment
from visionsync.presets import load_preset

DURATION = 0.5  # [s]: covers the transient from an offset start; the loop is stiff (~6000 rad/s)


def _kin(arm: PlanarArm, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, ...]:
    k = arm.kinematics
    return k.fk(q), k.jacobian(q), k.jacobian_dot(q, qd)


def _reference(cfg: ExperimentConfig, duration: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Continuous-time closed loop of ``cfg`` (task space, 1 or 2 arms); returns t and x̃ per arm."""
    exp = build_experiment(cfg)  # only for the initial state, trajectories and true parameters
    arms = exp.arms
    c = cfg.controller
    lam, kd = np.diag(c.lam), np.diag(c.k_d)
    gamma = np.diag(c.adaptation.gamma)
    coupled = c.coupling.kind == "cross"
    k_eps = np.diag(c.coupling.k_eps) if coupled else np.zeros((2, 2))
    beta = np.diag(c.coupling.beta) if coupled else np.zeros((2, 2))
    plants = [PlanarArm(a.handle.params, a.handle.gravity_base) for a in arms]
    n = len(arms)
    # state per arm: q (2), q_dot (2), theta_hat (3), int eps (2)
    x0 = np.concatenate([np.concatenate([a.q0, a.q_dot0, np.zeros(3), np.zeros(2)]) for a in arms])

    def errors(t: float, y: np.ndarray) -> list[tuple[np.ndarray, ...]]:
        out = []
        for i, a in enumerate(arms):
            q, qd = y[9 * i:9 * i + 2], y[9 * i + 2:9 * i + 4]
            p = np.array(a.trajectory.evaluate(t))
            x, J, Jd = _kin(plants[i], q, qd)
            out.append((x - p[0:2], J @ qd - p[2:4], p[2:4], p[4:6], J, Jd))
        return out

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        e = errors(t, y)
        dy = np.zeros_like(y)
        for i in range(n):
            q, qd = y[9 * i:9 * i + 2], y[9 * i + 2:9 * i + 4]
            th, ie = y[9 * i + 4:9 * i + 7], y[9 * i + 7:9 * i + 9]
            xt, xtd, vd, ad, J, Jd = e[i]
            if n == 2:
                eps, epsd = xt - e[1 - i][0], xtd - e[1 - i][1]  # (4.1)
            else:
                eps = epsd = np.zeros(2)
            E = xt + beta @ ie  # (4.2)
            vr = vd - beta @ eps - lam @ E  # (4.3), for x̃ = x - x_d
            ar = ad - beta @ epsd - lam @ (xtd + beta @ eps)
            Jinv = np.linalg.inv(J)
            qr = Jinv @ vr
            qrr = Jinv @ (ar - Jd @ qr)
            s = qd - qr
            Y = PLANAR3.Y(q, qd, qr, qrr)
            tau = Y @ th - kd @ s - J.T @ k_eps @ eps  # (4.5)
            dy[9 * i:9 * i + 2] = qd
            dy[9 * i + 2:9 * i + 4] = plants[i].forward_dynamics(q, qd, tau)
            dy[9 * i + 4:9 * i + 7] = -gamma @ Y.T @ s  # (3.24)
            dy[9 * i + 7:9 * i + 9] = eps
        return dy

    t = np.linspace(0.0, duration, int(round(duration / 1e-3)) + 1)
    sol = solve_ivp(rhs, (0.0, duration), x0, method="Radau", t_eval=t, rtol=1e-10, atol=1e-12)
    assert sol.success, sol.message
    out = {}
    for i, a in enumerate(arms):
        out[a.config.name] = np.array([errors(tk, sol.y[:, k])[i][0] for k, tk in enumerate(sol.t)])
    return sol.t, out


def _ours(cfg: ExperimentConfig, dt: float, duration: float) -> dict[str, np.ndarray]:
    cfg = dc.replace(cfg, duration=duration, timing=dc.replace(cfg.timing, physics_dt=dt, control_dt=dt))
    r = run_experiment(cfg)
    assert r.status == "ok", r.message
    return {a.name: r.arrays[f"{a.name}/error"] for a in cfg.arms}


@pytest.mark.parametrize(
    ("preset", "offset_arm"),
    [pytest.param("task_space", None, id="task_space"),
     pytest.param("dual_arm", "left", id="dual_arm_synchronous", marks=pytest.mark.slow)],
)
def test_mujoco_closed_loop_matches_continuous_time_reference(preset: str, offset_arm: str | None) -> None:
    cfg = load_preset(preset)
    assert cfg.scene.endswith("_vertical")  # gravity on: a real disturbance to track
    if offset_arm:
        cfg = dc.replace(cfg, arms=tuple(
            dc.replace(a, q0_offset_deg=(2.0, -1.0)) if a.name == offset_arm else a for a in cfg.arms))
    _, ref = _reference(cfg, DURATION)
    coarse, fine = _ours(cfg, 1e-4, DURATION), _ours(cfg, 5e-5, DURATION)
    for name, x_ref in ref.items():
        scale = np.abs(x_ref).max()
        d_coarse = np.abs(coarse[name] - x_ref).max()
        d_fine = np.abs(fine[name] - x_ref).max()
        # first-order discretization: halving the step halves the gap to the reference (0.5 ± 0.15)
        assert 0.35 < d_fine / d_coarse < 0.65, (name, d_coarse, d_fine)
        # and at the reproduction's 10 kHz the whole error history is within 3 % of its peak
        assert d_coarse < 0.03 * scale, (name, d_coarse, scale)
