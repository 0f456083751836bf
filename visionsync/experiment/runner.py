"""The multi-rate loop: physics at its step, sensors and controllers at theirs, a recorder.

One control tick (DESIGN.md's sensor seam)::

    sensors due now ─► sample(t, view) ─► delay line (latency) ─┐
    delay lines ─► deliver(t) ─► estimator.update ─► estimator.state(t) = ArmState
    controller.measure(state, t) ─► link.post(message, t)
    link.latest(t) ─► controller.torque ─► plant ctrl (zero-order hold) ─► estimator.command(t, τ)
    physics to the next event (a sensor tick between control ticks, or the next control tick)

Every rate is a whole number of physics steps (:class:`~visionsync.schedule.Schedule`), counted
as integers. An arm whose estimator has no state yet (its first measurement has not arrived)
gets zero torque. An estimator that takes the input (``takes_input``: a model-based filter) is
handed the torque its arm received every tick. A run that diverges (non-finite state or torque,
torque above ``controller.torque_limit``, a singular Jacobian) stops at once and returns what it
recorded — the tick that stopped it included — with ``status = "diverged"`` and the time and
cause in ``message``.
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
from visionsync.estimation.base import EstimatorLost
from visionsync.experiment.estimates import nees_arrays
from visionsync.experiment.recorder import Channel, Recorder, Stream
from visionsync.experiment.setup import Experiment, build_experiment
from visionsync.measurements import ArmState
from visionsync.trajectories import sample

__all__ = ["RunResult", "run_experiment", "simulate", "control_channels"]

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
        channels: the recorded channels (stream, name, shape, unit), for ``channels.json``.
    """

    config: ExperimentConfig
    arrays: dict[str, NDArray[np.float64]]
    status: str = "ok"
    message: str = ""
    info: dict[str, Any] = field(default_factory=dict)
    channels: list[dict[str, object]] = field(default_factory=list)


def run_experiment(cfg: ExperimentConfig, progress: bool = False) -> RunResult:
    """Build (all checks first) and simulate an experiment; its cameras are closed afterwards."""
    exp = build_experiment(cfg)
    try:
        return simulate(exp, progress=progress)
    finally:
        exp.close()


#: The controller's signals of one tick, in :attr:`ArmController.raw_state` order.
_CONTROLLER = (
    ("error_meas", 2, "m or rad"),
    ("error_dot_meas", 2, "m/s or rad/s"),
    ("eps", 2, "m or rad"),
    ("eps_int", 2, "m s or rad s"),
    ("s", 2, "rad/s"),
    ("q_r_dot", 2, "rad/s"),
    ("tau", 2, "N m"),
    ("peer_age", 1, "s"),
)


def control_channels(exp: Experiment) -> list[Channel]:
    """The row layout of the ``control`` stream of ``exp``."""
    m = exp.plant.model
    ch = [Channel("t", (), "s"), Channel("qpos", (m.nq,), "rad or m"),
          Channel("qvel", (m.nv,), "rad/s or m/s")]
    for a in exp.arms:
        P = a.config.name
        ch += [Channel(f"{P}/q_meas", (2,), "rad"), Channel(f"{P}/q_dot_meas", (2,), "rad/s")]
        if _gives_x(a.estimator):
            ch += [Channel(f"{P}/x_est", (2,), "m"), Channel(f"{P}/x_dot_est", (2,), "m/s")]
        ch += [Channel(f"{P}/{n}", sh, u) for n, sh, u in _estimator_channels(a.estimator)]
        ch += [Channel(f"{P}/{n}", (w,) if w > 1 else (), u) for n, w, u in _CONTROLLER]
        ch.append(Channel(f"{P}/theta_hat", (a.model.n_params,), "mixed (Θ layout)"))
    if exp.plant.coupled:
        ch.append(Channel("object", (2,), "m"))
        ch += [Channel(f"{a.config.name}/grasp_force", (2,), "N") for a in exp.arms]
        if len(exp.arms) == 2:
            ch.append(Channel("internal_force", (), "N"))
    return ch


