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
from visionsync.trajectories import sample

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

    * ``t`` (N,) [s]; ``qpos`` (N, nq): the whole recorded MuJoCo state (for replays, videos);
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
    substeps = timing.substeps
    dt = timing.control_dt
    arms = exp.arms
    names = [a.config.name for a in arms]
    torque_limit = cfg.controller.torque_limit

    link = exp.link
    status, message = "ok", ""
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_ticks, desc=cfg.name, unit="tick", unit_scale=True, leave=False, mininterval=0.5)
    chunk = max(1, n_ticks // 200)
    buf: list[float] = []  # raw samples, flat (layout: _derive); derived signals come afterwards
    extras: list[tuple[float, ...]] = []
    coupled = plant.coupled
    m, qpos, qvel, ctrl = plant.model, d.qpos, d.qvel, d.ctrl
    n_arms = len(arms)
    idx = [(a.handle.qpos[0], a.handle.qpos[1], a.handle.dof[0], a.handle.dof[1]) for a in arms]
    acts = [a.handle.actuators for a in arms]
    ctrls = [a.controller for a in arms]
    sense = [a.feedback.measure for a in arms]
    measure = [c.measure for c in ctrls]
    torque = [c.torque for c in ctrls]
    post, latest = link.post, link.latest
    obs_list: list[Any] = [None] * n_arms
    step = mujoco.mj_step
    k = 0
    try:
        for k in range(n_ticks + 1):
            t = d.time
            # One conversion per tick: the hot path computes on Python floats, not NumPy scalars.
            ql, vl = qpos.tolist(), qvel.tolist()
            if not math.isfinite(sum(ql) + sum(vl)):
                raise FloatingPointError(f"non-finite state of {_nonfinite(ql, vl, idx, names)}")
            for i in range(n_arms):
                i1, i2, j1, j2 = idx[i]
                obs = obs_list[i] = sense[i](t, ql[i1], ql[i2], vl[j1], vl[j2])
                post(measure[i](obs))
            for i in range(n_arms):
                tau1, tau2 = torque[i](latest(names[i], t), dt)
                if not (abs(tau1) <= torque_limit and abs(tau2) <= torque_limit):
                    raise OverflowError(
                        f"runaway torque on arm {names[i]!r}: |tau| = "
                        f"{max(abs(tau1), abs(tau2)):.3g} N m > torque_limit {torque_limit:g}"
                    )
                a1, a2 = acts[i]
                ctrl[a1] = tau1
                ctrl[a2] = tau2
            if k % rec_every == 0:
                buf.append(t)
                buf.extend(ql)
                buf.extend(vl)
                for i in range(n_arms):
                    buf.extend(obs_list[i])
                    buf.extend(ctrls[i].raw_state or ())
                    buf.extend(ctrls[i].theta_used)
                if coupled:
                    extras.append(_coupled_sample(plant, names))
            if k == n_ticks:
                break
            step(m, d, substeps)
            if bar is not None and k % chunk == 0:
                bar.update(chunk)
    except (FloatingPointError, OverflowError, SingularityError) as exc:
        status = "diverged"
        message = f"stopped at t = {d.time:.4f} s: {exc}"
        log.warning("%s: %s", cfg.name, message)
    finally:
        if bar is not None:
            bar.close()
    arrays = _derive(exp, buf, extras)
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


#: Columns per arm of a raw sample: true state (4), measured state (4), controller state (15).
_STATE = (
    "e1",
    "e2",
    "ed1",
    "ed2",
    "eps1",
    "eps2",
    "ei1",
    "ei2",
    "s1",
    "s2",
    "qr1",
    "qr2",
    "tau1",
    "tau2",
    "age",
)


def _nonfinite(
    ql: list[float], vl: list[float], idx: list[tuple[int, int, int, int]], names: list[str]
) -> str:
    for (i1, i2, j1, j2), name in zip(idx, names):
        if not all(math.isfinite(v) for v in (ql[i1], ql[i2], vl[j1], vl[j2])):
            return f"arm {name!r}"
    return "an unactuated body"


def _coupled_sample(plant: Any, names: list[str]) -> tuple[float, ...]:
    """Pot centre (task frame) and grasp forces of a coupled scene at the current state."""
    mujoco.mj_kinematics(plant.model, plant.data)
    pot = plant.site_in_task(plant.pot_site)
    forces = plant.grasp_forces()
    out: tuple[float, ...] = (float(pot[0]), float(pot[1]))
    for P in names:
        f = forces.get(P, np.zeros(2))
        out += (float(f[0]), float(f[1]))
    if len(names) == 2:
        u = plant.site_in_task(plant.grasp_sites[names[1]]) - plant.site_in_task(plant.grasp_sites[names[0]])
        n = float(np.linalg.norm(u))
        diff = forces.get(names[1], np.zeros(2)) - forces.get(names[0], np.zeros(2))
        # Tension (> 0) pulls the grasp points apart, compression (< 0) pushes them together.
        out += (0.5 * float(diff @ u) / n if n > 0 else 0.0,)
    return out


def _derive(
    exp: Experiment, buf: list[float], extras: list[tuple[float, ...]]
) -> dict[str, NDArray[np.float64]]:
    """Named arrays from the flat raw samples: kinematics and references evaluated vectorized.

    One raw sample is ``t, qpos (nq), qvel (nv)`` then per arm ``observation (5), controller
    state (15, ControllerState order) and Θ̂ (p)``.
    """
    m = exp.plant.model
    widths = [5 + 15 + a.model.n_params for a in exp.arms]
    width = 1 + m.nq + m.nv + sum(widths)
    raw = np.array(buf, dtype=float).reshape(-1, width)
    t = raw[:, 0]
    ql, vl = raw[:, 1 : 1 + m.nq], raw[:, 1 + m.nq : 1 + m.nq + m.nv]
    arrays: dict[str, NDArray[np.float64]] = {"t": t, "qpos": ql}
    errors_task = []
    col = 1 + m.nq + m.nv
    for a, w in zip(exp.arms, widths):
        P = a.config.name
        p = a.model.n_params
        h = a.handle
        obs, st, theta = raw[:, col + 1 : col + 5], raw[:, col + 5 : col + 20], raw[:, col + 20 : col + w]
        col += w
        block = np.concatenate([ql[:, list(h.qpos)], vl[:, list(h.dof)], obs, st, theta], axis=1)
        q, q_dot = block[:, 0:2], block[:, 2:4]
        arrays[f"{P}/q"], arrays[f"{P}/q_dot"] = q, q_dot
        arrays[f"{P}/q_meas"], arrays[f"{P}/q_dot_meas"] = block[:, 4:6], block[:, 6:8]
        st = block[:, 8:23]
        arrays[f"{P}/eps"], arrays[f"{P}/eps_int"] = st[:, 4:6], st[:, 6:8]
        arrays[f"{P}/s"], arrays[f"{P}/tau"] = st[:, 8:10], st[:, 12:14]
        arrays[f"{P}/theta_hat"] = block[:, 23 : 23 + p]
        l1, l2 = a.kinematics.l1, a.kinematics.l2
        x = np.stack(
            [
                l1 * np.cos(q[:, 0]) + l2 * np.cos(q[:, 0] + q[:, 1]),
                l1 * np.sin(q[:, 0]) + l2 * np.sin(q[:, 0] + q[:, 1]),
            ],
            axis=-1,
        )
        arrays[f"{P}/x"] = x
        ref = sample(a.trajectory, t)[0] if t.size else np.zeros((0, 2))
        arrays[f"{P}/ref"] = ref
        if a.controller.surface.space == "task":
            err = x - ref
            x_d_base = ref
        else:
            err = q - ref
            x_d_base = np.stack(
                [
                    l1 * np.cos(ref[:, 0]) + l2 * np.cos(ref[:, 0] + ref[:, 1]),
                    l1 * np.sin(ref[:, 0]) + l2 * np.sin(ref[:, 0] + ref[:, 1]),
                ],
                axis=-1,
            )
        arrays[f"{P}/error"] = err
        arrays[f"{P}/x_task"] = a.handle.to_task(x)
        arrays[f"{P}/x_d_task"] = a.handle.to_task(x_d_base)
        heading = h.base_in_task[2]
        c, s = math.cos(heading), math.sin(heading)
        errors_task.append(np.stack([c * err[:, 0] - s * err[:, 1], s * err[:, 0] + c * err[:, 1]], -1))
    if len(exp.arms) == 2:
        arrays["sync_error"] = errors_task[0] - errors_task[1]
    if exp.object_path is not None:
        arrays["object_d"] = sample(exp.object_path, t)[0] if t.size else np.zeros((0, 2))
        if exp.plant.coupled:
            ex = np.array(extras, dtype=float).reshape(len(extras), -1)
            arrays["object"] = ex[:, 0:2]
            for i, a in enumerate(exp.arms):
                arrays[f"{a.config.name}/grasp_force"] = ex[:, 2 + 2 * i : 4 + 2 * i]
            if len(exp.arms) == 2:
                arrays["internal_force"] = ex[:, 6]
        else:
            grasps = [np.asarray(a.config.trajectory.grasp or (0.0, 0.0)) for a in exp.arms]
            centre = sum(arrays[f"{a.config.name}/x_task"] - g for a, g in zip(exp.arms, grasps))
            arrays["object"] = np.asarray(centre) / len(exp.arms)
    return arrays
