"""The multi-rate loop: physics at its step, controllers at the control period, a recorder.

One control tick (DESIGN.md's data flow)::

    plant state ─► feedback (per arm) ─► controller.measure ─► link.post
                                             link.latest ─► controller.torque ─► plant ctrl
    plant.step(substeps)   (torque held: zero-order hold)

A run that diverges (non-finite state, torque above ``controller.torque_limit``, a singular
Jacobian) stops at once and returns what it recorded, with ``status = "diverged"`` and the
time and cause in ``message``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from visionsync.config import ExperimentConfig
from visionsync.errors import SingularityError
from visionsync.experiment.setup import Experiment, build_experiment

__all__ = ["RunResult", "run_experiment", "simulate"]

log = logging.getLogger(__name__)


@dataclass
class RunResult:
    """What a run produced.

    Attributes:
        config: the resolved config.
        arrays: recorded time series by name (see :func:`simulate` for the names and shapes).
        status: ``"ok"`` or ``"diverged"``.
        message: the cause and time of a divergence ("" when ok).
        info: scene facts (true parameters, base poses) for metrics and plots.
    """

    config: ExperimentConfig
    arrays: dict[str, NDArray[np.float64]]
    status: str = "ok"
    message: str = ""
    info: dict[str, Any] = field(default_factory=dict)


def run_experiment(cfg: ExperimentConfig, progress: bool = False) -> RunResult:
    """Build (all checks first) and simulate an experiment."""
    return simulate(build_experiment(cfg), progress=progress)


def simulate(exp: Experiment, progress: bool = False) -> RunResult:
    """Run ``exp`` to its duration; returns the recorded arrays.

    Arrays (N samples at ``timing.record_dt``; P is an arm name):

    * ``t`` (N,) [s];
    * ``P/q``, ``P/q_dot`` (N, 2): true joint state [rad, rad/s];
    * ``P/q_meas``, ``P/q_dot_meas`` (N, 2): what the controller measured;
    * ``P/x`` (N, 2): true end-effector position in the base frame [m];
    * ``P/ref`` (N, 2): desired position in the controller's space (q_d [rad] or x_d [m]);
    * ``P/error`` (N, 2): true tracking error q − q_d or x − x_d;
    * ``P/x_task``, ``P/x_d_task`` (N, 2): actual and desired end effector in the task frame;
    * ``P/tau`` (N, 2) [N m]; ``P/theta_hat`` (N, p); ``P/s`` (N, 2) [rad/s];
    * ``P/eps``, ``P/eps_int`` (N, 2): the controller's synchronization error and its integral;
    * ``sync_error`` (N, 2): true ε = x̃_1 − x̃_2 (task frame; two-arm runs);
    * ``object``, ``object_d`` (N, 2): carried object centre, actual and desired (task frame);
    * ``P/grasp_force`` (N, 2), ``internal_force`` (N,): coupled pot scenes [N].
    """
    cfg = exp.config
    plant = exp.plant
    d = plant.data
    timing = cfg.timing
    n_ticks = int(round(cfg.duration / timing.control_dt))
    rec_every = timing.record_every
    n_rec = n_ticks // rec_every + 1
    substeps = timing.substeps
    dt = timing.control_dt
    arms = exp.arms
    names = [a.config.name for a in arms]
    two = len(arms) == 2
    torque_limit = cfg.controller.torque_limit

    arrays: dict[str, NDArray[np.float64]] = {"t": np.zeros(n_rec)}
    for a in arms:
        P = a.config.name
        for key in ("q", "q_dot", "q_meas", "q_dot_meas", "x", "ref", "error", "x_task",
                    "x_d_task", "tau", "s", "eps", "eps_int"):
            arrays[f"{P}/{key}"] = np.zeros((n_rec, 2))
        arrays[f"{P}/theta_hat"] = np.zeros((n_rec, a.model.n_params))
    if two:
        arrays["sync_error"] = np.zeros((n_rec, 2))
    has_object = exp.object_path is not None
    if has_object:
        arrays["object"] = np.zeros((n_rec, 2))
        arrays["object_d"] = np.zeros((n_rec, 2))
    if plant.coupled:
        for P in names:
            arrays[f"{P}/grasp_force"] = np.zeros((n_rec, 2))
        arrays["internal_force"] = np.zeros(n_rec)

    link = exp.link
    status, message = "ok", ""
    k_rec = 0
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_ticks, desc=cfg.name, unit="tick", unit_scale=True, leave=False,
                   mininterval=0.5)
    chunk = max(1, n_ticks // 200)
    obs_list: list[Any] = [None] * len(arms)
    taus: list[tuple[float, float]] = [(0.0, 0.0)] * len(arms)
    qpos, qvel = d.qpos, d.qvel
    idx = [(a.handle.qpos[0], a.handle.qpos[1], a.handle.dof[0], a.handle.dof[1]) for a in arms]
    k = 0
    try:
        for k in range(n_ticks + 1):
            t = d.time
            msgs = []
            for i, a in enumerate(arms):
                i1, i2, j1, j2 = idx[i]
                q1, q2, w1, w2 = qpos[i1], qpos[i2], qvel[j1], qvel[j2]
                if not (math.isfinite(q1) and math.isfinite(q2) and math.isfinite(w1) and math.isfinite(w2)):
                    raise FloatingPointError(f"non-finite state of arm {a.config.name!r}")
                obs = a.feedback.measure(t, q1, q2, w1, w2)
                obs_list[i] = obs
                msg = a.controller.measure(obs)
                msgs.append(msg)
                link.post(msg)
            for i, a in enumerate(arms):
                tau = a.controller.torque(link.latest(names[i], t), dt)
                if not (abs(tau[0]) <= torque_limit and abs(tau[1]) <= torque_limit):
                    raise OverflowError(
                        f"runaway torque on arm {names[i]!r}: |tau| = "
                        f"{max(abs(tau[0]), abs(tau[1])):.3g} N m > torque_limit {torque_limit:g}"
                    )
                taus[i] = tau
                plant.set_torque(names[i], tau[0], tau[1])
            if k % rec_every == 0:
                _record(arrays, k_rec, exp, obs_list, taus, t)
                k_rec += 1
            if k == n_ticks:
                break
            plant.step(substeps)
            if bar is not None and k % chunk == 0:
                bar.update(chunk)
    except (FloatingPointError, OverflowError, SingularityError) as exc:
        status = "diverged"
        message = f"stopped at t = {d.time:.4f} s: {exc}"
        log.warning("%s: %s", cfg.name, message)
    finally:
        if bar is not None:
            bar.close()
    if k_rec < n_rec:
        arrays = {key: v[:k_rec] for key, v in arrays.items()}
    info = {
        "arms": {
            a.config.name: {
                "params": a.handle.params.__dict__,
                "theta_true": a.model.theta(a.handle.params).tolist(),
                "model": a.model.name,
                "base_in_task": list(a.handle.base_in_task),
                "gravity_base": a.handle.gravity_base.tolist(),
                "sign_q2": a.sign_q2,
            }
            for a in arms
        },
        "scene": str(plant.path),
        "coupled": plant.coupled,
        "ticks": k,
    }
    return RunResult(cfg, arrays, status, message, info)


def _record(arrays: dict[str, NDArray[np.float64]], r: int, exp: Experiment,
            obs_list: list[Any], taus: list[tuple[float, float]], t: float) -> None:
    plant = exp.plant
    d = plant.data
    mujoco.mj_kinematics(plant.model, d)
    arrays["t"][r] = t
    errors_task = []
    for i, a in enumerate(exp.arms):
        P = a.config.name
        q1, q2, w1, w2 = plant.joint_state(P)
        st = a.controller.state
        obs = obs_list[i]
        ref = a.trajectory.evaluate(t)
        x = a.kinematics.fk(np.array([q1, q2]))
        arrays[f"{P}/q"][r] = q1, q2
        arrays[f"{P}/q_dot"][r] = w1, w2
        arrays[f"{P}/q_meas"][r] = obs.q1, obs.q2
        arrays[f"{P}/q_dot_meas"][r] = obs.q1_dot, obs.q2_dot
        arrays[f"{P}/x"][r] = x
        arrays[f"{P}/ref"][r] = ref[0], ref[1]
        if a.controller.surface.space == "task":
            err = x - np.array(ref[:2])
            x_d_task = a.handle.to_task(np.array(ref[:2]))
        else:
            err = np.array([q1 - ref[0], q2 - ref[1]])
            x_d_task = a.handle.to_task(a.kinematics.fk(np.array(ref[:2])))
        arrays[f"{P}/error"][r] = err
        arrays[f"{P}/x_task"][r] = a.handle.to_task(x)
        arrays[f"{P}/x_d_task"][r] = x_d_task
        arrays[f"{P}/tau"][r] = taus[i]
        if st is not None:
            arrays[f"{P}/s"][r] = st.s
            arrays[f"{P}/eps"][r] = st.eps
            arrays[f"{P}/eps_int"][r] = st.eps_int
            arrays[f"{P}/theta_hat"][r] = st.theta_hat
        c, s = math.cos(a.handle.base_in_task[2]), math.sin(a.handle.base_in_task[2])
        errors_task.append((c * err[0] - s * err[1], s * err[0] + c * err[1]))
    if len(exp.arms) == 2:
        arrays["sync_error"][r] = (errors_task[0][0] - errors_task[1][0],
                                   errors_task[0][1] - errors_task[1][1])
    if exp.object_path is not None:
        arrays["object_d"][r] = exp.object_path.evaluate(t)[:2]
        if plant.coupled:
            arrays["object"][r] = plant.site_in_task(plant.pot_site)
        else:
            centre = np.zeros(2)
            for a in exp.arms:
                g = a.config.trajectory.grasp
                centre += arrays[f"{a.config.name}/x_task"][r] - np.asarray(g if g else (0.0, 0.0))
            arrays["object"][r] = centre / len(exp.arms)
    if plant.coupled:
        forces = plant.grasp_forces()
        for P, f in forces.items():
            arrays[f"{P}/grasp_force"][r] = f
        if len(forces) == 2:
            (pl, fl), (pr, fr) = list(forces.items())
            u = plant.site_in_task(plant.grasp_sites[pr]) - plant.site_in_task(plant.grasp_sites[pl])
            n = np.linalg.norm(u)
            # Tension (> 0) pulls the grasp points apart, compression (< 0) pushes them together.
            arrays["internal_force"][r] = 0.5 * float((fr - fl) @ (u / n)) if n > 0 else 0.0
    if plant.pot_mocap >= 0 and len(exp.arms) == 2:
        plant.place_lumped_pot(exp.arms[0].config.name, exp.arms[1].config.name)