_NAN2 = (math.nan, math.nan)
_ZERO2 = (0.0, 0.0)


def _gives_x(est: Any) -> bool:
    """Whether an estimator may give the end effector (recorded as ``P/x_est``, ``P/x_dot_est``)."""
    return bool(getattr(est, "gives_x", True))


def _estimator_channels(est: Any) -> list[tuple[str, tuple[int, ...], str]]:
    """What an estimator records of itself every recorded tick (``record_channels``: a joint
    filter's disturbance, bias and covariance); none for the others."""
    channels = getattr(est, "record_channels", None)
    return [] if channels is None else list(channels())


def _estimator_streams(exp: Experiment) -> tuple[list[Any], list[Any], list[int], list[Stream]]:
    """Per arm: the estimator's ``command`` (None unless it ``takes_input``), its ``record_row``
    (None without channels) and that row's width; and the streams where joint filters log each
    measurement's normalized innovation squared (``nis``) and their estimate with its covariance
    every 10 ms (``estimates``)."""
    from visionsync.estimation.dynamics import NIS_CHANNELS, estimate_channels

    ests = [a.estimator for a in exp.arms]
    commands = [getattr(e, "command", None) if getattr(e, "takes_input", False) else None for e in ests]
    widths = [sum(math.prod(sh) for _, sh, _ in _estimator_channels(e)) for e in ests]
    rows = [getattr(e, "record_row", None) if w else None for e, w in zip(ests, widths)]
    joint = [(i, f) for i, e in enumerate(ests) if (f := getattr(e, "joint_filter", None)) is not None]
    if not joint:
        return commands, rows, widths, []
    nis = Stream("nis", [Channel(n, (), u) for n, u in NIS_CHANNELS])
    est = Stream("estimates", [Channel(n, sh, u) for n, sh, u in estimate_channels(joint[0][1].bias)])
    every = max(1, round(0.01 / exp.config.timing.control_dt))
    for i, f in joint:
        f.nis_log, f.nis_arm = nis.buffer, i
        f.estimate_log, f.estimate_every = est.buffer, every
    return commands, rows, widths, [nis, est]


def simulate(exp: Experiment, progress: bool = False) -> RunResult:
    """Run ``exp`` to its duration; returns the recorded arrays.

    Arrays (N samples at ``timing.record_dt``, plus the stopping tick of a diverged run; P is an
    arm name):

    * ``t`` (N,) [s]; ``qpos`` (N, nq), ``qvel`` (N, nv): the whole MuJoCo state (replays, videos);
    * ``P/q``, ``P/q_dot`` (N, 2): true joint state [rad, rad/s];
    * ``P/q_meas``, ``P/q_dot_meas`` (N, 2): the joint state the controller acted on;
    * ``P/x_est``, ``P/x_dot_est`` (N, 2): the end effector the estimator gave (NaN: computed
      by the controller from q);
    * ``P/x`` (N, 2): true end-effector position in the base frame [m];
    * ``P/ref`` (N, 2): desired position in the controller's space (q_d [rad] or x_d [m]);
    * ``P/error`` (N, 2): true tracking error q − q_d or x − x_d; ``P/error_meas``,
      ``P/error_dot_meas``: the controller's own;
    * ``P/x_task``, ``P/x_d_task`` (N, 2): actual and desired end effector in the task frame;
    * ``P/tau`` (N, 2) [N m]; ``P/theta_hat`` (N, p); ``P/s`` (N, 2) [rad/s]; ``P/q_r_dot``;
    * ``P/eps``, ``P/eps_int`` (N, 2): the controller's synchronization error and its integral;
      ``P/peer_age`` (N,) [s]: age of the peer message used (NaN without one);
    * ``sync_error`` (N, 2): true ε = x̃_1 − x̃_2 (task frame; two-arm runs);
    * ``object``, ``object_d`` (N, 2): carried object centre, actual and desired (task frame);
    * ``P/grasp_force`` (N, 2), ``internal_force`` (N,): coupled pot scenes [N];
    * ``link/…``: messages as delivered, when the link is not ideal.
    """
    cfg = exp.config
    plant = exp.plant
    d = plant.data
    timing = cfg.timing
    n_ticks = int(round(cfg.duration / timing.control_dt))
    rec_every = timing.record_every
    dt = timing.control_dt
    arms = exp.arms
    names = [a.config.name for a in arms]
    torque_limit = cfg.controller.torque_limit

    control = Stream("control", control_channels(exp), prefix="")
    streams = [control]
    link = exp.link
    if not link.model.ideal:
        link_stream = Stream(
            "link",
            [Channel("t", (), "s"), Channel("receiver", (), "arm index"), Channel("t_capture", (), "s"),
             Channel("e", (2,), "m or rad")],
        )
        link.log = link_stream.buffer
        streams.append(link_stream)
    cameras = [s.sensor for s in exp.sensors if hasattr(s.sensor, "frame_channels")]
    if cameras:  # every camera logs one row per frame (its index first) into the frames stream
        frames = Stream("frames", [Channel(n, tuple(sh), u) for n, sh, u in cameras[0].frame_channels()])
        for cam in cameras:
            cam.log = frames.buffer  # type: ignore[attr-defined]
        streams.append(frames)
    commands, est_rows, est_widths, est_streams = _estimator_streams(exp)
    streams += est_streams
    recorder = Recorder(streams)
    recorder.check_memory(n_ticks // rec_every + 2, control.width, cfg.name)
    status, message = "ok", ""
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_ticks, desc=cfg.name, unit="tick", unit_scale=True, leave=False, mininterval=0.5)
    chunk = max(1, n_ticks // 200)
    buf = control.buffer
    coupled = plant.coupled
    m, ctrl = plant.model, d.ctrl
    n_arms = len(arms)
    view = exp.view
    idx = [(a.handle.qpos[0], a.handle.qpos[1], a.handle.dof[0], a.handle.dof[1]) for a in arms]
    acts = [a.handle.actuators for a in arms]
    ctrls = [a.controller for a in arms]
    ests = [a.estimator for a in arms]
    measure = [c.measure for c in ctrls]
    torque = [c.torque for c in ctrls]
    post, latest = link.post, link.latest
    sched = exp.schedule
    c_steps = sched.control_steps
    # The hot path's view of the sensors: bound methods, split by whether a latency applies.
    direct = [(*sched.sensors[s.key], s.sensor.sample, tuple(ests[i].update for i in s.arms))
              for s in exp.sensors if s.line.ideal]
    delayed = [(*sched.sensors[s.key], s.sensor.sample, s.line.post)
               for s in exp.sensors if not s.line.ideal]
    arrivals = [(s.line.deliver, tuple(ests[i].update for i in s.arms))
                for s in exp.sensors if not s.line.ideal]
    aligned = sched.aligned
    actors = exp.actors
    predicting = [e for e in ests if getattr(e, "predicts", True)]
    state_of = [e.state for e in ests]
    gives_x = [_gives_x(e) for e in ests]
    states: list[ArmState | None] = [None] * n_arms
    step = mujoco.mj_step
    nan_ctrl = (math.nan,) * 15
    k = 0
    failure: Exception | None = None
    try:
        for k in range(n_ticks + 1):
            t = d.time
            n = k * c_steps
            for act in actors:  # scene actors (an occluder on its path) move before anything looks
                act(t)
            view.refresh()
            ql, vl = view.qpos, view.qvel
            if not math.isfinite(sum(ql) + sum(vl)):
                failure = FloatingPointError(f"non-finite state of {_nonfinite(ql, vl, idx, names)}")
                ran: list[int] = []
                states = [None] * n_arms
            else:
                _sample_due(direct, delayed, n, t, view)
                for deliver, updates in arrivals:
                    for meas in deliver(t):
                        for update in updates:
                            update(meas)
                for est in predicting:
                    est.predict(t)
                for i in range(n_arms):
                    st = states[i] = state_of[i](t)
                    if st is not None:
                        post(measure[i](st, t), t)
                for i in range(n_arms):
                    a1, a2 = acts[i]
                    if states[i] is None:  # nothing measured yet: no torque
                        ctrl[a1] = ctrl[a2] = 0.0
                        if commands[i] is not None:
                            commands[i](t, _ZERO2)
                        continue
                    tau1, tau2 = torque[i](latest(names[i], t), dt)
                    if not (abs(tau1) <= torque_limit and abs(tau2) <= torque_limit):
                        failure = _torque_failure(names[i], tau1, tau2, torque_limit, states[i], ctrls[i])
                        ran = [j for j in range(i + 1) if states[j] is not None]
                        break
                    ctrl[a1] = tau1
                    ctrl[a2] = tau2
                    if commands[i] is not None:  # the controller -> estimator arrow: τ as applied
                        commands[i](t, (tau1, tau2))
            if failure is not None:
                _failure_row(buf, t, ql, vl, states, ctrls, ran, gives_x,
                             coupled and _coupled_sample(plant, names), est_rows, est_widths)
                raise failure
            if k % rec_every == 0:
                buf.append(t)
                buf.extend(ql)
                buf.extend(vl)
                for i in range(n_arms):
                    st = states[i]
                    c = ctrls[i]
                    if st is None:
                        buf.extend(_NAN2 * (4 if gives_x[i] else 2))
                        buf.extend((math.nan,) * est_widths[i])
                        buf.extend(nan_ctrl)
                        buf.extend((math.nan,) * c.model.n_params)
                        continue
                    buf.extend(st[1])
                    buf.extend(st[2])
                    if gives_x[i]:
                        buf.extend(st[3] or _NAN2)
                        buf.extend(st[4] or _NAN2)
                    row = est_rows[i]
                    if row is not None:
                        buf.extend(row())
                    buf.extend(c.raw_state or nan_ctrl)
                    buf.extend(c.theta_used)
                if coupled:
                    buf.extend(_coupled_sample(plant, names))
            if k == n_ticks:
                break
            if aligned:
                step(m, d, c_steps)
            else:
                _advance(m, d, sched, n, n + c_steps, direct, delayed, view)
            if bar is not None and k % chunk == 0:
                bar.update(chunk)
    except EstimatorLost as exc:  # a lost point with fallback 'stop': a clean stop, not a divergence
        status = "stopped"
        message = f"stopped at t = {d.time:.4f} s: {exc}"
        log.warning("%s: %s", cfg.name, message)
        _failure_row(buf, d.time, view.qpos, view.qvel, states, ctrls, [], gives_x,
                     coupled and _coupled_sample(plant, names), est_rows, est_widths)
    except (FloatingPointError, OverflowError, SingularityError) as exc:
        status = "diverged"
        message = f"stopped at t = {d.time:.4f} s: {exc}"
        log.warning("%s: %s", cfg.name, message)
        if failure is None:  # raised inside a controller (a singular Jacobian): record the tick
            _failure_row(buf, d.time, view.qpos, view.qvel, states, ctrls, [], gives_x,
                         coupled and _coupled_sample(plant, names), est_rows, est_widths)
    finally:
        if bar is not None:
            bar.close()
    arrays = _derive(exp, recorder.arrays())
    info = {
        "arms": {
            a.config.name: {
                "params": a.handle.params.__dict__,
                "theta_true": a.model.theta(a.handle.params).tolist(),
                "model": a.model.name,
                "base_in_task": list(a.handle.base_in_task),
                "believed_base_in_task": list(a.base_in_task),
                "gravity_base": a.handle.gravity_base.tolist(),
                "sign_q2": a.sign_q2,
            }
            for a in arms
        },
        "scene": str(plant.path),
        "coupled": plant.coupled,
        "ticks": k,
        "link": {e: link.counts(e) for e in link.endpoints},
        "sensors": {
            s.sensor.name: (
                {"latency_s": 0.0, "every_sample_delivered": True} if s.line.ideal else
                {"sent": s.line.sent, "dropped": s.line.dropped, "in_flight": s.line.in_flight,
                 "latency_s": s.line.model.fixed}
            ) | ({"sensing": s.sensor.sensing} if hasattr(s.sensor, "sensing") else {})
            for s in exp.sensors if not s.key.count("#")
        },
        "estimators": {
            a.config.name: {p: c._asdict() for p, c in a.estimator.counters.items()}
            for a in arms if hasattr(a.estimator, "counters")
        },
        "lost_points": [
            {"arm": a.config.name} | lost._asdict()
            for a in arms for lost in getattr(a.estimator, "lost_points", ())
        ],
    }
    return RunResult(cfg, arrays, status, message, info, recorder.table())


def _sample_due(direct: list[Any], delayed: list[Any], n: int, t: float, view: Any) -> None:
    """Sample every sensor whose tick is physics step ``n``: a sensor without latency hands its
    measurements to its estimators at once, one with latency posts them into its delay line."""
    for period, phase, sample_fn, updates in direct:
        if n >= phase and not (n - phase) % period:
            for meas in sample_fn(t, view):
                for update in updates:
                    update(meas)
    for period, phase, sample_fn, send in delayed:
        if n >= phase and not (n - phase) % period:
            for meas in sample_fn(t, view):
                send(meas, t)


def _advance(
    m: Any, d: Any, sched: Any, n: int, end: int, direct: list[Any], delayed: list[Any], view: Any
) -> None:
    """Physics from step ``n`` to ``end``, sampling the sensors whose ticks fall in between."""
    while True:
        nxt = min(sched.next_event(n), end)
        mujoco.mj_step(m, d, nxt - n)
        n = nxt
        if n >= end:
            return
        view.refresh()
        _sample_due(direct, delayed, n, d.time, view)


def _failure_row(
    buf: list[float], t: float, ql: list[float], vl: list[float], states: list[ArmState | None],
    ctrls: list[Any], ran: list[int], gives_x: list[bool], extras: tuple[float, ...] | bool,
    est_rows: list[Any], est_widths: list[int],
) -> None:
    """The row of the tick that stopped a run: the state as it was, the controllers that ran
    this tick with what they computed (the runaway torque included), NaN for the others."""
    buf.append(t)
    buf.extend(ql)
    buf.extend(vl)
    for i, c in enumerate(ctrls):
        st = states[i]
        if st is None:
            buf.extend(_NAN2 * (4 if gives_x[i] else 2))
            buf.extend((math.nan,) * est_widths[i])
        else:
            buf.extend(st.q)
            buf.extend(st.q_dot)
            if gives_x[i]:
                buf.extend(st.x or _NAN2)
                buf.extend(st.x_dot or _NAN2)
            row = est_rows[i]
            if row is not None:
                buf.extend(row())
        if i in ran and c.raw_state is not None:
            buf.extend(c.raw_state)
            buf.extend(c.theta_used)
        else:
            buf.extend((math.nan,) * (15 + c.model.n_params))
    if extras:
        assert isinstance(extras, tuple)
        buf.extend(extras)


def _torque_failure(
    name: str, tau1: float, tau2: float, limit: float, state: ArmState | None, controller: Any
) -> Exception:
    """The error of a torque that must not reach the plant, naming its real cause."""
    if math.isfinite(tau1) and math.isfinite(tau2):
        return OverflowError(
            f"runaway torque on arm {name!r}: |tau| = {max(abs(tau1), abs(tau2)):.3g} N m > "
            f"torque_limit {limit:g}"
        )
    cause = "the controller's gains or parameter estimate"
    if state is not None:
        bad = [f for f in ("q", "q_dot", "x", "x_dot") if getattr(state, f) is not None
               and not all(math.isfinite(v) for v in getattr(state, f))]
        if bad:
            cause = f"a non-finite estimator state ({', '.join(bad)} = "
            cause += ", ".join(str(getattr(state, f)) for f in bad) + ")"
        elif not all(math.isfinite(v) for v in controller.theta_used):
            cause = f"a non-finite parameter estimate {controller.theta_used}"
        elif controller.raw_state is not None and not all(map(math.isfinite, controller.raw_state[4:8])):
            cause = "a non-finite peer message (synchronization error)"
    return FloatingPointError(f"non-finite torque on arm {name!r} from {cause}")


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


def _derive(exp: Experiment, raw: dict[str, NDArray[np.float64]]) -> dict[str, NDArray[np.float64]]:
    """The recorded channels plus derived signals: kinematics and references, vectorized."""
    arrays = dict(raw)
    t, ql, vl = raw["t"], raw["qpos"], raw["qvel"]
    errors_task = []
    for a in exp.arms:
        P = a.config.name
        h = a.handle
        q, q_dot = ql[:, list(h.qpos)], vl[:, list(h.dof)]
        arrays[f"{P}/q"], arrays[f"{P}/q_dot"] = q, q_dot
        x = a.kinematics.fk_array(q)
        arrays[f"{P}/x"] = x
        ref = sample(a.trajectory, t)[0] if t.size else np.zeros((0, 2))
        arrays[f"{P}/ref"] = ref
        if a.controller.surface.space == "task":
            err = x - ref
            x_d_base = ref
        else:
            err = q - ref
            x_d_base = a.kinematics.fk_array(ref)
        arrays[f"{P}/x_task"] = a.handle.to_task(x)
        if a.base_in_task != h.base_in_task and a.config.trajectory.kind == "grasp" and exp.object_path:
            # The path was planned from a believed base pose: the task defines the target in the
            # task frame (object path + grasp offset), so the true error is taken there.
            grasp = np.asarray(a.config.trajectory.grasp, dtype=float)
            x_d_task = sample(exp.object_path, t)[0] + grasp
            arrays[f"{P}/x_d_task"] = x_d_task
            d = arrays[f"{P}/x_task"] - x_d_task
            c0, s0 = math.cos(h.base_in_task[2]), math.sin(h.base_in_task[2])
            err = np.stack([c0 * d[:, 0] + s0 * d[:, 1], -s0 * d[:, 0] + c0 * d[:, 1]], -1)  # true base
        else:
            arrays[f"{P}/x_d_task"] = a.handle.to_task(x_d_base)
        arrays[f"{P}/error"] = err
        heading = h.base_in_task[2]
        c, s = math.cos(heading), math.sin(heading)
        errors_task.append(np.stack([c * err[:, 0] - s * err[:, 1], s * err[:, 0] + c * err[:, 1]], -1))
    if len(exp.arms) == 2:
        arrays["sync_error"] = errors_task[0] - errors_task[1]
    arrays.update(nees_arrays(arrays, [a.config.name for a in exp.arms]))  # a joint filter's NEES
    if exp.object_path is not None:
        arrays["object_d"] = sample(exp.object_path, t)[0] if t.size else np.zeros((0, 2))
        if not exp.plant.coupled:
            grasps = [np.asarray(a.config.trajectory.grasp or (0.0, 0.0)) for a in exp.arms]
            centre = sum(arrays[f"{a.config.name}/x_task"] - g for a, g in zip(exp.arms, grasps))
            arrays["object"] = np.asarray(centre) / len(exp.arms)
    return arrays
